"""The whole multi-position calibration of ``imucal align``: logs in, results out.

Per body (the units recorded together on one rigid body on a common clock):

1. the units' samples are matched by timestamp within a tolerance onto the first
   unit's timeline (over the time all of them cover);
2. the initial rest is checked; the static detector (:mod:`imucal.calibration.static`)
   is run for each threshold multiplier k; the poses common to all units are kept and
   each unit's accelerometer is fitted; the k with the lowest total normalised residual
   wins;
3. the poses are checked for count, spread and saturation;
4. each gyroscope is calibrated from the moves (or a turntable, or bias only);
5. every further unit's A_mn relative to the first unit is estimated.

Nothing here reads or writes files.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np
import numpy.typing as npt

from imucal.calibration.accelerometer import AccelFit, calibrated_directions, fit_accelerometer
from imucal.calibration.alignment import AlignmentFit, align_units, wahba_covariance_from_inputs
from imucal.calibration.files import (
    Alignment,
    CalibrationFile,
    SensorCorrection,
    UnitCalibration,
)
from imucal.calibration.gyroscope import (
    MIN_AXIS_ROTATION_DEG,
    GyroFit,
    TurntableSegment,
    fit_gyro_moves,
    fit_gyro_turntable,
)
from imucal.calibration.static import (
    MIN_POSES,
    RECOMMENDED_POSES,
    InitialRest,
    StaticInterval,
    check_initial_rest,
    check_pose_spread,
    detect_static,
    find_initial_rest,
    rolling_variance_norm,
    static_runs,
)
from imucal.constants import STANDARD_GRAVITY
from imucal.errors import CalibrationError
from imucal.io.logs import ImuLog
from imucal.io.validation import find_gaps, find_saturation

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

SWEEP_TOLERANCE = 1.25
"""Thresholds whose cost is within this factor of the lowest count as equally good; of
those, the one finding the most poses wins (fewer poses always fit a little better)."""

RATE_FLOOR_FACTOR = 3.0
"""Inflation of the gyro calibrations' misalignment 1σ used as floor of the rate A_mn."""

GyroMode = Literal["moves", "bias", "none", "turntable-rate", "turntable-angle"]


@dataclass(frozen=True)
class AlignSettings:
    """Options of the calibration.

    Attributes
    ----------
    gravity_m_s2
        Local gravity magnitude, m/s².
    initial_rest_s
        Length of the initial rest Tinit, s; ``None`` (default): found from the data
        (:func:`imucal.calibration.static.find_initial_rest`, the shortest over a body's
        units).
    window_s
        Length of the detector's centred variance window, s.
    min_rest_s
        Minimum duration of a static pose, s.
    thresholds
        Threshold multipliers k swept by the detector (static: variance < k·ς²_init).
    min_poses, recommended_poses
        Refuse below ``min_poses`` static poses, warn below ``recommended_poses``.
    match_tolerance_s
        Units' samples are matched when their timestamps differ by at most this, s
        (default: a quarter of the first unit's median sampling interval: on a common
        clock the samples of a body's units are (nearly) simultaneous).
    gyro_mode
        ``"moves"`` (scale and misalignment from the moves), ``"bias"`` (bias from the
        initial rest, identity matrix; rad/s logs only), ``"none"``, or a turntable mode:
        ``"turntable-rate"`` (segments at ``turntable_rate_rad_s``) or
        ``"turntable-angle"`` (each move turns by ``turntable_angle_rad``).
    turntable_rate_rad_s, turntable_angle_rad
        The turntable's known rate (rad/s) or angle per move (rad).
    min_axis_rotation_deg
        Each gyro axis must turn at least this much in total during the moves, degrees.
    alignment_rates
        Use the gyro rates during the moves in the A_mn estimate.
    check_gyro_unit
        Refuse a gyro declared in rad/s whose moves disagree with the poses by a unit
        factor (:func:`gyro_gain_from_poses`, ``GYRO_GAIN_RANGE``).
    """

    gravity_m_s2: float = STANDARD_GRAVITY
    initial_rest_s: float | None = None
    window_s: float = 1.0
    min_rest_s: float = 2.0
    thresholds: tuple[float, ...] = (2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0, 10.0)
    min_poses: int = MIN_POSES
    recommended_poses: int = RECOMMENDED_POSES
    match_tolerance_s: float | None = None
    gyro_mode: GyroMode = "moves"
    turntable_rate_rad_s: float | None = None
    turntable_angle_rad: float | None = None
    min_axis_rotation_deg: float = MIN_AXIS_ROTATION_DEG
    alignment_rates: bool = True
    check_gyro_unit: bool = True


@dataclass(frozen=True)
class MatchedBody:
    """The units of one body on a common timeline.

    Attributes
    ----------
    units
        Unit names, the reference (first) unit first.
    t_ns
        Shape (K,), the reference unit's timestamps that every unit matched, ns.
    accel, gyro
        Unit -> shape (K, 3) raw samples (gyro ``None`` for accelerometer-only units).
    unmatched
        Unit -> number of reference samples in the common time without a match.
    """

    units: tuple[str, ...]
    t_ns: IntArray
    accel: dict[str, FloatArray]
    gyro: dict[str, FloatArray | None]
    unmatched: dict[str, int]


