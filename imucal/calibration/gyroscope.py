"""Gyroscope calibration: bias from the initial rest, scale and misalignment from moves.

Model: ``calibrated = M (raw − b)`` with M a general 3×3 matrix (three scales and six
misalignments relative to the accelerometer's calibrated frame). b is the mean of the
initial rest. M minimises, over the moves between consecutive static poses, the
difference between the gravity direction measured at the next pose and the one
predicted by integrating the calibrated rate from the previous pose (Tedaldi, Pretto,
Menegatti 2014). The integration is the classical 4th-order Runge-Kutta scheme on
``q̇ = ½ q ⊗ (0, ω)`` with ω linear within each sample interval; since the step
increment from identity depends only on ω, all increments are computed at once and
multiplied together by a pairwise (tree) product over every move at once.

Turntable mode (:func:`fit_gyro_turntable`): segments of known constant rate, or moves of
known angle, about the sensor's axes give ``raw − b = S ω`` linearly; M = inv(S).
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt
from scipy.optimize import least_squares

from imucal.calibration.files import SensorCorrection
from imucal.calibration.static import StaticInterval
from imucal.errors import CalibrationError
from imucal.kinematics.rotations import quat_multiply

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

MIN_AXIS_ROTATION_DEG = 180.0


def _pure(w: FloatArray) -> FloatArray:
    return np.concatenate([np.zeros((*w.shape[:-1], 1)), w], axis=-1)


def rk4_increments(rates: FloatArray, dt_s: FloatArray) -> FloatArray:
    """RK4 step quaternions from identity for rates linear within each step.

    Parameters
    ----------
    rates
        Shape (..., K + 1, 3), angular rate at the samples, rad/s (body frame).
    dt_s
        Shape (..., K), step lengths, s.

    Returns
    -------
    numpy.ndarray
        Shape (..., K, 4), unit quaternions (w first): the rotation over each step, the
        frame at the step's end expressed in the frame at its start.
    """
    w0 = _pure(rates[..., :-1, :])
    w1 = _pure(rates[..., 1:, :])
    wm = 0.5 * (w0 + w1)
    h = dt_s[..., None]
    one = np.zeros(w0.shape)
    one[..., 0] = 1.0
    k1 = 0.5 * quat_multiply(one, w0)
    k2 = 0.5 * quat_multiply(one + 0.5 * h * k1, wm)
    k3 = 0.5 * quat_multiply(one + 0.5 * h * k2, wm)
    k4 = 0.5 * quat_multiply(one + h * k3, w1)
    q = one + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    out: FloatArray = q / np.linalg.norm(q, axis=-1, keepdims=True)
    return out


def tree_product(quats: FloatArray) -> FloatArray:
    """Ordered product ``q_0 ⊗ q_1 ⊗ … ⊗ q_{L-1}`` along axis −2 (shape (..., L, 4))."""
    q = quats
    while q.shape[-2] > 1:
        if q.shape[-2] % 2:
            pad = np.zeros((*q.shape[:-2], 1, 4))
            pad[..., 0] = 1.0
            q = np.concatenate([q, pad], axis=-2)
        q = quat_multiply(q[..., 0::2, :], q[..., 1::2, :])
    out: FloatArray = q[..., 0, :]
    return out


def rotate_inverse(q: FloatArray, v: FloatArray) -> FloatArray:
    """Rotate vectors ``v`` (..., 3) by the inverse of quaternions ``q`` (..., 4)."""
    conj = q * np.array([1.0, -1.0, -1.0, -1.0])
    out: FloatArray = quat_multiply(quat_multiply(conj, _pure(v)), q)[..., 1:]
    return out


@dataclass(frozen=True)
class Moves:
    """The moves between consecutive static poses, padded for vectorised integration.

    Attributes
    ----------
    raw
        Shape (M, L + 1, 3), raw gyro samples of each move (padded by repeating the last
        sample with zero step length), raw units.
    dt_s
        Shape (M, L), step lengths, s (0 in the padding).
    before, after
        Shape (M,), indices of the poses a move starts from and ends at.
    start_ns, end_ns
        Shape (M,), times of the first and last sample integrated, ns.
    """

    raw: FloatArray
    dt_s: FloatArray
    before: IntArray
    after: IntArray
    start_ns: IntArray
    end_ns: IntArray

    @property
    def count(self) -> int:
        """Number of moves M."""
        return int(self.raw.shape[0])


def build_moves(t_ns: IntArray, gyro_raw: FloatArray, poses: list[StaticInterval]) -> Moves:
    """Collect the samples from the last sample of each pose to the first of the next.

    Parameters
    ----------
    t_ns
        Shape (N,), ns.
    gyro_raw
        Shape (N, 3), raw units.
    poses
        Static intervals in time order.
    """
    spans = [(a.stop - 1, b.start) for a, b in itertools.pairwise(poses)]
    length = max(j - i for i, j in spans)
    m = len(spans)
    raw = np.empty((m, length + 1, 3))
    dt = np.zeros((m, length))
    for k, (i, j) in enumerate(spans):
        n = j - i
        raw[k, : n + 1] = gyro_raw[i : j + 1]
        raw[k, n + 1 :] = gyro_raw[j]
        dt[k, :n] = np.diff(t_ns[i : j + 1]) * 1e-9
    return Moves(
        raw=raw,
        dt_s=dt,
        before=np.arange(m, dtype=np.int64),
        after=np.arange(1, m + 1, dtype=np.int64),
        start_ns=np.array([t_ns[i] for i, _ in spans], dtype=np.int64),
        end_ns=np.array([t_ns[j] for _, j in spans], dtype=np.int64),
    )


def integrate_moves(moves: Moves, matrix: FloatArray, bias: FloatArray) -> FloatArray:
    """Rotation over each move from the calibrated rates, shape (M, 4), w first."""
    rates = (moves.raw - bias) @ matrix.T
    return tree_product(rk4_increments(rates, moves.dt_s))


def predicted_directions(
    moves: Moves, matrix: FloatArray, bias: FloatArray, directions: FloatArray
) -> FloatArray:
    """Gravity direction at each move's end predicted from its start, shape (M, 3)."""
    q = integrate_moves(moves, matrix, bias)
    return rotate_inverse(q, directions[moves.before])


