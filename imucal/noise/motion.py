"""The motion check of a static log (:func:`find_motion`): which stretches of an Allan
log moved, from window means of the angular rate and of the specific force's direction
against their running median and the white noise.

Moved out of :mod:`imucal.noise.analysis` (which re-exports every name) unchanged.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from imucal.io.logs import ImuLog

FloatArray = npt.NDArray[np.float64]

#: Window of the motion check, s, and its fewest samples: the window scales with the
#: sample rate (1 s at 100 Hz is 100 samples, at 1 Hz it is stretched to 10 s).
MOTION_WINDOW_S = 1.0
MOTION_MIN_SAMPLES = 10
#: A window moves when its mean rate (or mean specific-force direction) departs from the
#: record's median by more than MOTION_SIGMAS times what the noise allows for a window
#: mean: the larger of the robust scatter of all window means (white noise averaged
#: over the window plus slow bias drift) and the white noise alone, σ/√W, with σ from
#: the sample-to-sample differences.
MOTION_SIGMAS = 8.0
#: Against the running median, the drift part of the allowed scatter is at most this many
#: times the white-noise scatter σ/√W: a resting unit's bias moves little between
#: neighbouring windows (measured: at most 1.4x for the rate and 6.6x for the direction on
#: simulated resting logs of two grades at 1-100 Hz), while a unit that moves all the time
#: (a robot arm, a pendulum) departs by 14-2000x and would otherwise set its own scale.
MOTION_DRIFT_CAP = 10.0
#: Window means are compared with the running median of this many neighbouring windows,
#: so that slow bias drift (a random walk over hours) is not taken for motion.
MOTION_NEIGHBOURS = 31


@dataclass(frozen=True)
class MotionSpan:
    """A stretch of a log in which the unit moved.

    Attributes
    ----------
    start_s, end_s
        Times after the first sample, s.
    start_ns, end_ns
        The same as log timestamps, ns.
    what
        Which check fired and how strongly.
    """

    start_s: float
    end_s: float
    start_ns: int
    end_ns: int
    what: str


def _window_means(values: FloatArray, window: int) -> FloatArray:
    """Means of consecutive windows of ``window`` rows, shape (N // window, C).

    ``np.add.reduceat`` sums each window in one pass over the rows: about four times
    faster than the mean over the middle axis of an (n, window, C) reshape (last-bit
    differences only). For a C-contiguous float64 (N, 3) array (a sensor as read) the
    compiled :func:`imucal.noise.scan_kernel.window_sums` gives the same sums at less
    than half the CPU.
    """
    n = (values.shape[0] // window) * window
    if (
        values.ndim == 2
        and values.shape[1] == 3
        and values.dtype == np.float64
        and values.flags.c_contiguous
    ):
        from imucal.noise.scan_kernel import window_sums

        sums = window_sums(values, window)
    else:
        sums = np.add.reduceat(values[:n], np.arange(0, n, window), axis=0)
    means: FloatArray = sums / window
    return means


def _robust_sd(x: FloatArray) -> FloatArray:
    med = np.median(x, axis=0)
    sd: FloatArray = 1.4826 * np.median(np.abs(x - med), axis=0)
    return sd


def motion_window(rate_hz: float, window_s: float = MOTION_WINDOW_S) -> int:
    """Samples per window of the motion check: ``window_s`` at ``rate_hz`` Hz, at least
    ``MOTION_MIN_SAMPLES``."""
    return max(MOTION_MIN_SAMPLES, round(window_s * rate_hz))


def _white_sd(values: FloatArray) -> FloatArray:
    """Per-column white-noise standard deviation from first differences (robust), (C,).

    The difference of two white samples has variance 2σ²; slow processes (drift, bias
    walk) barely change a difference. Falls back to the plain standard deviation of the
    differences where more than half of them are zero (coarse quantisation).

    The medians come from a compiled selection (:mod:`imucal.noise.robust_kernel`),
    equal to ``_robust_sd(np.diff(values, axis=0))`` to the last bit at a fifth of the
    CPU and without the two full-size temporaries; the plain standard deviation is only
    formed when it is used."""
    from imucal.noise.robust_kernel import diff_median_mad

    if values.shape[0] < 2:
        return _white_sd_numpy(values)
    _, mad = diff_median_mad(values)
    robust: FloatArray = 1.4826 * mad
    if np.all(robust > 0):
        return robust / math.sqrt(2.0)
    plain = np.std(np.diff(values, axis=0), axis=0)
    sd: FloatArray = np.where(robust > 0, robust, plain) / math.sqrt(2.0)
    return sd


def _white_sd_numpy(values: FloatArray) -> FloatArray:
    """:func:`_white_sd` with numpy's medians (the reference of the compiled one)."""
    diff = np.diff(values, axis=0)
    robust = _robust_sd(diff)
    plain = np.std(diff, axis=0)
    sd: FloatArray = np.where(robust > 0, robust, plain) / math.sqrt(2.0)
    return sd


def _local_median(means: FloatArray) -> FloatArray:
    """Running median of window means over ``MOTION_NEIGHBOURS`` windows, same shape
    (edges extended with the nearest window; compiled, the values of
    ``scipy.ndimage.median_filter(means, size=(size, 1), mode="nearest")``)."""
    from imucal.noise.robust_kernel import running_median

    size = min(MOTION_NEIGHBOURS, means.shape[0] | 1)
    out: FloatArray = running_median(means, size)
    return out


def _rate_excess(
    means: FloatArray, local: FloatArray, white: FloatArray, window: int
) -> FloatArray:
    """Each window's largest departure of its mean rate from the running median, in units
    of ``MOTION_SIGMAS`` × the scatter allowed (shape (W,); > 1 moves).

    A move is a transient of the rate: judged against the running median ``local``
    (shape (W, 3), like the window ``means``), with the robust sd of the departures
    (1.4826 median |departure|) as their scatter, at least the white noise σ/√window
    (``white``, shape (3,), rate unit) and at most ``MOTION_DRIFT_CAP`` times that."""
    dev = np.abs(means - local)
    floor = white / math.sqrt(window)
    allowed = np.clip(1.4826 * np.median(dev, axis=0), floor, MOTION_DRIFT_CAP * floor)
    limit = MOTION_SIGMAS * np.maximum(allowed, 1e-300)
    excess: FloatArray = np.max(dev / limit, axis=1)
    return excess


def _rate_motion(
    gyro_scan: tuple[FloatArray, FloatArray], window: int, gyro_unit: str
) -> tuple[FloatArray, str | None]:
    """Windows whose angular rate moves: ``gyro_scan`` is the window means (shape (W, 3))
    and the white noise σ (shape (3,)), in ``gyro_unit``. Returns the excess (shape (W,),
    > 1 moves, see :func:`_rate_excess`) and a description of the worst window, or
    ``None`` when none moves."""
    means, gyro_white = gyro_scan
    running = _local_median(means)
    excess = _rate_excess(means, running, gyro_white, window)
    if not np.any(excess > 1.0):
        return excess, None
    worst = int(np.argmax(excess))
    dev = float(np.max(np.abs(means[worst] - running[worst])))
    return excess, (
        f"angular rate off its median by {math.degrees(dev):.3g} deg/s "
        f"({dev:.3g} {gyro_unit}), {excess[worst] * MOTION_SIGMAS:.3g} times the "
        f"scatter the noise allows"
    )


def _tilt_motion(
    accel: FloatArray, accel_white: FloatArray, window: int
) -> tuple[FloatArray, str | None] | None:
    """Windows whose specific force turns: ``accel`` is the window means (shape (W, 3),
    m/s²), ``accel_white`` the white noise σ (shape (3,), m/s²). Returns the excess
    (shape (W,), > 1 moves) and a description of the worst window (``None`` when none
    moves), or ``None`` when some window's mean is zero (no direction to judge).

    A tilt is a transient or a step of the direction: judged against the running median
    and against the record's median. The angle from the reference is Rayleigh-distributed
    for a resting unit (two Gaussian tilt components): its scale is median/√(2 ln 2)."""
    norm = np.linalg.norm(accel, axis=1, keepdims=True)
    if not np.all(norm > 0):
        return None
    direction = accel / norm
    white = float(np.max(accel_white)) / float(np.median(norm))
    excess = np.zeros(direction.shape[0])
    angle = np.zeros(direction.shape[0])
    for local, ref in (
        (True, _local_median(direction)),
        (False, np.median(direction, axis=0)[None, :]),
    ):
        ref = ref / np.linalg.norm(ref, axis=1, keepdims=True)
        turned = np.arccos(np.clip(np.sum(direction * ref, axis=1), -1.0, 1.0))
        scale = float(np.median(turned)) / math.sqrt(2.0 * math.log(2.0))
        floor = white / math.sqrt(window)
        if local:
            scale = min(scale, MOTION_DRIFT_CAP * floor)
        allowed = max(scale, floor, 1e-300)
        ratio = turned / (MOTION_SIGMAS * allowed)
        angle = np.where(ratio > excess, turned, angle)
        excess = np.maximum(excess, ratio)
    if not np.any(excess > 1.0):
        return excess, None
    worst = int(np.argmax(excess))
    return excess, (
        f"specific force turned by {math.degrees(float(angle[worst])):.3g} deg, "
        f"{excess[worst] * MOTION_SIGMAS:.3g} times the scatter the noise allows"
    )


def _motion_spans(
    log: ImuLog, flags: npt.NDArray[np.bool_], window: int, what: str
) -> list[MotionSpan]:
    """Runs of moving windows (``flags``, shape (W,) bool) as :class:`MotionSpan`, times
    from the log's first sample (s) and absolute (ns)."""
    padded = np.concatenate(([False], flags, [False])).astype(np.int8)
    starts = np.flatnonzero(np.diff(padded) == 1)
    stops = np.flatnonzero(np.diff(padded) == -1)
    spans = []
    t0 = int(log.t_ns[0])
    for a, b in zip(starts, stops, strict=True):
        i0, i1 = int(a) * window, min(int(b) * window, log.n_samples) - 1
        spans.append(
            MotionSpan(
                start_s=(int(log.t_ns[i0]) - t0) * 1e-9,
                end_s=(int(log.t_ns[i1]) - t0) * 1e-9,
                start_ns=int(log.t_ns[i0]),
                end_ns=int(log.t_ns[i1]),
                what=what,
            )
        )
    return spans


def find_motion(log: ImuLog, *, window_s: float = MOTION_WINDOW_S) -> list[MotionSpan]:
    """Stretches of ``log`` in which the unit was not at rest.

    The log is cut into windows of :func:`motion_window` samples (``window_s`` at the
    log's rate, at least ``MOTION_MIN_SAMPLES``: 1 s at 100 Hz, 10 s at 1 Hz). A window
    moves when, on any axis, its mean angular rate departs from the running median of
    ``MOTION_NEIGHBOURS`` window means by more than ``MOTION_SIGMAS`` × the scatter the
    noise allows (the larger of the robust sd of those departures and the white noise
    σ/√W), or when the direction of its mean specific force turns away from the running
    median direction by more than ``MOTION_SIGMAS`` × the larger of the Rayleigh scale
    of those angles (median/√(2 ln 2)) and the white noise σ/(√W |f|), and from the
    record's median direction likewise (a lasting tilt). Drift of a resting unit's bias
    is part of the robust scatter; a turn, a tilt or a knock departs from it. The rule
    has no absolute floor, so it holds for any grade of sensor and any rate. Neighbouring
    moving windows are merged into one span. Logs shorter than four windows are not judged.
    """
    window = motion_window(log.rate_hz, window_s)
    if log.n_samples < 4 * window:
        return []
    from imucal.noise.robust_kernel import diff_mad_floor
    from imucal.threads import concurrently

    gyro = log.gyro
    # the gyroscope's and the accelerometer's scans at once (compiled, without the GIL):
    # the window means, and a proven lower bound of the white noise (one counting pass)
    gyro_scan, accel_scan = concurrently(
        lambda: None if gyro is None else (_window_means(gyro, window), diff_mad_floor(gyro)),
        lambda: (_window_means(log.accel, window), diff_mad_floor(log.accel)),
    )
    bounds = [s[1] for s in (gyro_scan, accel_scan) if s is not None]
    if all(b is not None for b in bounds):
        # Every window's excess is non-increasing in the white noise σ (it enters only
        # as the floor and the cap of the allowed scatter, through monotone roundings),
        # so the excess from a lower bound of σ bounds the exact one from above: no
        # window over 1 with it is no window over 1 with the exact σ, the same decision
        # without the two exact medians per axis (tests/test_noise_motion_bound.py).
        lower = [
            None if s is None or s[1] is None else (s[0], _white_from_mad(s[1]))
            for s in (gyro_scan, accel_scan)
        ]
        assert lower[1] is not None
        flags, _ = _motion_flags(log, lower[0], lower[1], window)
        if not flags.any():
            return []
    gyro_white, accel_white = concurrently(
        lambda: None if gyro is None else _white_sd(gyro),
        lambda: _white_sd(log.accel),
    )
    exact_gyro = None if gyro_scan is None or gyro_white is None else (gyro_scan[0], gyro_white)
    flags, detail = _motion_flags(log, exact_gyro, (accel_scan[0], accel_white), window)
    if not flags.any():
        return []
    labels = [label for label, _ in detail]
    what = (
        f"{' or '.join(labels)} changed: {'; '.join(why for _, why in detail)}; windows of "
        f"{window} samples"
    )
    return _motion_spans(log, flags, window, what)


def _white_from_mad(mad: FloatArray) -> FloatArray:
    """:func:`_white_sd`'s σ from a MAD of the first differences that is > 0 (shape (C,)):
    the same arithmetic, so a smaller MAD gives a σ no larger."""
    robust: FloatArray = 1.4826 * mad
    white: FloatArray = robust / math.sqrt(2.0)
    return white


def _motion_flags(
    log: ImuLog,
    gyro_scan: tuple[FloatArray, FloatArray] | None,
    accel_scan: tuple[FloatArray, FloatArray],
    window: int,
) -> tuple[npt.NDArray[np.bool_], list[tuple[str, str]]]:
    """Which windows move (shape (W,)), from each sensor's window means (W, 3) and
    white noise σ (3,); and per check that fired, its label and the worst window."""
    flags = np.zeros(accel_scan[0].shape[0], dtype=bool)
    detail: list[tuple[str, str]] = []
    if gyro_scan is not None:
        excess, why = _rate_motion(gyro_scan, window, log.gyro_unit)
        if why is not None:
            detail.append(("angular rate", why))
        flags |= excess > 1.0
    tilt = _tilt_motion(accel_scan[0], accel_scan[1], window)
    if tilt is not None:
        excess, why = tilt
        if why is not None:
            detail.append(("gravity direction", why))
        flags |= excess > 1.0
    return flags, detail
