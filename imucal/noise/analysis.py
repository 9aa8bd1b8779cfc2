"""Noise characterisation of one static log: checks, Allan curves, fits, noise file data.

:func:`analyse_log` is what ``imucal allan`` runs per unit: it refuses logs that cannot
give a meaningful curve (too short, saturated, moving), pools gap-free segments when
gaps are allowed, computes the overlapping Allan deviation of every axis and fits the
noise model (:mod:`imucal.noise.model`) to each.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from imucal.errors import NoiseError
from imucal.io.logs import ImuLog
from imucal.io.validation import find_gaps, find_saturation, split_at_gaps
from imucal.noise.adev import (
    DENSE_PER_DECADE,
    MIN_AVERAGES,
    AllanResult,
    TauSpec,
    allan_deviation,
)
from imucal.noise.files import AXES, AxisNoise, GaussMarkov, UnitNoise
from imucal.noise.model import NoiseFit, fit_noise

FloatArray = npt.NDArray[np.float64]

#: Window of the motion check, s.
MOTION_WINDOW_S = 1.0
#: A window is moving when its mean rate departs from the record's median by more than
#: max(MOTION_SIGMAS robust standard deviations of the window means, GYRO_FLOOR_RAD_S).
MOTION_SIGMAS = 8.0
GYRO_FLOOR_RAD_S = math.radians(0.2)
#: ... or its mean specific force turns away from the median direction by more than
#: max(MOTION_SIGMAS robust deviations, TILT_FLOOR_DEG).
TILT_FLOOR_DEG = 1.0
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


def _round(value: float | None) -> float | None:
    return None if value is None else float(f"{value:.6g}")


def axis_extras(fit: NoiseFit, allan: AllanResult, channel: int) -> dict[str, Any]:
    """The extra YAML keys of one axis (see :meth:`UnitAnalysis.extras`)."""
    terms = fit.terms
    gm = fit.gauss_markov
    uncertainty: dict[str, Any] = {
        name: _round(terms[name].sigma)
        for name in ("white_noise_density", "bias_instability", "random_walk")
    }
    uncertainty["gauss_markov"] = (
        None
        if gm.sigma is None
        else {"sigma": _round(gm.sigma_sigma), "tau_c": _round(gm.tau_c_sigma)}
    )
    tangent = fit.tangent
    return {
        "quantization": _round(terms["quantization"].value),
        "rate_ramp": _round(terms["rate_ramp"].value),
        "uncertainty": {
            **uncertainty,
            "quantization": _round(terms["quantization"].sigma),
            "rate_ramp": _round(terms["rate_ramp"].sigma),
            "level": "1 sigma",
        },
        "tangent": {
            "white_noise_density": _round(tangent.white_noise_density),
            "white_noise_tau_s": _round(tangent.white_noise_tau_s),
            "bias_instability": _round(tangent.bias_instability),
            "bias_instability_tau_s": _round(tangent.bias_instability_tau_s),
            "random_walk": _round(tangent.random_walk),
            "random_walk_tau_s": _round(tangent.random_walk_tau_s),
            "gauss_markov_shortcut": {
                "sigma": _round(tangent.gauss_markov_sigma),
                "tau_c": _round(tangent.gauss_markov_tau_c),
            },
        },
        "fit": {"chi2": _round(fit.chi2), "dof": fit.dof},
        "allan": {
            "tau_s": [_round(float(v)) for v in allan.tau_s],
            "adev": [_round(float(v)) for v in allan.adev[:, channel]],
            "ci_low": [_round(float(v)) for v in allan.ci_low[:, channel]],
            "ci_high": [_round(float(v)) for v in allan.ci_high[:, channel]],
            "edf": [_round(float(v)) for v in allan.edf[:, channel]],
            "ci": round(allan.ci, 4),
        },
    }


# ------------------------------------------------------------------------------ checks


def _window_means(values: FloatArray, window: int) -> FloatArray:
    """Means of consecutive windows of ``window`` rows, shape (N // window, C).

    ``np.add.reduceat`` sums each window serially, in one pass over the rows: about
    four times faster than the mean over the middle axis of an (n, window, C) reshape
    (last-bit differences only).
    """
    n = (values.shape[0] // window) * window
    sums = np.add.reduceat(values[:n], np.arange(0, n, window), axis=0)
    means: FloatArray = sums / window
    return means


def _robust_sd(x: FloatArray) -> FloatArray:
    med = np.median(x, axis=0)
    sd: FloatArray = 1.4826 * np.median(np.abs(x - med), axis=0)
    return sd


def find_motion(log: ImuLog, *, window_s: float = MOTION_WINDOW_S) -> list[MotionSpan]:
    """Stretches of ``log`` in which the unit was not at rest.

    The log is cut into windows of ``window_s``; a window moves when its mean angular
    rate departs from the median of all window means by more than
    max(8 robust sd, 0.2 °/s) on any axis, or when its mean specific force points away
    from the median direction by more than max(8 robust sd, 1°). Bias drift of a resting
    unit moves the window means slowly and little; a turn, a tilt or a knock moves them
    far. Neighbouring moving windows are merged into one span.
    """
    rate = log.rate_hz
    window = max(2, round(window_s * rate))
    if log.n_samples < 4 * window:
        return []
    flags = np.zeros(log.n_samples // window, dtype=bool)
    detail = np.zeros(flags.shape[0])
    labels: list[str] = []
    if log.gyro is not None:
        means = _window_means(log.gyro, window)
        dev = np.abs(means - np.median(means, axis=0))
        limit = np.maximum(MOTION_SIGMAS * _robust_sd(means), GYRO_FLOOR_RAD_S)
        excess = np.max(dev / limit, axis=1)
        flags |= excess > 1.0
        detail = np.maximum(detail, excess)
        labels.append("angular rate")
    accel = _window_means(log.accel, window)
    norm = np.linalg.norm(accel, axis=1, keepdims=True)
    if np.all(norm > 0):
        direction = accel / norm
        ref = np.median(direction, axis=0)
        ref /= np.linalg.norm(ref)
        angle = np.degrees(np.arccos(np.clip(direction @ ref, -1.0, 1.0)))
        limit_deg = max(MOTION_SIGMAS * float(_robust_sd(angle[:, None])[0]), TILT_FLOOR_DEG)
        flags |= angle > limit_deg
        labels.append("gravity direction")
    if not flags.any():
        return []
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
                what=f"{' or '.join(labels)} changed",
            )
        )
    return spans


def _may_clip(values: FloatArray, min_run: int = 3) -> bool:
    """Cheap pre-test: could any axis hold a flat run of ``min_run`` samples at its extreme?

    A run needs at least ``min_run`` samples equal to the axis minimum or maximum; an
    unclipped noisy axis reaches each extreme about once. Only then is the (slower)
    :func:`imucal.io.validation.find_saturation` asked. Axes that are constant or hold
    a NaN are passed over (the Allan deviation refuses NaN samples with their row).
    """
    # compiled one-pass scan (numba, loaded here, as the Allan deviation needs it next)
    from imucal.noise.scan_kernel import extremes

    if values.shape[0] == 0:
        return False
    low, high, n_low, n_high, has_nan = extremes(values)
    for axis in range(values.shape[1]):
        if has_nan[axis] or low[axis] == high[axis]:
            continue
        if n_high[axis] >= min_run or n_low[axis] >= min_run:
            return True
    return False


def load_kernels() -> None:
    """Load the compiled loops of the checks and the Allan deviation (numba, ~1 s once
    per process; see :func:`imucal.noise.adev.load_kernels`)."""
    from imucal.noise import adev
    from imucal.noise.scan_kernel import extremes

    extremes(np.zeros((4, 3)))
    adev.load_kernels()


def check_log(log: ImuLog) -> None:
    """Refuse a log that is saturated or not static (the message names where).

    Raises
    ------
    NoiseError
        Saturated samples (axis, fraction, time of the first) or motion (time spans).
    """
    where = f"{log.source}: " if log.source is not None else ""
    sensors = [("accelerometer", log.accel)]
    if log.gyro is not None:
        sensors.insert(0, ("gyroscope", log.gyro))
    for name, values in sensors:
        if not _may_clip(values):
            continue
        saturation = find_saturation(values)
        if saturation.any:
            axis = AXES[int(np.argmax(saturation.fraction))]
            first = saturation.first_index
            assert first is not None
            t_s = (int(log.t_ns[first]) - int(log.t_ns[0])) * 1e-9
            raise NoiseError(
                f"{where}{name} saturates: {100 * float(saturation.fraction.max()):.3g} % of "
                f"the {axis} samples sit at the clipping level, the first at {t_s:.3f} s "
                f"(sample {first}); clipped samples bias the Allan curve"
            )
    spans = find_motion(log)
    if spans:
        listed = "; ".join(
            f"{s.start_s:.1f} s to {s.end_s:.1f} s (t_ns {s.start_ns} to {s.end_ns})"
            for s in spans[:5]
        )
        more = f" and {len(spans) - 5} more" if len(spans) > 5 else ""
        raise NoiseError(
            f"{where}the unit is not static: it moves from {listed}{more} after the first "
            f"sample ({spans[0].what}); Allan analysis needs a unit at rest"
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
        white_noise_density=_round(terms["white_noise_density"].value),
        bias_instability=_round(terms["bias_instability"].value),
        random_walk=_round(terms["random_walk"].value),
        gauss_markov=None
        if gm.sigma is None or gm.tau_c is None
        else GaussMarkov(
            sigma=float(f"{gm.sigma:.6g}"),
            tau_c=float(f"{gm.tau_c:.6g}"),
            beta=float(f"{1.0 / float(f'{gm.tau_c:.6g}'):.6g}"),
        ),
        absent=absent,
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
    gaps = find_gaps(log.t_ns, max_interval_factor=max_interval_factor)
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
    if check:
        check_log(log)
    intervals = np.diff(log.t_ns)
    if gaps:
        keep = np.ones(intervals.shape[0], dtype=bool)
        keep[[g.index for g in gaps]] = False
        intervals = intervals[keep]
    rate_hz = 1e9 / float(np.median(intervals))
    del intervals  # 8 bytes a sample, not to be held through the Allan deviation
    sensors: dict[str, SensorAnalysis] = {}
    data: list[tuple[str, FloatArray, str]] = [("accelerometer", log.accel, log.accel_unit)]
    if log.gyro is not None:
        data.insert(0, ("gyroscope", log.gyro, str(log.gyro_unit)))
    for name, values, unit_label in data:
        if progress is not None:
            progress(f"{log.unit}: {name} Allan deviation ({log.n_samples} samples) ...")
        try:
            allan = allan_deviation(
                values,
                rate_hz,
                taus,
                segments=segments,
                min_averages=MIN_AVERAGES,
                per_decade=per_decade,
            )
        except NoiseError as exc:
            raise NoiseError(f"{where}{exc}") from exc
        if allan.m.size < MIN_FIT_POINTS:
            need_s = (2 ** (MIN_FIT_POINTS - 1)) * MIN_AVERAGES / rate_hz
            raise NoiseError(
                f"{where}{allan.m.size} Allan points are too few to fit the noise model: "
                f"need at least {MIN_FIT_POINTS}, i.e. a record of {need_s:.3g} s at "
                f"{rate_hz:.4g} Hz; this one lasts {log.duration_s:.3g} s"
            )
        fits = {
            axis: fit_noise(allan.tau_s, allan.avar[:, c], allan.edf[:, c], dt_s=1.0 / rate_hz)
            for c, axis in enumerate(AXES)
        }
        sensors[name] = SensorAnalysis(
            sensor=name,
            unit_label=UNITS[name] if unit_label != "counts" else "counts",
            allan=allan,
            fits=fits,
        )
    noise = UnitNoise(
        unit=log.unit,
        gyroscope=None
        if "gyroscope" not in sensors
        else {a: _axis_noise(f) for a, f in sensors["gyroscope"].fits.items()},
        accelerometer={a: _axis_noise(f) for a, f in sensors["accelerometer"].fits.items()},
        source={
            "path": None if log.source is None else str(log.source),
            "samples": log.n_samples,
            "rate_hz": round(rate_hz, 9),
            "duration_s": round(log.duration_s, 9),
            "segments": len(segments),
        },
    )
    return UnitAnalysis(
        unit=log.unit,
        noise=noise,
        sensors=sensors,
        rate_hz=rate_hz,
        segments=segments,
        notes=notes,
    )