def _angles_deg(a: FloatArray, b: FloatArray) -> FloatArray:
    cross = np.linalg.norm(np.cross(a, b), axis=-1)
    dot = np.sum(a * b, axis=-1)
    return np.degrees(np.arctan2(cross, dot))


@dataclass(frozen=True)
class GyroFit:
    """Result of the gyroscope calibration.

    Attributes
    ----------
    correction
        ``calibrated = matrix @ (raw − bias)``, rad/s.
    bias_sigma
        Shape (3,), 1σ of the bias from the rest's noise, raw units.
    matrix_sigma
        Shape (3, 3), 1σ of the matrix entries from the fit.
    scale_sigma_rel
        Shape (3,), 1σ of the column norms of the matrix relative to them (scale).
    move_residual_deg
        Shape (M,), angle between measured and predicted gravity direction at the end
        of each move, after the fit, degrees.
    move_residual_before_deg
        Shape (M,), the same with the start matrix, degrees.
    axis_rotation_deg
        Shape (3,), total rotation turned about each calibrated axis during the moves
        (∫|ω_i| dt), degrees.
    mode
        ``"moves"``, ``"turntable-rate"`` or ``"turntable-angle"``.
    notes
        Human-readable remarks.
    """

    correction: SensorCorrection
    bias_sigma: FloatArray
    matrix_sigma: FloatArray
    scale_sigma_rel: FloatArray
    move_residual_deg: FloatArray
    move_residual_before_deg: FloatArray
    axis_rotation_deg: FloatArray
    mode: str
    notes: list[str] = field(default_factory=list)

    @property
    def misalignment_sigma_rad(self) -> float:
        """RMS 1σ of the off-diagonal matrix entries relative to the scale, rad."""
        m = self.correction.matrix
        scale = float(np.mean(np.linalg.norm(m, axis=0)))
        off = self.matrix_sigma[~np.eye(3, dtype=bool)]
        return float(np.sqrt(np.mean(off**2))) / scale