@dataclass(frozen=True)
class UnitResult:
    """Calibration of one unit."""

    unit: str
    accel: AccelFit
    gyro: GyroFit | None
    gyro_correction: SensorCorrection | None
    initial_rest: InitialRest
    accel_raw_unit: str
    gyro_raw_unit: str | None


@dataclass(frozen=True)
class BodyResult:
    """Calibration of one body.

    Attributes
    ----------
    name
        Body name.
    units
        Unit names, reference first.
    t_ns
        Shape (K,), the common timeline, ns.
    intervals
        The static poses used, on the common timeline (the first is the initial rest's).
    threshold
        The chosen threshold multiplier k.
    sweep
        k -> (number of poses, total normalised residual) of every k tried (``nan`` cost
        when the poses were refused).
    alignments
        Further unit -> its A_mn relative to the reference unit.
    raw_accel
        Unit -> shape (K, 3) raw accelerometer samples on the common timeline (for plots).
    initial_rest_s
        The initial rest used, s (given, or found from the data).
    gyro_noise_rad_s
        Unit -> norm of the gyroscope's per-axis standard deviation over the initial
        rest, converted to rad/s with the gain the poses alone give (net gravity-direction
        change over the raw rotation path of the moves), so that it does not depend on
        the units declared nor on the gyro fit (units with a gyroscope).
    """

    name: str
    units: tuple[str, ...]
    t_ns: IntArray
    intervals: list[StaticInterval]
    threshold: float
    sweep: dict[float, tuple[int, float]]
    alignments: dict[str, AlignmentFit]
    raw_accel: dict[str, FloatArray]
    initial_rest_s: float = 0.0
    gyro_noise_rad_s: dict[str, float] = field(default_factory=dict)


@dataclass(frozen=True)
class AlignResult:
    """Everything ``imucal align`` found."""

    bodies: list[BodyResult]
    units: dict[str, UnitResult]
    warnings: list[str] = field(default_factory=list)
    gravity_m_s2: float = STANDARD_GRAVITY

    def to_calibration_file(self) -> CalibrationFile:
        """The ``imucal.calibration/1`` contents (SPEC §4)."""
        units = {
            name: UnitCalibration(accelerometer=r.accel.correction, gyroscope=r.gyro_correction)
            for name, r in self.units.items()
        }
        alignments = []
        for body in self.bodies:
            for unit, fit in body.alignments.items():
                extra: dict[str, object] = {
                    "poses": int(fit.gravity.count),
                    "gravity_euler_zyx_deg": _euler(fit.gravity.matrix),
                    "gravity_sigma_deg": fit.gravity.sigma_deg,
                }
                if fit.rates is not None:
                    extra["rates_euler_zyx_deg"] = _euler(fit.rates.matrix)
                    extra["rates_samples"] = int(fit.rates.count)
                    extra["gravity_rates_difference_deg"] = fit.difference_deg
                extra["sigma_frame"] = "rotation about the reference unit's x, y, z axes"
                alignments.append(
                    Alignment(
                        body=body.name,
                        reference=body.units[0],
                        unit=unit,
                        matrix=fit.matrix,
                        residual_deg=fit.residual_deg,
                        sigma_deg=fit.sigma_deg,
                        extra=extra,
                    )
                )
        return CalibrationFile(
            units=units,
            alignments=alignments,
            extra={"gravity_m_s2": self.gravity_m_s2},
        )

    def provenance(
        self,
        logs: Mapping[str, Path],
        settings: AlignSettings,
        bodies: Mapping[str, Sequence[str]] | None = None,
    ) -> dict[str, object]:
        """The ``source`` and ``static_poses`` keys that ``imucal align`` adds to the file.

        Parameters
        ----------
        logs
            Unit -> the log it was read from.
        settings
            The settings the calibration ran with (gravity m/s², rests s).
        bodies
            Body -> its units, written under ``source.bodies`` when given.

        Returns
        -------
        ``{"source": {...}, "static_poses": {body: {count, threshold_k, sweep,
        intervals_ns}}}``, plain values.
        """
        source: dict[str, object] = {"logs": {unit: str(path) for unit, path in logs.items()}}
        if bodies is not None:
            source["bodies"] = {body: list(units) for body, units in bodies.items()}
        source.update(
            gravity_m_s2=settings.gravity_m_s2,
            initial_rest_s=settings.initial_rest_s
            if settings.initial_rest_s is not None
            else min((b.initial_rest_s for b in self.bodies), default=0.0),
            initial_rest_found=settings.initial_rest_s is None,
            min_rest_s=settings.min_rest_s,
        )
        static_poses = {
            body.name: {
                "initial_rest_s": body.initial_rest_s,
                "count": len(body.intervals),
                "threshold_k": body.threshold,
                "sweep": [
                    {"k": k, "poses": n, "cost": None if math.isnan(c) else c}
                    for k, (n, c) in body.sweep.items()
                ],
                "intervals_ns": [[iv.start_ns, iv.end_ns] for iv in body.intervals],
            }
            for body in self.bodies
        }
        return {"source": source, "static_poses": static_poses}


