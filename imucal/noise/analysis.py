"""Noise characterisation of one static log: checks, Allan curves, fits, noise file data.

:func:`analyse_log` is what ``imucal allan`` runs per unit: it refuses logs that cannot
give a meaningful curve (too short, saturated, moving), pools gap-free segments when
gaps are allowed, computes the overlapping Allan deviation of every axis and fits the
noise model (:mod:`imucal.noise.model`) to each.
"""

from __future__ import annotations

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
from imucal.noise.motion import (  # noqa: F401  (moved there; the names stay importable here)
    MOTION_DRIFT_CAP,
    MOTION_MIN_SAMPLES,
    MOTION_NEIGHBOURS,
    MOTION_SIGMAS,
    MOTION_WINDOW_S,
    MotionSpan,
    _local_median,
    _motion_flags,
    _motion_spans,
    _rate_excess,
    _rate_motion,
    _robust_sd,
    _tilt_motion,
    _white_from_mad,
    _white_sd,
    _white_sd_numpy,
    _window_means,
    find_motion,
    motion_window,
)

FloatArray = npt.NDArray[np.float64]

#: Fewest Allan points a fit needs.
MIN_FIT_POINTS = 6

UNITS = {"gyroscope": "rad/s", "accelerometer": "m/s^2"}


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
