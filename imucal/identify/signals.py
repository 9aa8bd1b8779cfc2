"""Signal preparation for ``imucal identify``: rests, motion stretch, saturation, spikes.

All functions take arrays on one common time base (shape (K,) or (K, 3)) and return
masks or cleaned copies; nothing is dropped from the caller's data.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from scipy.ndimage import binary_dilation, median_filter, uniform_filter1d
from scipy.signal import savgol_filter

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]

#: A sample is "still" when the smoothed rate norm is below this, rad/s, and the
#: specific force norm is within :data:`REST_ACCEL_TOLERANCE` of its median.
REST_RATE_THRESHOLD = 0.05
REST_ACCEL_TOLERANCE = 0.3
#: Motion: smoothed rate norm of any body above this, rad/s.
MOTION_RATE_THRESHOLD = 0.1
#: Spikes: deviation from a 5-sample running median above this many robust σ.
SPIKE_SIGMAS = 8.0
#: Samples of the running median that sets the local spike scale.
SPIKE_WINDOW = 51
#: Saturation: at least this many consecutive samples at a channel's extreme value.
SATURATION_RUN = 3


@dataclass(frozen=True)
class Cleaned:
    """One unit's signals made ready for the fit.

    Attributes
    ----------
    gyro_rad_s
        Shape (K, 3), rad/s: bias-corrected rate with spikes and saturated samples
        replaced by linear interpolation (for integration and derivatives only).
    accel_m_s2
        Shape (K, 3), m/s², the same cleaning.
    bad
        Shape (K,), samples that must not enter a residual (spike, saturation, and
        their neighbourhood), bool.
    n_spikes, n_saturated
        Counts of replaced samples.
    gyro_bias_rad_s
        Shape (3,), the bias removed (mean rate over the rests), rad/s, zeros if none.
    """

    gyro_rad_s: FloatArray | None
    accel_m_s2: FloatArray
    bad: BoolArray
    n_spikes: int
    n_saturated: int
    gyro_bias_rad_s: FloatArray


def smoothed_norm(x: FloatArray, width: int) -> FloatArray:
    """Running mean (``width`` samples) of the row norms of ``x`` (K, 3) -> (K,)."""
    return np.asarray(uniform_filter1d(np.linalg.norm(x, axis=1), size=max(width, 1)))


def spikes(x: FloatArray) -> BoolArray:
    """Samples (K,) where any channel of ``x`` (K, C) jumps off its neighbours.

    The test statistic is the second difference x[k] − (x[k−1] + x[k+1]) / 2 (near zero
    for a smooth signal, whatever its slope); a sample is a spike when it exceeds
    :data:`SPIKE_SIGMAS` robust σ of that channel's statistic (1.4826 × its running
    median over :data:`SPIKE_WINDOW` samples, at least the overall median).
    """
    out = np.zeros(x.shape[0], dtype=bool)
    if x.shape[0] < 3:
        return out
    d = np.abs(x[1:-1] - 0.5 * (x[:-2] + x[2:]))
    # the scale is local (fast motion has larger second differences than a rest) but
    # never below the channel's overall one
    local = median_filter(d, size=(SPIKE_WINDOW, 1), mode="nearest")
    scale = 1.4826 * np.maximum(local, np.median(d, axis=0)) + 1e-12
    out[1:-1] = np.any(d > SPIKE_SIGMAS * scale, axis=1)
    return out


def saturated(x: FloatArray) -> BoolArray:
    """Samples (K,) where a channel of ``x`` (K, C) sits at its extreme for a run.

    A clipped sensor repeats its largest (or smallest) value; a run of at least
    :data:`SATURATION_RUN` identical samples at a channel's maximum or minimum is
    taken as saturation (natural signals do not repeat their extreme exactly).
    """
    out = np.zeros(x.shape[0], dtype=bool)
    for c in range(x.shape[1]):
        col = x[:, c]
        for extreme in (col.max(), col.min()):
            at = col == extreme
            if at.sum() < SATURATION_RUN:
                continue
            run = np.convolve(at.astype(int), np.ones(SATURATION_RUN, dtype=int), "same")
            if np.any(run >= SATURATION_RUN):
                out |= at
    return out


def _interpolate(x: FloatArray, bad: BoolArray) -> FloatArray:
    if not bad.any() or bad.all():
        return x.copy()
    k = np.arange(x.shape[0])
    good = ~bad
    return np.column_stack([np.interp(k, k[good], x[good, c]) for c in range(x.shape[1])])


def rest_mask(
    gyro: FloatArray | None,
    accel: FloatArray,
    rate_hz: float,
    gravity_norm: float,
    *,
    min_rest_s: float = 0.5,
) -> BoolArray:
    """Samples (K,) inside rests of at least ``min_rest_s``: small rate, force ≈ g."""
    width = max(round(0.1 * rate_hz), 1)
    still = np.ones(accel.shape[0], dtype=bool)
    if gyro is not None:
        still &= smoothed_norm(gyro, width) < REST_RATE_THRESHOLD
    norm = smoothed_norm(accel, width)
    still &= np.abs(norm - gravity_norm) < REST_ACCEL_TOLERANCE
    # keep runs of at least min_rest_s
    n_min = max(round(min_rest_s * rate_hz), 1)
    out = np.zeros_like(still)
    k = 0
    while k < still.size:
        if still[k]:
            j = k
            while j < still.size and still[j]:
                j += 1
            if j - k >= n_min:
                out[k:j] = True
            k = j
        else:
            k += 1
    return out


def clean_unit(
    gyro: FloatArray | None,
    accel: FloatArray,
    rate_hz: float,
    guard_samples: int,
    gravity_norm: float,
) -> Cleaned:
    """Spikes and saturation marked and bridged, gyro bias from the rests removed.

    Parameters
    ----------
    gyro
        Shape (K, 3), rad/s, or ``None``.
    accel
        Shape (K, 3), m/s².
    rate_hz
        Sample rate, Hz.
    guard_samples
        Samples on each side of a bad sample also kept out of the residuals (the half
        width of the derivative filter).
    gravity_norm
        |g|, m/s², for recognising rests.
    """
    bad_a = spikes(accel) | saturated(accel)
    n_sat = int(saturated(accel).sum())
    bad = bad_a.copy()
    g_clean = None
    bias = np.zeros(3)
    n_spk = int(spikes(accel).sum())
    if gyro is not None:
        sat_g = saturated(gyro)
        spk_g = spikes(gyro)
        n_sat += int(sat_g.sum())
        n_spk += int(spk_g.sum())
        bad |= sat_g | spk_g
    if bad.any():
        bad = np.asarray(binary_dilation(bad, iterations=max(guard_samples, 1)))
    accel_clean = _interpolate(accel, bad)
    if gyro is not None:
        g_clean = _interpolate(gyro, bad)
        rest = rest_mask(g_clean, accel_clean, rate_hz, gravity_norm) & ~bad
        if rest.sum() >= max(int(0.5 * rate_hz), 5):
            bias = g_clean[rest].mean(axis=0)
        g_clean = g_clean - bias
    return Cleaned(
        gyro_rad_s=g_clean,
        accel_m_s2=accel_clean,
        bad=bad,
        n_spikes=n_spk,
        n_saturated=n_sat,
        gyro_bias_rad_s=bias,
    )


def derivative(x: FloatArray, rate_hz: float, window: int) -> tuple[FloatArray, FloatArray]:
    """The signal itself and its Savitzky-Golay time derivative (per second).

    The derivative is that of a local cubic (exact for polynomials up to degree 3, so it
    does not shrink the swing of a pendulum as a local line would); the signal is
    returned unsmoothed, since smoothing would shrink the centripetal term ω × (ω × u)
    and with it scale every u.

    Parameters
    ----------
    x
        Shape (K, 3).
    rate_hz
        Sample rate, Hz.
    window
        Odd window length in samples (≥ 5); polynomial order 3.
    """
    window = max(window | 1, 5)
    if x.shape[0] <= window:
        return x.copy(), np.gradient(x, 1.0 / rate_hz, axis=0)
    deriv = savgol_filter(x, window, 3, deriv=1, delta=1.0 / rate_hz, axis=0)
    return x.copy(), np.asarray(deriv)


def motion_stretch(rates: list[FloatArray], rate_hz: float, pad_s: float = 0.5) -> tuple[int, int]:
    """First and one-past-last sample of the motion (any body's rate above threshold).

    Parameters
    ----------
    rates
        Bias-corrected rates (K, 3) of the bodies, rad/s.
    rate_hz
        Sample rate, Hz.
    pad_s
        Margin kept on both sides, s.

    Returns
    -------
    (start, stop)
        Sample indices; the whole record when nothing exceeds the threshold.
    """
    width = max(round(0.2 * rate_hz), 1)
    moving = np.zeros(rates[0].shape[0], dtype=bool)
    for w in rates:
        moving |= smoothed_norm(w, width) > MOTION_RATE_THRESHOLD
    if not moving.any():
        return 0, rates[0].shape[0]
    idx = np.flatnonzero(moving)
    pad = round(pad_s * rate_hz)
    return max(int(idx[0]) - pad, 0), min(int(idx[-1]) + 1 + pad, moving.size)