def _euler(matrix: FloatArray) -> FloatArray:
    from scipy.spatial.transform import Rotation

    out: FloatArray = Rotation.from_matrix(matrix).as_euler("ZYX", degrees=True)
    return out


def _check_finite(log: ImuLog) -> None:
    for name, values in (("accelerometer", log.accel), ("gyroscope", log.gyro)):
        if values is None:
            continue
        bad = np.flatnonzero(~np.all(np.isfinite(values), axis=1))
        if bad.size:
            where = f" ({log.source})" if log.source is not None else ""
            raise CalibrationError(
                f"{log.unit}{where}: {name} sample {int(bad[0])} (t = {int(log.t_ns[bad[0]])} "
                f"ns) is not a finite number ({bad.size} such samples)"
            )


def match_units(logs: list[ImuLog], *, tolerance_s: float | None = None) -> MatchedBody:
    """Put the units of one body onto the first unit's timeline.

    Parameters
    ----------
    logs
        The body's logs, reference unit first.
    tolerance_s
        Maximum timestamp difference of matched samples, s (default: a quarter of the
        reference unit's median sampling interval).

    Raises
    ------
    CalibrationError
        Units that do not overlap in time, or whose timestamps mostly do not match.
    """
    for log in logs:
        _check_finite(log)
        if log.n_samples < 2:
            raise CalibrationError(f"{log.unit}: fewer than two samples")
    ref = logs[0]
    tol_ns = round((0.25 * ref.dt_s if tolerance_s is None else tolerance_s) * 1e9)
    start = max(int(log.t_ns[0]) for log in logs)
    stop = min(int(log.t_ns[-1]) for log in logs)
    if stop <= start:
        spans = ", ".join(
            f"{log.unit}: {log.t_ns[0] * 1e-9:.3f}..{log.t_ns[-1] * 1e-9:.3f} s" for log in logs
        )
        raise CalibrationError(f"the units of one body do not overlap in time ({spans})")
    keep = (ref.t_ns >= start - tol_ns) & (ref.t_ns <= stop + tol_ns)
    t_ref = ref.t_ns[keep]
    ok = np.ones(t_ref.shape[0], dtype=bool)
    indices: dict[str, IntArray] = {ref.unit: np.flatnonzero(keep)}
    unmatched: dict[str, int] = {ref.unit: 0}
    for log in logs[1:]:
        j = np.clip(np.searchsorted(log.t_ns, t_ref), 1, log.n_samples - 1)
        left = log.t_ns[j - 1]
        right = log.t_ns[j]
        nearest = np.where(np.abs(t_ref - left) <= np.abs(right - t_ref), j - 1, j)
        matched = np.abs(log.t_ns[nearest] - t_ref) <= tol_ns
        unmatched[log.unit] = int(np.count_nonzero(~matched))
        if np.count_nonzero(matched) < 0.5 * t_ref.shape[0]:
            raise CalibrationError(
                f"{log.unit}: only {np.count_nonzero(matched)} of {t_ref.shape[0]} samples "
                f"match {ref.unit}'s timestamps within {tol_ns * 1e-6:g} ms; the units of a "
                "body must be recorded on a common clock (or raise --match-tolerance-ms)"
            )
        ok &= matched
        indices[log.unit] = nearest.astype(np.int64)
    units = tuple(log.unit for log in logs)
    accel = {}
    gyro: dict[str, FloatArray | None] = {}
    for log in logs:
        idx = indices[log.unit][ok]
        accel[log.unit] = log.accel[idx]
        gyro[log.unit] = None if log.gyro is None else log.gyro[idx]
    return MatchedBody(units=units, t_ns=t_ref[ok], accel=accel, gyro=gyro, unmatched=unmatched)


def _pose_means(values: FloatArray, intervals: list[StaticInterval]) -> FloatArray:
    return np.array([values[i.slice].mean(axis=0) for i in intervals])


def _saturated_poses(values: FloatArray, intervals: list[StaticInterval]) -> list[tuple[int, int]]:
    """(pose, axis) pairs where most samples of the pose sit at that axis' log extreme."""
    hits = []
    top = values.max(axis=0)
    bottom = values.min(axis=0)
    for p, iv in enumerate(intervals):
        seg = values[iv.slice]
        for axis in range(3):
            at = (seg[:, axis] == top[axis]) | (seg[:, axis] == bottom[axis])
            if np.mean(at) >= 0.5:
                hits.append((p, axis))
    return hits


def _turntable_segments(
    t_ns: IntArray,
    gyro: FloatArray,
    rest: InitialRest,
    intervals: list[StaticInterval],
    half_window: int,
    min_samples: int,
    mode: GyroMode,
) -> list[TurntableSegment]:
    """Turntable segments: each move between poses (known angle), or the steady parts
    (gyro variance below 4x the rest's) turning faster than 20x the rest noise (known
    rate)."""
    if mode == "turntable-angle":
        return [TurntableSegment(a.stop - 1, b.start + 1) for a, b in itertools.pairwise(intervals)]
    rest_values = gyro[: rest.n_samples]
    bias = rest_values.mean(axis=0)
    noise = float(np.linalg.norm(rest_values.std(axis=0)))
    steady = (
        rolling_variance_norm(gyro, half_window)
        < 4.0 * float(np.linalg.norm(rest_values.var(axis=0))) + 1e-30
    )
    turning = np.linalg.norm(gyro - bias, axis=1) > 20.0 * noise
    return [
        TurntableSegment(r.start, r.stop) for r in static_runs(steady & turning, t_ns, min_samples)
    ]