def _initial_scale(moves: Moves, bias: FloatArray, directions: FloatArray) -> float:
    """Isotropic gain from the data: net gravity angle over the raw rotation path length."""
    path = np.sum(np.linalg.norm(moves.raw[:, :-1] - bias, axis=-1) * moves.dt_s, axis=1)
    net = np.radians(_angles_deg(directions[moves.before], directions[moves.after]))
    if not np.any(path > 0):
        raise CalibrationError("the gyroscope shows no rotation between the poses")
    c0 = float(np.sum(net) / np.sum(path))

    def cost(c: float) -> float:
        pred = predicted_directions(moves, c * np.eye(3), bias, directions)
        return float(np.sum((pred - directions[moves.after]) ** 2))

    grid = c0 * np.geomspace(0.5, 4.0, 41)
    costs = [cost(c) for c in grid]
    best = float(grid[int(np.argmin(costs))])
    fine = best * np.geomspace(0.95, 1.05, 21)
    return float(fine[int(np.argmin([cost(c) for c in fine]))])


def _rest_bias(gyro_raw: FloatArray, rest: slice) -> tuple[FloatArray, FloatArray]:
    """Bias (the initial rest's mean) and its 1σ (the rest's σ/√n), raw units, shape (3,)."""
    rest_values = gyro_raw[rest]
    bias = rest_values.mean(axis=0)
    bias_sigma = rest_values.std(axis=0) / math.sqrt(max(rest_values.shape[0], 1))
    return bias, bias_sigma


