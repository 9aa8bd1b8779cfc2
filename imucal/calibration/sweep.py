"""Step 2 of the calibration: the initial rest of every unit, the static detector run for
each threshold multiplier k with the accelerometers fitted on the poses it finds, and the
choice of k (lowest normalised residual, more poses among the near-lowest)."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from imucal.calibration.accelerometer import AccelFit, fit_accelerometer
from imucal.calibration.matching import MatchedBody
from imucal.calibration.poses import _centred_directions, _pose_means
from imucal.calibration.settings import AlignSettings
from imucal.calibration.static import (
    InitialRest,
    StaticInterval,
    check_initial_rest,
    check_pose_spread,
    detect_static,
    find_initial_rest,
    rolling_variance_norm,
)
from imucal.errors import CalibrationError

FloatArray = npt.NDArray[np.float64]


SWEEP_TOLERANCE = 1.25
"""Thresholds whose cost is within this factor of the lowest count as equally good; of
those, the one finding the most poses wins (fewer poses always fit a little better)."""


@dataclass(frozen=True)
class _Detection:
    """What the static detector works on for one body (see :func:`_initial_rests`).

    Attributes
    ----------
    rest_s
        The initial rest used, s.
    rests
        Unit -> its checked initial rest.
    norms, refs
        The detector's variance norms (one per unit's accelerometer, and per gyroscope in
        turntable modes), each shape (K,), and the rest's reference variance of each.
    half_window, min_samples
        The detector's half window and minimum pose length, samples.
    """

    rest_s: float
    rests: dict[str, InitialRest]
    norms: list[FloatArray]
    refs: list[float]
    half_window: int
    min_samples: int


def _initial_rests(body: MatchedBody, settings: AlignSettings) -> _Detection:
    """The initial rest of every unit (found from the data unless given) and the variance
    norms the static detector thresholds."""
    t_ns = body.t_ns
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
    return _Detection(rest_s, rests, norms, refs, half_window, min_samples)


_Candidate = tuple[float, float, list[StaticInterval], dict[str, AccelFit]]
"""(k, cost, static poses, unit -> accelerometer fit) of one threshold of the sweep."""


def _fit_poses(
    body: MatchedBody,
    intervals: list[StaticInterval],
    accel_units: Mapping[str, str],
    settings: AlignSettings,
) -> dict[str, AccelFit]:
    """Every unit's accelerometer fitted on the poses (after a rough spread check)."""
    fits: dict[str, AccelFit] = {}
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
            raw_unit=accel_units[unit],
            unit=unit,
        )
    return fits


def _sweep_cost(
    body: MatchedBody,
    intervals: list[StaticInterval],
    fits: Mapping[str, AccelFit],
    rests: Mapping[str, InitialRest],
) -> float:
    """Residual per noise dof, normalised by each unit's noise (counts and m/s² compare)."""
    cost = 0.0
    dof_factor = math.sqrt(len(intervals) / max(len(intervals) - 9, 1))
    for unit in body.units:
        noise = float(np.linalg.norm(rests[unit].accel_noise))
        noise = max(noise, rests[unit].quantum / math.sqrt(12.0), 1e-12)
        scale = float(np.mean(fits[unit].scale))
        cost += dof_factor * fits[unit].residual_rms_m_s2 / (noise * scale)
    return cost


def _sweep_thresholds(
    name: str,
    body: MatchedBody,
    detection: _Detection,
    accel_units: Mapping[str, str],
    settings: AlignSettings,
) -> tuple[_Candidate, dict[float, tuple[int, float]]]:
    """Run the detector for every threshold k and keep the best (see ``SWEEP_TOLERANCE``).

    Returns
    -------
    best, sweep
        The chosen k with its cost, poses and fits; k -> (poses, cost) of every k tried.
    """
    sweep: dict[float, tuple[int, float]] = {}
    candidates: list[_Candidate] = []
    last_error: CalibrationError | None = None
    most = 0
    for k in settings.thresholds:
        intervals = detect_static(
            detection.norms, detection.refs, k, body.t_ns, detection.min_samples
        )
        most = max(most, len(intervals))
        if not intervals or intervals[0].start > 0:
            sweep[k] = (len(intervals), math.nan)
            continue
        try:
            fits = _fit_poses(body, intervals, accel_units, settings)
        except CalibrationError as exc:
            last_error = exc
            sweep[k] = (len(intervals), math.nan)
            continue
        cost = _sweep_cost(body, intervals, fits, detection.rests)
        sweep[k] = (len(intervals), cost)
        candidates.append((k, cost, intervals, fits))
    if not candidates:
        if last_error is not None:
            raise last_error
        raise CalibrationError(
            f"body {name}: found at most {most} static poses starting with the initial rest "
            f"(need at least {settings.min_poses}, each >= {settings.min_rest_s:g} s); "
            "check --min-rest-s and --initial-rest-s"
        )
    # Lowest cost, but prefer more poses among those within SWEEP_TOLERANCE of it.
    lowest = min(c[1] for c in candidates)
    near = [c for c in candidates if c[1] <= SWEEP_TOLERANCE * lowest]
    return max(near, key=lambda c: (len(c[2]), -c[1])), sweep