def calibrate_body(
    name: str,
    logs: list[ImuLog],
    settings: AlignSettings,
) -> tuple[BodyResult, dict[str, UnitResult], list[str]]:
    """Calibrate the units of one body (see the module docstring).

    Parameters
    ----------
    name
        Body name.
    logs
        The body's logs, reference unit first.
    settings
        Options.

    Returns
    -------
    body, units, warnings
        The body's result, each unit's result, and warnings (the result is still usable).

    Raises
    ------
    CalibrationError
        No initial rest, too few or degenerate poses, saturation during a pose, units
        without overlapping time, NaN samples, a gyro axis not rotated enough.
    """
    warnings: list[str] = []
    body = match_units(logs, tolerance_s=settings.match_tolerance_s)
    for unit, count in body.unmatched.items():
        if count:
            warnings.append(
                f"{unit}: {count} samples of {body.units[0]}'s timeline had no match within "
                "the tolerance and were left out"
            )
    t_ns = body.t_ns
    log_of = {log.unit: log for log in logs}
    dt = float(np.median(np.diff(t_ns))) * 1e-9
    half_window = max(2, round(0.5 * settings.window_s / dt))
    min_samples = max(3, round(settings.min_rest_s / dt))
    turntable = settings.gyro_mode in ("turntable-rate", "turntable-angle")
    rests: dict[str, InitialRest] = {}
    norms: list[FloatArray] = []
    refs: list[float] = []
    rest_s = settings.initial_rest_s
    if rest_s is None:
        rest_s = min(
            find_initial_rest(
                t_ns, body.accel[unit], body.gyro[unit], window_s=settings.window_s, unit=unit
            )
            for unit in body.units
        )
    for unit in body.units:
        gyro = body.gyro[unit]
        rest = check_initial_rest(t_ns, body.accel[unit], gyro, rest_s, unit=unit)
        rests[unit] = rest
        norms.append(rolling_variance_norm(body.accel[unit], half_window))
        refs.append(rest.reference_variance_norm)
        if turntable and gyro is not None:
            norms.append(rolling_variance_norm(gyro, half_window))
            refs.append(max(float(np.linalg.norm(gyro[: rest.n_samples].var(axis=0))), 1e-30))

    sweep: dict[float, tuple[int, float]] = {}
    best: tuple[float, float, list[StaticInterval], dict[str, AccelFit]] | None = None
    candidates: list[tuple[float, float, list[StaticInterval], dict[str, AccelFit]]] = []
    last_error: CalibrationError | None = None
    most = 0
    for k in settings.thresholds:
        intervals = detect_static(norms, refs, k, t_ns, min_samples)
        most = max(most, len(intervals))
        if not intervals or intervals[0].start > 0:
            sweep[k] = (len(intervals), math.nan)
            continue
        fits: dict[str, AccelFit] = {}
        try:
            for unit in body.units:
                means = _pose_means(body.accel[unit], intervals)
                check_pose_spread(
                    _centred_directions(means),
                    unit=unit,
                    min_poses=settings.min_poses,
                    recommended_poses=settings.recommended_poses,
                )
                fits[unit] = fit_accelerometer(
                    means,
                    gravity_m_s2=settings.gravity_m_s2,
                    raw_unit=log_of[unit].accel_unit,
                    unit=unit,
                )
        except CalibrationError as exc:
            last_error = exc
            sweep[k] = (len(intervals), math.nan)
            continue
        # Residual per noise dof, normalised by each unit's noise (counts and m/s² compare).
        cost = 0.0
        dof_factor = math.sqrt(len(intervals) / max(len(intervals) - 9, 1))
        for unit in body.units:
            noise = float(np.linalg.norm(rests[unit].accel_noise))
            noise = max(noise, rests[unit].quantum / math.sqrt(12.0), 1e-12)
            scale = float(np.mean(fits[unit].scale))
            cost += dof_factor * fits[unit].residual_rms_m_s2 / (noise * scale)
        sweep[k] = (len(intervals), cost)
        candidates.append((k, cost, intervals, fits))
    if candidates:
        # Lowest cost, but prefer more poses among those within SWEEP_TOLERANCE of it.
        lowest = min(c[1] for c in candidates)
        near = [c for c in candidates if c[1] <= SWEEP_TOLERANCE * lowest]
        best = max(near, key=lambda c: (len(c[2]), -c[1]))
    if best is None:
        if last_error is not None:
            raise last_error
        raise CalibrationError(
            f"body {name}: found at most {most} static poses starting with the initial rest "
            f"(need at least {settings.min_poses}, each >= {settings.min_rest_s:g} s); "
            "check --min-rest-s and --initial-rest-s"
        )
    k, _, intervals, fits = best
    if settings.gyro_mode not in ("none", "bias") and any(
        body.gyro[u] is not None for u in body.units
    ):
        _check_gaps_in_moves(name, t_ns, intervals)
    for unit in body.units:
        warnings += check_pose_spread(
            fits[unit].directions,
            unit=unit,
            min_poses=settings.min_poses,
            recommended_poses=settings.recommended_poses,
        )
        _check_saturation(unit, body.accel[unit], intervals, fits[unit], "accelerometer")

    if settings.gyro_mode in ("moves", "bias") and settings.check_gyro_unit:
        for unit in body.units:
            gyro = body.gyro[unit]
            if gyro is not None:
                gain = gyro_gain_from_poses(
                    t_ns, gyro, rests[unit].n_samples, intervals, fits[unit].directions
                )
                _check_gyro_unit(unit, gain, log_of[unit].gyro_unit)
    results: dict[str, UnitResult] = {}
    for unit in body.units:
        gyro = body.gyro[unit]
        log = log_of[unit]
        gyro_fit: GyroFit | None = None
        correction: SensorCorrection | None = None
        rest_slice = slice(0, rests[unit].n_samples)
        if gyro is not None and settings.gyro_mode != "none":
            if settings.gyro_mode == "moves":
                gyro_fit = fit_gyro_moves(
                    t_ns,
                    gyro,
                    rest_slice,
                    intervals,
                    fits[unit].directions,
                    raw_unit=log.gyro_unit,
                    unit=unit,
                    min_axis_rotation_deg=settings.min_axis_rotation_deg,
                )
                _check_gyro_saturation(
                    unit,
                    t_ns,
                    gyro,
                    rest_slice,
                    intervals,
                    fits[unit].directions,
                    gyro_fit,
                    log.gyro_unit,
                )
                correction = gyro_fit.correction
            elif settings.gyro_mode == "bias":
                if log.gyro_unit != "rad/s":
                    raise CalibrationError(
                        f"{unit}: --gyro bias keeps the identity matrix, which needs a gyro "
                        f"in rad/s, not {log.gyro_unit}"
                    )
                values = gyro[rest_slice]
                correction = SensorCorrection(
                    bias=values.mean(axis=0),
                    matrix=np.eye(3),
                    raw_unit=log.gyro_unit,
                    extra={
                        "mode": "bias from the initial rest; matrix not calibrated",
                        "bias_sigma": values.std(axis=0) / math.sqrt(values.shape[0]),
                    },
                )
            else:
                segments = _turntable_segments(
                    t_ns,
                    gyro,
                    rests[unit],
                    intervals,
                    half_window,
                    min_samples,
                    settings.gyro_mode,
                )
                gyro_fit = fit_gyro_turntable(
                    t_ns,
                    gyro,
                    rest_slice,
                    segments,
                    rate_rad_s=settings.turntable_rate_rad_s
                    if settings.gyro_mode == "turntable-rate"
                    else None,
                    angle_rad=settings.turntable_angle_rad
                    if settings.gyro_mode == "turntable-angle"
                    else None,
                    raw_unit=log.gyro_unit,
                    unit=unit,
                )
                correction = gyro_fit.correction
        results[unit] = UnitResult(
            unit=unit,
            accel=fits[unit],
            gyro=gyro_fit,
            gyro_correction=correction,
            initial_rest=rests[unit],
            accel_raw_unit=log.accel_unit,
            gyro_raw_unit=None if gyro is None else log.gyro_unit,
        )

    alignments: dict[str, AlignmentFit] = {}
    ref = body.units[0]
    moving = np.ones(t_ns.shape[0], dtype=bool)
    for iv in intervals:
        moving[iv.slice] = False
    for unit in body.units[1:]:
        rates_m = rates_n = None
        floor = 0.0
        r_m, r_n = results[ref], results[unit]
        if (
            settings.alignment_rates
            and r_m.gyro is not None
            and r_n.gyro is not None
            and r_m.gyro.mode == "moves"
            and r_n.gyro.mode == "moves"
        ):
            g_m = r_m.gyro.correction.apply(body.gyro[ref][moving])  # type: ignore[index]
            g_n = r_n.gyro.correction.apply(body.gyro[unit][moving])  # type: ignore[index]
            fast = np.linalg.norm(g_m, axis=1) > math.radians(5.0)
            rates_m, rates_n = g_m[fast], g_n[fast]
            # The fit's own 1σ misses the error that the accelerometer directions carry
            # into the gyro fit (validation shows about 3x): inflate it, conservatively.
            floor = RATE_FLOOR_FACTOR * math.hypot(
                r_m.gyro.misalignment_sigma_rad, r_n.gyro.misalignment_sigma_rad
            )
        means_m = _pose_means(body.accel[ref], intervals)
        means_n = _pose_means(body.accel[unit], intervals)
        cal_cov = wahba_covariance_from_inputs(
            fits[ref].directions,
            fits[unit].directions,
            _direction_jacobian(fits[ref], means_m),
            fits[ref].covariance,
            _direction_jacobian(fits[unit], means_n),
            fits[unit].covariance,
        )
        fit = align_units(
            fits[ref].directions,
            fits[unit].directions,
            calibration_covariance_rad2=cal_cov,
            rates_m=rates_m,
            rates_n=rates_n,
            rate_floor_rad=floor,
            names=(ref, unit),
        )
        warnings += fit.notes
        alignments[unit] = fit
    result = BodyResult(
        name=name,
        units=body.units,
        t_ns=t_ns,
        intervals=intervals,
        threshold=k,
        sweep=sweep,
        alignments=alignments,
        raw_accel=body.accel,
        initial_rest_s=rest_s,
        gyro_noise_rad_s={
            u: _gyro_noise_rad_s(t_ns, g, rests[u].n_samples, intervals, fits[u].directions)
            for u in body.units
            if (g := body.gyro[u]) is not None
        },
    )
    return result, results, warnings


