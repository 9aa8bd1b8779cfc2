"""The checks that refuse a calibration's data: saturation during a pose or a move, gaps
in a move, a gyroscope whose declared unit contradicts the poses (and the gyro gain the
poses alone give, with the rest noise it converts)."""

from __future__ import annotations

import itertools
import math

import numpy as np
import numpy.typing as npt

from imucal.calibration.accelerometer import AccelFit, fit_accelerometer
from imucal.calibration.gyroscope import GyroFit, fit_gyro_moves
from imucal.calibration.poses import _pose_means
from imucal.calibration.static import StaticInterval
from imucal.errors import CalibrationError
from imucal.io.validation import find_gaps, find_saturation

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]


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
