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

Nothing here reads or writes files. The pieces live beside this module:
:mod:`~imucal.calibration.settings` (``AlignSettings``), :mod:`~imucal.calibration.matching`
(step 1), :mod:`~imucal.calibration.sweep` (step 2), :mod:`~imucal.calibration.poses` and
:mod:`~imucal.calibration.checks` (steps 2-3),
:mod:`~imucal.calibration.results` (``AlignResult``) and :mod:`~imucal.calibration.quality`
(``poor_fits``); every name this module held before is still importable from it.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping

import numpy as np
import numpy.typing as npt

from imucal.calibration.accelerometer import AccelFit
from imucal.calibration.alignment import AlignmentFit, align_units, wahba_covariance_from_inputs
from imucal.calibration.checks import (
    GYRO_GAIN_RANGE,
    _check_gaps_in_moves,
    _check_gyro_saturation,
    _check_gyro_unit,
    _check_saturation,
    _gyro_noise_rad_s,
    gyro_gain_from_poses,
)
from imucal.calibration.files import SensorCorrection
from imucal.calibration.gyroscope import (
    GyroFit,
    TurntableSegment,
    fit_gyro_moves,
    fit_gyro_turntable,
)
from imucal.calibration.matching import MatchedBody, match_units
from imucal.calibration.poses import _direction_jacobian, _pose_means
from imucal.calibration.quality import (
    POOR_ACCEL_FLOOR_MG,
    POOR_FIT_FACTOR,
    POOR_GYRO_FLOOR_DEG,
    poor_fits,
)
from imucal.calibration.results import AlignResult, BodyResult, UnitResult
from imucal.calibration.settings import AlignSettings, GyroMode
from imucal.calibration.static import (
    InitialRest,
    StaticInterval,
    check_pose_spread,
    rolling_variance_norm,
    static_runs,
)
from imucal.calibration.sweep import SWEEP_TOLERANCE, _Detection, _initial_rests, _sweep_thresholds
from imucal.errors import CalibrationError
from imucal.io.logs import ImuLog

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

__all__ = [
    "GYRO_GAIN_RANGE",
    "POOR_ACCEL_FLOOR_MG",
    "POOR_FIT_FACTOR",
    "POOR_GYRO_FLOOR_DEG",
    "RATE_FLOOR_FACTOR",
    "SWEEP_TOLERANCE",
    "AlignResult",
    "AlignSettings",
    "BodyResult",
    "GyroMode",
    "MatchedBody",
    "UnitResult",
    "body_groups",
    "calibrate",
    "calibrate_body",
    "combine_bodies",
    "gyro_gain_from_poses",
    "match_units",
    "poor_fits",
]


RATE_FLOOR_FACTOR = 3.0
"""Inflation of the gyro calibrations' misalignment 1σ used as floor of the rate A_mn."""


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


def _check_poses(
    name: str,
    body: MatchedBody,
    intervals: list[StaticInterval],
    fits: Mapping[str, AccelFit],
    detection: _Detection,
    logs: Mapping[str, ImuLog],
    settings: AlignSettings,
) -> list[str]:
    """Refuse gaps in the moves, poorly spread or saturated poses and a gyro whose declared
    unit the poses contradict; returns the spread warnings."""
    warnings: list[str] = []
    t_ns = body.t_ns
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
                    t_ns, gyro, detection.rests[unit].n_samples, intervals, fits[unit].directions
                )
                _check_gyro_unit(unit, gain, logs[unit].gyro_unit)
    return warnings


def _bias_only(unit: str, gyro: FloatArray, rest: slice, raw_unit: str) -> SensorCorrection:
    """``--gyro bias``: the initial rest's mean, the identity matrix (rad/s logs only)."""
    if raw_unit != "rad/s":
        raise CalibrationError(
            f"{unit}: --gyro bias keeps the identity matrix, which needs a gyro "
            f"in rad/s, not {raw_unit}"
        )
    values = gyro[rest]
    return SensorCorrection(
        bias=values.mean(axis=0),
        matrix=np.eye(3),
        raw_unit=raw_unit,
        extra={
            "mode": "bias from the initial rest; matrix not calibrated",
            "bias_sigma": values.std(axis=0) / math.sqrt(values.shape[0]),
        },
    )


def _calibrate_gyro(
    unit: str,
    t_ns: IntArray,
    gyro: FloatArray,
    log: ImuLog,
    intervals: list[StaticInterval],
    directions: FloatArray,
    detection: _Detection,
    settings: AlignSettings,
) -> tuple[GyroFit | None, SensorCorrection]:
    """One unit's gyroscope in the settings' mode (not ``"none"``): its fit (``None`` for
    bias only) and correction."""
    rest_slice = slice(0, detection.rests[unit].n_samples)
    if settings.gyro_mode == "bias":
        return None, _bias_only(unit, gyro, rest_slice, log.gyro_unit)
    if settings.gyro_mode == "moves":
        gyro_fit = fit_gyro_moves(
            t_ns,
            gyro,
            rest_slice,
            intervals,
            directions,
            raw_unit=log.gyro_unit,
            unit=unit,
            min_axis_rotation_deg=settings.min_axis_rotation_deg,
        )
        _check_gyro_saturation(
            unit, t_ns, gyro, rest_slice, intervals, directions, gyro_fit, log.gyro_unit
        )
        return gyro_fit, gyro_fit.correction
    segments = _turntable_segments(
        t_ns,
        gyro,
        detection.rests[unit],
        intervals,
        detection.half_window,
        detection.min_samples,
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
        angle_rad=settings.turntable_angle_rad if settings.gyro_mode == "turntable-angle" else None,
        raw_unit=log.gyro_unit,
        unit=unit,
    )
    return gyro_fit, gyro_fit.correction