def _check_gyro_saturation(
    unit: str,
    t_ns: IntArray,
    gyro: FloatArray,
    rest: slice,
    intervals: list[StaticInterval],
    directions: FloatArray,
    fit: GyroFit,
    raw_unit: str | None,
) -> None:
    """Refuse a gyro that clips during a move, when the moves show it.

    Candidates are moves with a flat run of at least 3 samples at an axis' extreme value
    (``find_saturation``). The fit is repeated without them; a candidate whose gravity
    direction then misses by more than 10x the median of the others (and 0.2°) clipped.
    """
    saturation = find_saturation(gyro, min_run=3)
    if not saturation.any:
        return
    candidates: dict[int, int] = {}
    for axis in range(3):
        clipped = (gyro[:, axis] == saturation.low[axis]) | (gyro[:, axis] == saturation.high[axis])
        for move, (a, b) in enumerate(itertools.pairwise(intervals)):
            seg = clipped[a.stop : b.start].astype(np.int64)
            if seg.size >= 3 and np.convolve(seg, np.ones(3, dtype=np.int64), "valid").max() >= 3:
                candidates.setdefault(move, axis)
    if not candidates:
        return
    use = np.ones(len(intervals) - 1, dtype=bool)
    use[list(candidates)] = False
    if np.count_nonzero(use) < 4:
        move, axis = next(iter(candidates.items()))
        raise CalibrationError(
            f"{unit}: gyroscope axis {'xyz'[axis]} sits at its extreme value during "
            f"{len(candidates)} moves (saturated?); too few moves are left without them"
        )
    refit = fit_gyro_moves(
        t_ns,
        gyro,
        rest,
        intervals,
        directions,
        raw_unit=raw_unit,
        unit=unit,
        min_axis_rotation_deg=0.0,
        use_moves=use,
    )
    residual = refit.move_residual_deg
    limit = max(10.0 * float(np.median(residual[use])), 0.2)
    for move, axis in sorted(candidates.items()):
        if residual[move] > limit:
            a, b = intervals[move], intervals[move + 1]
            raise CalibrationError(
                f"{unit}: gyroscope axis {'xyz'[axis]} is saturated during the move after "
                f"static pose {move} (t = {a.end_ns} .. {b.start_ns} ns): it sits at its "
                f"extreme value, and the move misses the next pose by {residual[move]:.2f}° "
                "when fitted without it; turn more slowly or use a larger range"
            )