def _matrix_sigma(
    matrix: FloatArray, residuals: FloatArray, jac: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """1σ of the fitted matrix's entries, shape (3, 3), and the relative 1σ of each
    column norm (the axis scale), shape (3,), from the least-squares Jacobian (entry
    (r, i) of the matrix is parameter 3r + i)."""
    dof = max(residuals.size - 9, 1)
    s2 = float(residuals @ residuals) / dof
    jtj = jac.T @ jac
    cov = s2 * np.linalg.pinv(jtj)
    matrix_sigma = np.sqrt(np.maximum(np.diag(cov), 0.0)).reshape(3, 3)
    # Relative 1σ of each column norm (the axis scale), by linear propagation.
    scale_sigma = np.zeros(3)
    for i in range(3):
        col = matrix[:, i]
        grad = np.zeros(9)
        grad[i::3] = col / np.linalg.norm(col)  # entries (r, i) at index 3r + i
        scale_sigma[i] = math.sqrt(max(float(grad @ cov @ grad), 0.0)) / np.linalg.norm(col)
    return matrix_sigma, scale_sigma


def _check_axis_rotation(unit: str, axis_rotation_deg: FloatArray, min_deg: float) -> None:
    """Refuse a gyro axis that turned less than ``min_deg`` in total during the moves."""
    weak = [
        f"{name} ({axis_rotation_deg[i]:.0f}°)"
        for i, name in enumerate("xyz")
        if axis_rotation_deg[i] < min_deg
    ]
    if weak:
        raise CalibrationError(
            f"{unit}: gyroscope axis {', '.join(weak)} was not rotated enough to calibrate "
            f"its scale and misalignment (need >= {min_deg:g}° in total during "
            f"the moves); turn the unit about that axis between poses, or use --gyro bias "
            f"to keep the bias only"
        )


def fit_gyro_moves(
    t_ns: IntArray,
    gyro_raw: FloatArray,
    rest: slice,
    poses: list[StaticInterval],
    directions: FloatArray,
    *,
    raw_unit: str | None = "rad/s",
    unit: str = "unit",
    min_axis_rotation_deg: float = MIN_AXIS_ROTATION_DEG,
    use_moves: npt.NDArray[np.bool_] | None = None,
) -> GyroFit:
    """Calibrate a gyroscope from the moves between static poses.

    Parameters
    ----------
    t_ns
        Shape (N,), ns.
    gyro_raw
        Shape (N, 3), raw units (rad/s or counts).
    rest
        The initial rest's samples (bias = their mean).
    poses
        Static intervals in time order (P ≥ 5).
    directions
        Shape (P, 3), unit gravity ("up") directions of the poses in the accelerometer's
        calibrated frame.
    raw_unit
        Unit of the raw data; with ``"rad/s"`` the start is the identity, otherwise a
        gain found from the data.
    unit
        Unit name for messages.
    min_axis_rotation_deg
        Each calibrated axis must turn at least this much in total during the moves.
    use_moves
        Shape (P − 1,): which moves enter the fit (default all); residuals are reported
        for every move.

    Returns
    -------
    GyroFit

    Raises
    ------
    CalibrationError
        Too few moves, or an axis that did not turn enough to be calibrated.
    """
    if len(poses) < 5:
        raise CalibrationError(f"{unit}: gyroscope needs at least 5 poses, got {len(poses)}")
    gyro_raw = np.asarray(gyro_raw, dtype=np.float64)
    bias, bias_sigma = _rest_bias(gyro_raw, rest)
    moves = build_moves(t_ns, gyro_raw, poses)
    d = np.asarray(directions, dtype=np.float64)
    target = d[moves.after]
    m0 = np.eye(3) if raw_unit == "rad/s" else _initial_scale(moves, bias, d) * np.eye(3)

    used = np.ones(moves.count, dtype=bool) if use_moves is None else np.asarray(use_moves)
    if used.shape != (moves.count,) or np.count_nonzero(used) < 4:
        raise CalibrationError(f"{unit}: gyroscope needs at least 4 moves in the fit")

    def residuals(p: FloatArray) -> FloatArray:
        pred = predicted_directions(moves, p.reshape(3, 3), bias, d)
        out: FloatArray = (pred - target)[used].ravel()
        return out

    before = _angles_deg(predicted_directions(moves, m0, bias, d), target)
    result = least_squares(
        residuals, m0.ravel(), method="lm", x_scale="jac", xtol=1e-12, ftol=1e-12, max_nfev=500
    )
    matrix = result.x.reshape(3, 3)
    matrix_sigma, scale_sigma = _matrix_sigma(matrix, result.fun, result.jac)
    rates = (moves.raw[used, :-1] - bias) @ matrix.T
    axis_rotation = np.degrees(np.sum(np.abs(rates) * moves.dt_s[used][..., None], axis=(0, 1)))
    _check_axis_rotation(unit, axis_rotation, min_axis_rotation_deg)
    after = _angles_deg(predicted_directions(moves, matrix, bias, d), target)
    rms = float(np.sqrt(np.mean(np.radians(after) ** 2)))
    correction = SensorCorrection(
        bias=bias,
        matrix=matrix,
        residual_rms=rms,
        raw_unit=raw_unit,
        extra={
            "residual_rms_unit": "rad (gravity direction after each move)",
            "mode": "moves",
            "bias_sigma": bias_sigma,
            "matrix_sigma": matrix_sigma,
            "scale_sigma_rel": scale_sigma,
            "moves": moves.count,
            "axis_rotation_deg": axis_rotation,
            "move_residual_deg": after,
        },
    )
    return GyroFit(
        correction=correction,
        bias_sigma=bias_sigma,
        matrix_sigma=matrix_sigma,
        scale_sigma_rel=scale_sigma,
        move_residual_deg=after,
        move_residual_before_deg=before,
        axis_rotation_deg=axis_rotation,
        mode="moves",
    )


@dataclass(frozen=True)
class TurntableSegment:
    """A turntable segment: samples ``start .. stop - 1`` of the log."""

    start: int
    stop: int


def _segment_values(
    t_ns: IntArray,
    gyro_raw: FloatArray,
    bias: FloatArray,
    segments: list[TurntableSegment],
    *,
    mean: bool,
) -> FloatArray:
    """Per segment, ``raw − b`` averaged (``mean``: a known rate) or integrated by the
    trapezoid rule over its samples (a known angle), shape (S, 3), raw units (·s)."""
    measured = []
    for seg in segments:
        values = gyro_raw[seg.start : seg.stop] - bias
        if mean:
            measured.append(values.mean(axis=0))
        else:
            # Trapezoid integral over the segment's samples.
            dt = np.diff(t_ns[seg.start : seg.stop]) * 1e-9
            measured.append(np.sum(0.5 * (values[1:] + values[:-1]) * dt[:, None], axis=0))
    out: FloatArray = np.array(measured).reshape(-1, 3)
    return out


def _turntable_sigma(
    w: FloatArray, resid: FloatArray, s: npt.NDArray[np.floating[Any]], matrix: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """1σ of ``matrix = inv(S)``'s entries, shape (3, 3), and the relative 1σ of the axis
    scales, shape (3,), from the linear fit ``r = w Sᵀ`` (known ``w``, residuals ``resid``,
    both shape (S, 3))."""
    dof = max(resid.size - 9, 1)
    s2 = float(np.sum(resid**2)) / dof
    cov_row = s2 * np.linalg.pinv(w.T @ w)  # covariance of each row of S (same for all)
    s_sigma = np.repeat(np.sqrt(np.maximum(np.diag(cov_row), 0.0))[None, :], 3, axis=0)
    # dM = -M dS M, entries of S independent: first-order 1σ of M's entries.
    matrix_sigma: FloatArray = np.sqrt((matrix**2) @ (s_sigma**2) @ (matrix**2))
    scale_sigma: FloatArray = np.diag(s_sigma) / np.abs(np.diag(s))
    return matrix_sigma, scale_sigma


def fit_gyro_turntable(
    t_ns: IntArray,
    gyro_raw: FloatArray,
    rest: slice,
    segments: list[TurntableSegment],
    *,
    rate_rad_s: float | None = None,
    angle_rad: float | None = None,
    raw_unit: str | None = "rad/s",
    unit: str = "unit",
) -> GyroFit:
    """Calibrate a gyroscope from turntable segments about the sensor's axes.

    Each segment is a rotation about one sensor axis (either sense). With
    ``rate_rad_s`` the segments are at that constant rate and their mean raw value
    minus the bias is ``S (±rate e_a)``; with ``angle_rad`` each segment is one turn of
    that angle and the integral of ``raw − b`` over it is ``S (±angle e_a)``. The axis
    ``a`` and the sign are those of the largest component. ``S`` is solved by linear
    least squares over all segments and ``matrix = inv(S)``; the frame is the
    turntable's (the axes the unit was turned about), not the accelerometer's.

    Raises
    ------
    CalibrationError
        Neither or both of rate and angle, or some axis without a segment.
    """
    if (rate_rad_s is None) == (angle_rad is None):
        raise CalibrationError("turntable mode needs exactly one of a known rate or angle")
    gyro_raw = np.asarray(gyro_raw, dtype=np.float64)
    bias, bias_sigma = _rest_bias(gyro_raw, rest)
    known = rate_rad_s if rate_rad_s is not None else angle_rad
    assert known is not None
    r = _segment_values(t_ns, gyro_raw, bias, segments, mean=rate_rad_s is not None)
    axes = np.argmax(np.abs(r), axis=1)
    w = np.zeros_like(r)
    w[np.arange(r.shape[0]), axes] = np.sign(r[np.arange(r.shape[0]), axes]) * known
    missing = [name for i, name in enumerate("xyz") if not np.any(axes == i)]
    if missing:
        raise CalibrationError(
            f"{unit}: turntable segments about axis {', '.join(missing)} are missing; "
            "turn the unit about every axis"
        )
    s_t, *_ = np.linalg.lstsq(w, r, rcond=None)  # r = w @ S.T
    s = s_t.T
    matrix = np.linalg.inv(s)
    pred = w @ s.T
    resid = r - pred
    # Residual per segment in calibrated units: deg/s (rate mode) or deg (angle mode).
    res_angle = np.degrees(np.linalg.norm(resid @ matrix.T, axis=1))
    matrix_sigma, scale_sigma = _turntable_sigma(w, resid, s, matrix)
    mode = "turntable-rate" if rate_rad_s is not None else "turntable-angle"
    correction = SensorCorrection(
        bias=bias,
        matrix=matrix,
        residual_rms=float(np.sqrt(np.mean(np.radians(res_angle) ** 2))),
        raw_unit=raw_unit,
        extra={
            "residual_rms_unit": "rad/s" if rate_rad_s is not None else "rad",
            "mode": mode,
            "frame": "turntable axes",
            "bias_sigma": bias_sigma,
            "segments": len(segments),
        },
    )
    return GyroFit(
        correction=correction,
        bias_sigma=bias_sigma,
        matrix_sigma=matrix_sigma,
        scale_sigma_rel=scale_sigma,
        move_residual_deg=res_angle,
        move_residual_before_deg=np.degrees(np.linalg.norm(r - w, axis=1)),  # raw as SI
        axis_rotation_deg=np.degrees(np.sum(np.abs(w), axis=0)),
        mode=mode,
    )