def _calibrate_unit(
    unit: str,
    body: MatchedBody,
    log: ImuLog,
    intervals: list[StaticInterval],
    fit: AccelFit,
    detection: _Detection,
    settings: AlignSettings,
) -> UnitResult:
    """One unit's result: its accelerometer fit and its gyroscope calibrated."""
    gyro = body.gyro[unit]
    gyro_fit: GyroFit | None = None
    correction: SensorCorrection | None = None
    if gyro is not None and settings.gyro_mode != "none":
        gyro_fit, correction = _calibrate_gyro(
            unit, body.t_ns, gyro, log, intervals, fit.directions, detection, settings
        )
    return UnitResult(
        unit=unit,
        accel=fit,
        gyro=gyro_fit,
        gyro_correction=correction,
        initial_rest=detection.rests[unit],
        accel_raw_unit=log.accel_unit,
        gyro_raw_unit=None if gyro is None else log.gyro_unit,
    )


def _align_pair(
    body: MatchedBody,
    unit: str,
    intervals: list[StaticInterval],
    moving: npt.NDArray[np.bool_],
    fits: Mapping[str, AccelFit],
    results: Mapping[str, UnitResult],
    settings: AlignSettings,
) -> AlignmentFit:
    """A_mn of ``unit`` relative to the body's reference unit (Wahba on the poses' gravity
    directions, with the calibrated rates during the moves when both gyros were fitted
    from moves)."""
    ref = body.units[0]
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
    return align_units(
        fits[ref].directions,
        fits[unit].directions,
        calibration_covariance_rad2=cal_cov,
        rates_m=rates_m,
        rates_n=rates_n,
        rate_floor_rad=floor,
        names=(ref, unit),
    )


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
    detection = _initial_rests(body, settings)
    accel_units = {u: log.accel_unit for u, log in log_of.items()}
    (k, _, intervals, fits), sweep = _sweep_thresholds(name, body, detection, accel_units, settings)
    warnings += _check_poses(name, body, intervals, fits, detection, log_of, settings)
    results = {
        unit: _calibrate_unit(unit, body, log_of[unit], intervals, fits[unit], detection, settings)
        for unit in body.units
    }
    alignments: dict[str, AlignmentFit] = {}
    moving = np.ones(t_ns.shape[0], dtype=bool)
    for iv in intervals:
        moving[iv.slice] = False
    for unit in body.units[1:]:
        fit = _align_pair(body, unit, intervals, moving, fits, results, settings)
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
        initial_rest_s=detection.rest_s,
        gyro_noise_rad_s={
            u: _gyro_noise_rad_s(
                t_ns, g, detection.rests[u].n_samples, intervals, fits[u].directions
            )
            for u in body.units
            if (g := body.gyro[u]) is not None
        },
    )
    return result, results, warnings


def body_groups(units: list[str], bodies: Mapping[str, list[str]]) -> dict[str, list[str]]:
    """The bodies to calibrate, in order: the given ones, then each unit named in none.

    Parameters
    ----------
    units
        Every unit that has a log, in the logs' order.
    bodies
        Body name -> its units (reference first).

    Returns
    -------
    dict
        Body name -> its units; a unit in no body is a body of one, named after it.

    Raises
    ------
    CalibrationError
        A body without units or naming a unit that has no log; a unit in two bodies.
    """
    seen: dict[str, str] = {}
    for body, members in bodies.items():
        if not members:
            raise CalibrationError(f"body {body}: no units")
        for unit in members:
            if unit not in units:
                raise CalibrationError(
                    f"body {body}: unit {unit!r} has no log (logs: {', '.join(units)})"
                )
            if unit in seen:
                raise CalibrationError(f"unit {unit} is in bodies {seen[unit]} and {body}")
            seen[unit] = body
    groups = {name: list(members) for name, members in bodies.items()}
    for unit in units:
        if unit not in seen:
            groups[unit] = [unit]
    return groups


def combine_bodies(
    units: list[str],
    parts: list[tuple[BodyResult, dict[str, UnitResult], list[str]]],
    gravity_m_s2: float,
) -> AlignResult:
    """The whole result from each body's :func:`calibrate_body` output, in body order.

    Parameters
    ----------
    units
        Every unit, in the logs' order (the order of ``AlignResult.units``).
    parts
        Per body, in :func:`body_groups`' order: its result, its units' results and its
        warnings.
    gravity_m_s2
        Local gravity used, m/s².
    """
    results: dict[str, UnitResult] = {}
    warnings: list[str] = []
    for _, unit_results, notes in parts:
        results.update(unit_results)
        warnings += notes
    return AlignResult(
        bodies=[body for body, _, _ in parts],
        units={u: results[u] for u in units},
        warnings=warnings,
        gravity_m_s2=gravity_m_s2,
    )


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
    groups = body_groups(list(logs), bodies)
    parts = [
        calibrate_body(name, [logs[u] for u in units], settings) for name, units in groups.items()
    ]
    return combine_bodies(list(logs), parts, settings.gravity_m_s2)