def _check_gaps_in_moves(
    name: str, t_ns: IntArray, intervals: list[StaticInterval], factor: float = 5.0
) -> None:
    """Refuse gaps (> ``factor`` median intervals) between poses: the gyro integration
    needs every sample of a move."""
    gaps = find_gaps(t_ns, max_interval_factor=factor)
    starts = np.array([iv.start for iv in intervals])
    stops = np.array([iv.stop for iv in intervals])
    for gap in gaps:
        inside = np.any((starts <= gap.index) & (gap.index + 1 < stops))
        if not inside and gap.index >= stops[0] - 1 and gap.index < starts[-1]:
            raise CalibrationError(
                f"body {name}: a gap of {gap.duration_s:.3f} s at t = {gap.start_ns} ns falls "
                "in a move between static poses; the gyro integration needs every sample "
                "(use --gyro bias or none, or a log without gaps)"
            )


def _direction_jacobian(fit: AccelFit, means: FloatArray) -> FloatArray:
    """d(direction)/d(parameters) per pose by central differences, shape (P, 3, 9)."""
    p = fit.parameters
    jac = np.empty((means.shape[0], 3, p.size))
    for j in range(p.size):
        step = 1e-6 * max(abs(p[j]), 1e-3)
        hi, lo = p.copy(), p.copy()
        hi[j] += step
        lo[j] -= step
        jac[:, :, j] = (calibrated_directions(hi, means) - calibrated_directions(lo, means)) / (
            2.0 * step
        )
    return jac


def _centred_directions(means: FloatArray) -> FloatArray:
    """Rough gravity directions from raw pose means: centred by the mid-range, scaled."""
    centre = 0.5 * (means.max(axis=0) + means.min(axis=0))
    span = 0.5 * (means.max(axis=0) - means.min(axis=0))
    span = np.where(span > 0, span, 1.0)
    d = (means - centre) / span
    norm = np.linalg.norm(d, axis=1, keepdims=True)
    out: FloatArray = d / np.where(norm > 0, norm, 1.0)
    return out


