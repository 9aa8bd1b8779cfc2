"""Noise characterisation of one static log: checks, Allan curves, fits, noise file data.

:func:`analyse_log` is what ``imucal allan`` runs per unit: it refuses logs that cannot
give a meaningful curve (too short, saturated, moving), pools gap-free segments when
gaps are allowed, computes the overlapping Allan deviation of every axis and fits the
noise model (:mod:`imucal.noise.model`) to each.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from imucal.errors import NoiseError
from imucal.io.logs import ImuLog
from imucal.io.validation import AxisRanges, Gap, find_gaps, find_saturation, split_at_gaps
from imucal.noise.adev import (
    DENSE_PER_DECADE,
    MIN_AVERAGES,
    AllanResult,
    KnownSums,
    TauSpec,
    allan_deviation,
)
from imucal.noise.files import AXES, AxisNoise, GaussMarkov, UnitNoise
from imucal.noise.model import NoiseFit, fit_noise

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
#: Fewest Allan points a fit needs.
MIN_FIT_POINTS = 6

UNITS = {"gyroscope": "rad/s", "accelerometer": "m/s^2"}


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


@dataclass(frozen=True)
class SensorAnalysis:
    """Allan curve and per-axis fits of one three-axis sensor.

    Attributes
    ----------
    sensor
        "gyroscope" or "accelerometer".
    unit_label
        Physical unit of the samples ("rad/s", "m/s^2" or "counts").
    allan
        The Allan deviation of the three axes (channels x, y, z).
    fits
        Axis name -> noise fit.
    """

    sensor: str
    unit_label: str
    allan: AllanResult
    fits: dict[str, NoiseFit]


@dataclass(frozen=True)
class UnitAnalysis:
    """Result of :func:`analyse_log`.

    Attributes
    ----------
    unit
        Unit name.
    noise
        The ``imucal.noise/1`` content.
    sensors
        Sensor name -> analysis (gyroscope first when present).
    rate_hz
        Sampling rate used, Hz.
    segments
        Contiguous pieces analysed (one unless gaps were allowed).
    notes
        Remarks for the user (gaps pooled, terms absent, ...).
    """

    unit: str
    noise: UnitNoise
    sensors: dict[str, SensorAnalysis]
    rate_hz: float
    segments: list[slice]
    notes: list[str] = field(default_factory=list)

    def extras(self) -> dict[str, dict[str, dict[str, Any]]]:
        """Per-axis keys beyond SPEC §3: uncertainties, Q and R, tangents, the curve."""
        out: dict[str, dict[str, dict[str, Any]]] = {}
        for name, analysis in self.sensors.items():
            out[name] = {}
            for c, axis in enumerate(AXES):
                out[name][axis] = axis_extras(analysis.fits[axis], analysis.allan, c)
        return out


def _full(value: float | None) -> float | None:
    """``value`` as a plain float, unrounded: YAML writes it as the shortest decimal that
    reads back to the same double (Python's ``repr``)."""
    return None if value is None else float(value)


def _fit_keys(fit: NoiseFit) -> dict[str, Any]:
    out: dict[str, Any] = {"chi2": _full(fit.chi2), "dof": fit.dof}
    a = fit.adequacy
    if a is not None:
        out.update(
            chi2_per_dof=a.chi2_per_dof,
            inside_1sigma=a.inside_1sigma,
            inside_3sigma=a.inside_3sigma,
            within_10_percent=a.within_10_percent,
            within_10_percent_expected=a.within_10_percent_expected,
            failing_tau_s=list(a.failing_tau_s),
            adequate=a.adequate,
            criterion="adequate when the model lies inside the curve's 3-sigma interval "
            "(exact chi-square tail of each estimate) at all but 10 % of the taus",
        )
    return out


def inadequate_axes(sensors: dict[str, SensorAnalysis]) -> list[str]:
    """One warning per axis whose model does not describe its curve, with the taus."""
    out = []
    for name, analysis in sensors.items():
        for axis, fit in analysis.fits.items():  # x, y, z (x alone for one series)
            a = fit.adequacy
            if a is not None and not a.adequate:
                taus = ", ".join(f"{t:.4g}" for t in a.failing_tau_s)
                out.append(
                    f"{name} {axis}: the noise model does not describe the Allan curve: "
                    f"outside its 3-sigma interval at tau {taus} s "
                    f"({100 * (1 - a.inside_3sigma):.0f} % of the taus; chi2/dof "
                    f"{a.chi2_per_dof:.3g}); absent terms there are not identified, not "
                    "ruled out"
                )
    return out


def axis_extras(fit: NoiseFit, allan: AllanResult, channel: int) -> dict[str, Any]:
    """The extra YAML keys of one axis (see :meth:`UnitAnalysis.extras`)."""
    terms = fit.terms
    gm = fit.gauss_markov
    uncertainty: dict[str, Any] = {
        name: _full(terms[name].sigma)
        for name in ("white_noise_density", "bias_instability", "random_walk")
    }
    uncertainty["gauss_markov"] = (
        None
        if gm.sigma is None
        else {"sigma": _full(gm.sigma_sigma), "tau_c": _full(gm.tau_c_sigma)}
    )
    tangent = fit.tangent
    more = [
        {
            "sigma": _full(g.sigma),
            "tau_c": _full(g.tau_c),
            "beta": None if g.tau_c is None else 1.0 / g.tau_c,
            "sigma_uncertainty": _full(g.sigma_sigma),
            "tau_c_uncertainty": _full(g.tau_c_sigma),
        }
        for g in fit.more_gauss_markov
    ]
    extra: dict[str, Any] = {}
    if more:
        extra["gauss_markov_more"] = more
    if fit.bounds:
        extra["upper_bound"] = {name: _full(value) for name, value in fit.bounds.items()}
    return {
        **extra,
        "quantization": _full(terms["quantization"].value),
        "rate_ramp": _full(terms["rate_ramp"].value),
        "uncertainty": {
            **uncertainty,
            "quantization": _full(terms["quantization"].sigma),
            "rate_ramp": _full(terms["rate_ramp"].sigma),
            "level": "1 sigma",
        },
        "tangent": {
            "white_noise_density": _full(tangent.white_noise_density),
            "white_noise_tau_s": _full(tangent.white_noise_tau_s),
            "bias_instability": _full(tangent.bias_instability),
            "bias_instability_tau_s": _full(tangent.bias_instability_tau_s),
            "random_walk": _full(tangent.random_walk),
            "random_walk_tau_s": _full(tangent.random_walk_tau_s),
            "gauss_markov_shortcut": {
                "sigma": _full(tangent.gauss_markov_sigma),
                "tau_c": _full(tangent.gauss_markov_tau_c),
            },
        },
        "fit": _fit_keys(fit),
        "allan": {
            "tau_s": [_full(float(v)) for v in allan.tau_s],
            "adev": [_full(float(v)) for v in allan.adev[:, channel]],
            "ci_low": [_full(float(v)) for v in allan.ci_low[:, channel]],
            "ci_high": [_full(float(v)) for v in allan.ci_high[:, channel]],
            "edf": [_full(float(v)) for v in allan.edf[:, channel]],
            "ci": float(allan.ci),
        },
    }


# ------------------------------------------------------------------------------ checks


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


def _may_clip(values: FloatArray, min_run: int = 3, ranges: AxisRanges | None = None) -> bool:
    """Cheap pre-test: could any axis hold a flat run of ``min_run`` samples at its extreme?

    A run needs at least ``min_run`` samples equal to the axis minimum or maximum; an
    unclipped noisy axis reaches each extreme about once. Only then is the (slower)
    :func:`imucal.io.validation.find_saturation` asked. Axes that are constant or hold
    a NaN are passed over (the Allan deviation refuses NaN samples with their row).
    ``ranges``: the compiled scan's result if already computed (the unit check's).
    """
    if values.shape[0] == 0:
        return False
    if ranges is None:  # one compiled pass (numba, as the Allan deviation needs it next)
        ranges = AxisRanges.of(values)
    low, high = ranges.low, ranges.high
    n_low, n_high, has_nan = ranges.n_low, ranges.n_high, ranges.has_nan
    for axis in range(values.shape[1]):
        if has_nan[axis] or low[axis] == high[axis]:
            continue
        if n_high[axis] >= min_run or n_low[axis] >= min_run:
            return True
    return False


def load_kernels() -> None:
    """Load the compiled loops of the checks and the Allan deviation (numba, ~1 s once
    per process; see :func:`imucal.noise.adev.load_kernels`): those every analysis of a
    log runs. The exact order statistics (also the unit check's) load with the first
    of them; the unit check's window scan and the motion check's noise bound, which
    only long logs need (and not every one of them), load on first use, so that a first
    run on a short log does not compile them."""
    from imucal.noise import adev
    from imucal.noise.robust_kernel import diff_median_mad, running_median
    from imucal.noise.scan_kernel import extremes, window_sums

    extremes(np.zeros((4, 3)))
    window_sums(np.zeros((4, 3)), 2)
    diff_median_mad(np.zeros((4, 3)))
    running_median(np.zeros((4, 3)), 3)
    adev.load_kernels()


def refuse_saturation(log: ImuLog, name: str, values: FloatArray) -> None:
    """:class:`NoiseError` when samples of ``values`` (shape (N, 3), sensor ``name`` of
    ``log``) sit at the clipping level (:func:`imucal.io.validation.find_saturation`):
    the axis, the fraction and the time of the first are named."""
    saturation = find_saturation(values)
    if saturation.any:
        where = f"{log.source}: " if log.source is not None else ""
        axis = AXES[int(np.argmax(saturation.fraction))]
        first = saturation.first_index
        assert first is not None
        t_s = (int(log.t_ns[first]) - int(log.t_ns[0])) * 1e-9
        raise NoiseError(
            f"{where}{name} saturates: {100 * float(saturation.fraction.max()):.3g} % of "
            f"the {axis} samples sit at the clipping level, the first at {t_s:.3f} s "
            f"(sample {first}); clipped samples bias the Allan curve"
        )


def check_log(
    log: ImuLog, *, motion: bool = True, ranges: dict[str, AxisRanges] | None = None
) -> None:
    """Refuse a log that is saturated or (with ``motion``) not static (the message names
    where). ``ranges``: sensor name -> its :class:`~imucal.io.validation.AxisRanges` if
    already computed (shared with the unit check).

    Raises
    ------
    NoiseError
        Saturated samples (axis, fraction, time of the first) or motion (time spans).
    """
    where = f"{log.source}: " if log.source is not None else ""
    sensors = [("accelerometer", log.accel)]
    if log.gyro is not None:
        sensors.insert(0, ("gyroscope", log.gyro))
    from imucal.threads import concurrently

    known = ranges or {}
    clips = concurrently(
        *[lambda v=values, n=name: _may_clip(v, ranges=known.get(n)) for name, values in sensors]
    )
    for (name, values), may_clip in zip(sensors, clips, strict=True):
        if may_clip:
            refuse_saturation(log, name, values)
    spans = find_motion(log) if motion else []
    if spans:
        listed = "; ".join(
            f"{s.start_s:.1f} s to {s.end_s:.1f} s (t_ns {s.start_ns} to {s.end_ns})"
            for s in spans[:5]
        )
        more = f" and {len(spans) - 5} more" if len(spans) > 5 else ""
        raise NoiseError(
            f"{where}the unit is not static: it moves from {listed}{more} after the first "
            f"sample ({spans[0].what}); Allan analysis needs a unit at rest (if it was at "
            f"rest, or the series is not an IMU channel, --assume-static skips this check)"
        )


# ------------------------------------------------------------------------------ analysis


def _axis_noise(fit: NoiseFit) -> AxisNoise:
    terms = fit.terms
    gm = fit.gauss_markov
    absent = {
        name: terms[name].reason or ""
        for name in (
            "white_noise_density",
            "bias_instability",
            "random_walk",
            "quantization",
            "rate_ramp",
        )
        if terms[name].value is None
    }
    if gm.sigma is None:
        absent["gauss_markov"] = gm.reason or ""
    return AxisNoise(
        white_noise_density=_full(terms["white_noise_density"].value),
        bias_instability=_full(terms["bias_instability"].value),
        random_walk=_full(terms["random_walk"].value),
        gauss_markov=None
        if gm.sigma is None or gm.tau_c is None
        else GaussMarkov(
            sigma=float(gm.sigma),
            tau_c=float(gm.tau_c),
            beta=1.0 / float(gm.tau_c),
        ),
        absent=absent,
    )


def _segments(
    log: ImuLog, where: str, *, allow_gaps: bool, max_interval_factor: float
) -> tuple[list[Gap], list[slice], list[str]]:
    """The log's gaps, its gap-free segments (sample slices) and a note on their pooling;
    :class:`NoiseError` (prefixed with ``where``) for a gap unless ``allow_gaps``."""
    gaps = find_gaps(
        log.t_ns, max_interval_factor=max_interval_factor, median_ns=log.median_interval_ns
    )
    notes: list[str] = []
    if gaps and not allow_gaps:
        g = gaps[0]
        t_s = (g.start_ns - int(log.t_ns[0])) * 1e-9
        raise NoiseError(
            f"{where}{len(gaps)} gap(s) in the timestamps, the first of {g.duration_s:.3g} s "
            f"after sample {g.index} ({t_s:.3f} s, t_ns {g.start_ns}); use --allow-gaps to "
            f"analyse the gap-free segments"
        )
    segments = split_at_gaps(log.t_ns, gaps) if gaps else [slice(0, log.n_samples)]
    if gaps:
        lengths = [s.stop - s.start for s in segments]
        notes.append(
            f"{len(gaps)} gap(s): {len(segments)} segments pooled (longest {max(lengths)} "
            f"samples); the longest tau is set by the longest segment"
        )
    return gaps, segments, notes


def _checked_warnings(
    log: ImuLog,
    *,
    check: bool,
    assume_static: bool,
    warnings: Sequence[str],
    ranges: dict[str, AxisRanges] | None = None,
) -> list[str]:
    """Run :func:`check_log` (without the motion check when ``assume_static``) when
    ``check``; the noise file's warnings: ``warnings`` and that the check was skipped."""
    file_warnings = list(warnings)
    if check:
        check_log(log, motion=not assume_static, ranges=ranges)
        if assume_static:
            file_warnings.append(
                "static check skipped (--assume-static): the curve is valid only if the "
                "unit was at rest (or the series is not an IMU channel)"
            )
    return file_warnings


def _sample_rate_hz(log: ImuLog, gaps: Sequence[Gap]) -> float:
    """Sampling rate, Hz: from the median interval, without the gaps' intervals."""
    if not gaps:
        return 1e9 / log.median_interval_ns  # that of all the intervals, computed once
    intervals = np.diff(log.t_ns)
    keep = np.ones(intervals.shape[0], dtype=bool)
    keep[[g.index for g in gaps]] = False
    return 1e9 / float(np.median(intervals[keep]))


@dataclass(frozen=True)
class _CurveSpec:
    """How the Allan curves of a log are computed.

    Attributes
    ----------
    rate_hz
        Sampling rate, Hz.
    taus
        Tau specification (:func:`imucal.noise.adev.averaging_factors`).
    per_decade
        Points per decade of ``taus="dense"``.
    segments
        Gap-free sample slices pooled.
    where
        Prefix of error messages (the log's path).
    """

    rate_hz: float
    taus: TauSpec
    per_decade: int
    segments: list[slice]
    where: str


def _sensor_analysis(
    log: ImuLog,
    sensor: str,
    values: FloatArray,
    unit_label: str,
    spec: _CurveSpec,
    work: list[FloatArray],
    known: KnownSums | None = None,
) -> SensorAnalysis:
    """Allan deviation of one sensor's ``values`` (shape (N, 3), or (N, 1) for one
    series: axis x alone; ``unit_label``) and the noise fit of each axis; ``work`` holds
    the running-sum buffers shared by the sensors; ``known`` sums of squares computed
    ahead (:class:`~imucal.noise.adev.KnownSums`). :class:`NoiseError` when the record
    gives fewer than ``MIN_FIT_POINTS`` taus."""
    try:
        allan = allan_deviation(
            values,
            spec.rate_hz,
            spec.taus,
            segments=spec.segments,
            min_averages=MIN_AVERAGES,
            per_decade=spec.per_decade,
            work=work,
            known=known,
        )
    except NoiseError as exc:
        raise NoiseError(f"{spec.where}{exc}") from exc
    if allan.m.size < MIN_FIT_POINTS:
        need_s = (2 ** (MIN_FIT_POINTS - 1)) * MIN_AVERAGES / spec.rate_hz
        raise NoiseError(
            f"{spec.where}{allan.m.size} Allan points are too few to fit the noise model: "
            f"need at least {MIN_FIT_POINTS}, i.e. a record of {need_s:.3g} s at "
            f"{spec.rate_hz:.4g} Hz; this one lasts {log.duration_s:.3g} s"
        )
    fits = {  # x, y, z (x alone for one series)
        axis: fit_noise(allan.tau_s, allan.avar[:, c], allan.edf[:, c], dt_s=1.0 / spec.rate_hz)
        for c, axis in enumerate(AXES[: values.shape[1]])
    }
    return SensorAnalysis(
        sensor=sensor,
        unit_label=UNITS[sensor] if unit_label != "counts" else "counts",
        allan=allan,
        fits=fits,
    )


def _unit_noise(
    log: ImuLog,
    sensors: dict[str, SensorAnalysis],
    spec: _CurveSpec,
    file_warnings: list[str],
) -> UnitNoise:
    """The noise file's data of the unit: each axis' terms, the source, the warnings."""
    return UnitNoise(
        unit=log.unit,
        gyroscope=None
        if "gyroscope" not in sensors
        else {a: _axis_noise(f) for a, f in sensors["gyroscope"].fits.items()},
        accelerometer={a: _axis_noise(f) for a, f in sensors["accelerometer"].fits.items()},
        source={
            "path": None if log.source is None else str(log.source),
            "samples": log.n_samples,
            "rate_hz": round(spec.rate_hz, 9),
            "duration_s": round(log.duration_s, 9),
            "segments": len(spec.segments),
        },
        warnings=tuple(file_warnings),
    )


def analyse_log(
    log: ImuLog,
    *,
    taus: TauSpec = "octave",
    per_decade: int = DENSE_PER_DECADE,
    allow_gaps: bool = False,
    max_interval_factor: float = 1.5,
    check: bool = True,
    progress: Callable[[str], None] | None = None,
    assume_static: bool = False,
    warnings: Sequence[str] = (),
    ranges: dict[str, AxisRanges] | None = None,
    known: Callable[[str], KnownSums | None] | None = None,
) -> UnitAnalysis:
    """Allan deviation and noise terms of every axis of a static log.

    Parameters
    ----------
    log
        The log (gyro rad/s, accel m/s², or counts).
    taus
        Tau specification (:func:`imucal.noise.adev.averaging_factors`).
    per_decade
        Points per decade of ``taus="dense"``.
    allow_gaps
        Pool the gap-free segments; otherwise a gap is an error.
    max_interval_factor
        An interval longer than this many median intervals is a gap.
    check
        Refuse saturated and moving logs (:func:`check_log`).
    progress
        Called with progress lines.
    assume_static
        Skip the motion check (saturation is still refused): the warning goes into
        ``notes`` and into the noise file's ``warnings``.
    warnings
        Further warnings for the noise file (e.g. units not checked).
    ranges
        Sensor name -> :class:`~imucal.io.validation.AxisRanges` of ``log``'s values, if
        already computed (the saturation check reuses them).
    known
        Sensor name -> sums of squares of its channels computed ahead from ``log``'s
        arrays (:class:`imucal.noise.stream.CurveStream.known`, called once the checks
        passed); the curves are the same bit for bit without them.

    Returns
    -------
    UnitAnalysis

    Raises
    ------
    NoiseError
        Gaps (unless allowed), saturation, motion, or a record too short for the taus.
    """
    where = f"{log.source}: " if log.source is not None else ""
    if log.n_samples < 2:
        raise NoiseError(f"{where}fewer than two samples")
    gaps, segments, notes = _segments(
        log, where, allow_gaps=allow_gaps, max_interval_factor=max_interval_factor
    )
    rate_hz = _sample_rate_hz(log, gaps)
    spec = _CurveSpec(rate_hz, taus, per_decade, segments, where)
    data: list[tuple[str, FloatArray, str]] = [("accelerometer", log.accel, log.accel_unit)]
    if log.gyro is not None:
        data.insert(0, ("gyroscope", log.gyro, str(log.gyro_unit)))

    def curves() -> dict[str, SensorAnalysis]:
        work: list[FloatArray] = []  # the running-sum buffers, shared by the sensors
        done: dict[str, SensorAnalysis] = {}
        for name, values, unit_label in data:
            ahead = None if known is None else known(name)
            done[name] = _sensor_analysis(log, name, values, unit_label, spec, work, ahead)
        return done

    # the curves and fits on a thread while the checks run on this one (they depend on
    # nothing the checks decide): a refused log is refused by the checks as before, its
    # curves dropped; otherwise their result, or their error, comes after the checks
    with ThreadPoolExecutor(max_workers=1, thread_name_prefix="imucal-curves") as pool:
        future = pool.submit(curves)
        file_warnings = _checked_warnings(
            log, check=check, assume_static=assume_static, warnings=warnings, ranges=ranges
        )
        for name, _values, _unit in data:
            if progress is not None:
                progress(f"{log.unit}: {name} Allan deviation ({log.n_samples} samples) ...")
        sensors = future.result()
    file_warnings += inadequate_axes(sensors)
    return UnitAnalysis(
        unit=log.unit,
        noise=_unit_noise(log, sensors, spec, file_warnings),
        sensors=sensors,
        rate_hz=rate_hz,
        segments=segments,
        notes=notes,
    )