def _check_saturation(
    unit: str,
    raw: FloatArray,
    intervals: list[StaticInterval],
    fit: AccelFit,
    sensor: str,
) -> None:
    """Refuse poses where an axis sits at its clipping level and the fit shows it.

    Candidates are poses with most samples of an axis at that axis' extreme value in the
    log. The fit is repeated without them; a candidate whose mean then misses ``g`` by
    more than 10x the refit's RMS residual (and by more than 1e-4 g) is clipped.
    """
    candidates = _saturated_poses(raw, intervals)
    if not candidates:
        return
    poses = sorted({pose for pose, _ in candidates})
    keep = [i for i in range(len(intervals)) if i not in poses]
    if len(keep) < 10:
        pose, axis = candidates[0]
        raise CalibrationError(
            f"{unit}: {sensor} axis {'xyz'[axis]} sits at its extreme value in "
            f"{len(poses)} static poses (saturated?); too few poses are left without them"
        )
    means = _pose_means(raw, intervals)
    refit = fit_accelerometer(
        means[keep], gravity_m_s2=fit.gravity_m_s2, raw_unit=fit.correction.raw_unit, unit=unit
    )
    cal = (means - refit.correction.bias) @ refit.correction.matrix.T
    miss = np.abs(np.linalg.norm(cal, axis=1) - fit.gravity_m_s2)
    limit = max(10.0 * refit.residual_rms_m_s2, 1e-4 * fit.gravity_m_s2)
    for pose, axis in candidates:
        if miss[pose] > limit:
            iv = intervals[pose]
            raise CalibrationError(
                f"{unit}: {sensor} axis {'xyz'[axis]} is saturated during static pose "
                f"{pose} (t = {iv.start_ns} .. {iv.end_ns} ns): held at its extreme value "
                f"{raw[iv.start, axis]:g}, and the pose misses g by "
                f"{miss[pose] / fit.gravity_m_s2 * 1e3:.1f} mg when fitted without it; use a "
                "larger range or leave that pose out"
            )


def gyro_gain_from_poses(
    t_ns: IntArray,
    gyro: FloatArray,
    n_rest: int,
    intervals: list[StaticInterval],
    directions: FloatArray,
) -> float:
    """The gyroscope's gain the poses alone give, rad per raw unit of angle.

    Over all moves: the net change of the gravity direction between consecutive poses
    (from the calibrated accelerometer) divided by the raw rotation path length
    ∫‖raw − b‖ dt (b the initial rest's mean). A rotation partly about gravity turns the
    gyro more than the gravity direction, so the gain of a gyro in rad/s is at most about
    1 (0.5–1 for well spread poses); deg/s read as rad/s gives about 1/57, raw counts far
    less. ``nan`` when the gyro shows no rotation.
    """
    raw = np.asarray(gyro, dtype=np.float64)
    bias = raw[:n_rest].mean(axis=0)
    dt = np.diff(t_ns) * 1e-9
    net = 0.0
    path = 0.0
    for p, (a, b) in enumerate(itertools.pairwise(intervals)):
        seg = slice(a.stop - 1, b.start)
        path += float(np.sum(np.linalg.norm(raw[seg] - bias, axis=1) * dt[seg]))
        cos = float(np.clip(directions[p] @ directions[p + 1], -1.0, 1.0))
        net += math.acos(cos)
    return net / path if path > 0 else float("nan")


#: Gain from the poses (rad per raw unit) outside which a gyro declared in rad/s is not.
GYRO_GAIN_RANGE = (0.1, 2.0)


def _check_gyro_unit(unit: str, gain: float, raw_unit: str | None) -> None:
    """Refuse a gyro in rad/s whose rotation disagrees with the poses' gravity directions
    by a unit factor (deg/s taken for rad/s, rad/s converted as if deg/s, counts)."""
    if raw_unit != "rad/s" or not math.isfinite(gain):
        return
    low, high = GYRO_GAIN_RANGE
    if gain < low:
        factor = 1.0 / gain
        likely = (
            "deg/s: give --gyro-unit deg/s"
            if factor < 200.0
            else "raw counts: give --gyro-unit counts"
        )
        raise CalibrationError(
            f"{unit}: the gyroscope's rates, integrated over the moves, turn {factor:.3g} "
            f"times as far as the gravity direction between the poses does (a rad/s gyro "
            f"turns 1-2 times as far): the values are likely {likely} (--assume-units "
            "skips this check)"
        )
    if gain > high:
        raise CalibrationError(
            f"{unit}: the gyroscope's rates, integrated over the moves, turn only "
            f"{1.0 / gain:.3g} of the way the gravity direction turns between the poses: "
            "the values are likely rad/s converted as if deg/s (give --gyro-unit rad/s; "
            "--assume-units skips this check)"
        )


def _gyro_noise_rad_s(
    t_ns: IntArray,
    gyro: FloatArray,
    n_rest: int,
    intervals: list[StaticInterval],
    directions: FloatArray,
) -> float:
    """Rest noise of a gyroscope in rad/s whatever its raw unit (see ``BodyResult``)."""
    raw = np.asarray(gyro, dtype=np.float64)
    sd = float(np.linalg.norm(raw[:n_rest].std(axis=0)))
    return sd * gyro_gain_from_poses(t_ns, gyro, n_rest, intervals, directions)


#: A calibration is poor when its residual exceeds this many times what the noise of
#: the poses (accelerometer) or of the rates and the poses (gyroscope) explains ...
POOR_FIT_FACTOR = 10.0
#: ... and this absolute level (real sessions show model and drift errors well above the
#: white-noise level: imu_tk-class results are 0.1 mg and 0.5 deg per move).
POOR_ACCEL_FLOOR_MG = 5.0
POOR_GYRO_FLOOR_DEG = 2.0


def poor_fits(result: AlignResult) -> list[str]:
    """Units whose residuals are far above what their noise explains, with the figures.

    Accelerometer: the RMS of ``g − |calibrated|`` over the poses against the noise of a
    pose mean, ‖σ_rest‖·scale/√n (n the median pose length in samples). Gyroscope (moves
    mode): the RMS gravity-direction miss per move against the angle random walk of
    the rest noise over a median move, ‖σ_rest‖·√(τ0·T_move) (σ_rest in rad/s by the gain
    the poses give, see ``BodyResult.gyro_noise_rad_s``), and the two poses' direction
    noise. A unit is poor when the residual exceeds ``POOR_FIT_FACTOR`` times
    that and ``POOR_ACCEL_FLOOR_MG`` / ``POOR_GYRO_FLOOR_DEG``.

    Returns
    -------
    list of str
        One sentence per poor sensor (empty when all are explained).
    """
    problems = []
    g = result.gravity_m_s2
    for body in result.bodies:
        lengths = [iv.n_samples for iv in body.intervals]
        n_pose = float(np.median(lengths)) if lengths else 1.0
        dt = float(np.median(np.diff(body.t_ns))) * 1e-9
        moves = [b.start - a.stop for a, b in itertools.pairwise(body.intervals)]
        t_move = float(np.median(moves)) * dt if moves else 0.0
        for unit in body.units:
            r = result.units[unit]
            fit = r.accel
            noise = float(np.linalg.norm(r.initial_rest.accel_noise))
            noise = max(noise, r.initial_rest.quantum / math.sqrt(12.0))
            pose_noise = noise * float(np.mean(fit.scale)) / math.sqrt(n_pose)
            explained = max(pose_noise, 1e-12)
            residual = fit.residual_rms_m_s2
            if residual > max(POOR_FIT_FACTOR * explained, POOR_ACCEL_FLOOR_MG * 1e-3 * g):
                problems.append(
                    f"{unit}: accelerometer residual RMS {residual / g * 1e3:.3g} mg over "
                    f"{fit.pose_residual_m_s2.size} poses, {residual / explained:.3g} times "
                    f"the {explained / g * 1e3:.3g} mg that the noise of a pose mean explains"
                )
            gyro = r.gyro
            if gyro is None or gyro.mode != "moves" or gyro.correction.residual_rms is None:
                continue
            rate_sd = body.gyro_noise_rad_s.get(unit)
            if rate_sd is None:
                continue
            walk = rate_sd * math.sqrt(dt * t_move)
            direction = math.sqrt(2.0) * pose_noise / g
            explained_rad = max(math.hypot(walk, direction), 1e-12)
            residual_rad = float(gyro.correction.residual_rms)
            if residual_rad > max(
                POOR_FIT_FACTOR * explained_rad, math.radians(POOR_GYRO_FLOOR_DEG)
            ):
                problems.append(
                    f"{unit}: gyroscope residual RMS {math.degrees(residual_rad):.3g} deg per "
                    f"move over {gyro.move_residual_deg.size} moves, "
                    f"{residual_rad / explained_rad:.3g} times the "
                    f"{math.degrees(explained_rad):.3g} deg that the rate and pose noise "
                    "explain"
                )
    return problems


def calibrate(
    logs: dict[str, ImuLog],
    bodies: dict[str, list[str]],
    settings: AlignSettings,
) -> AlignResult:
    """Calibrate every unit and every body.

    Parameters
    ----------
    logs
        Unit name -> its log.
    bodies
        Body name -> its units (reference first). Units not named in any body are
        calibrated alone (a body of one, named after the unit).
    settings
        Options.

    Raises
    ------
    CalibrationError
        See :func:`calibrate_body`; also a body naming an unknown unit, or a unit in two
        bodies.
    """
    seen: dict[str, str] = {}
    for body, units in bodies.items():
        if not units:
            raise CalibrationError(f"body {body}: no units")
        for unit in units:
            if unit not in logs:
                raise CalibrationError(
                    f"body {body}: unit {unit!r} has no log (logs: {', '.join(logs)})"
                )
            if unit in seen:
                raise CalibrationError(f"unit {unit} is in bodies {seen[unit]} and {body}")
            seen[unit] = body
    groups = dict(bodies)
    for unit in logs:
        if unit not in seen:
            groups[unit] = [unit]
    results: dict[str, UnitResult] = {}
    body_results: list[BodyResult] = []
    warnings: list[str] = []
    for name, units in groups.items():
        body_result, unit_results, notes = calibrate_body(name, [logs[u] for u in units], settings)
        body_results.append(body_result)
        results.update(unit_results)
        warnings += notes
    ordered = {u: results[u] for u in logs}
    return AlignResult(
        bodies=body_results, units=ordered, warnings=warnings, gravity_m_s2=settings.gravity_m_s2
    )
