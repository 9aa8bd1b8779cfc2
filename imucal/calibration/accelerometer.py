"""Accelerometer calibration from static poses (9 parameters).

Model (Tedaldi, Pretto, Menegatti 2014)::

    calibrated = T K (raw − b),   T = [[1, t_xy, t_xz], [0, 1, t_yz], [0, 0, 1]],
                                  K = diag(k_x, k_y, k_z)

b: bias (raw units), K: scale (m/s² per raw unit), T: non-orthogonality (unit
upper-triangular, 3 angles). The calibrated frame has its z axis along the sensor's z
axis and its y axis in the sensor's y-z plane; the rotation of the frame is not
observable from gravity magnitude, so this canonical form fixes it. Least squares
(``scipy.optimize.least_squares``, analytic Jacobian) on ``g − ‖calibrated‖`` over the
per-pose mean raw values. The start comes from the data (an axis-aligned ellipsoid
fitted by linear least squares), so raw ADC counts work as well as m/s².

Local gravity: ``--gravity`` or the WGS 84 normal gravity (Somigliana's closed formula
with the second-order free-air height correction, NIMA TR8350.2, 3rd ed. 2000, eqs. 4-1
and 4-3), see :func:`normal_gravity`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from scipy.optimize import OptimizeResult, least_squares

from imucal.calibration.files import SensorCorrection
from imucal.errors import CalibrationError

FloatArray = npt.NDArray[np.float64]

# WGS 84 (NIMA TR8350.2, 3rd edition, 2000), table 3.1 and chapter 4.
_WGS84_A = 6378137.0  # semi-major axis, m
_WGS84_F = 1.0 / 298.257223563  # flattening
_WGS84_GAMMA_E = 9.7803253359  # normal gravity at the equator, m/s²
_WGS84_K = 0.00193185265241  # Somigliana's constant
_WGS84_E2 = 0.00669437999013  # first eccentricity squared
_WGS84_M = 0.00344978650684  # ω²a²b/GM


def normal_gravity(latitude_deg: float, height_m: float = 0.0) -> float:
    """WGS 84 normal gravity at a geodetic latitude and ellipsoidal height.

    Somigliana's formula ``γ = γe (1 + k sin²φ) / sqrt(1 − e² sin²φ)`` (NIMA TR8350.2
    eq. 4-1) with the free-air correction ``γh = γ [1 − 2/a (1 + f + m − 2 f sin²φ) h +
    3 h²/a²]`` (eq. 4-3).

    Parameters
    ----------
    latitude_deg
        Geodetic latitude, degrees (−90..90).
    height_m
        Height above the ellipsoid, m.

    Returns
    -------
    float
        Magnitude of gravity, m/s² (9.7803 at the equator, 9.8322 at the poles).
    """
    if not -90.0 <= latitude_deg <= 90.0 or not math.isfinite(height_m):
        raise CalibrationError(f"latitude must be within -90..90 degrees, got {latitude_deg}")
    s2 = math.sin(math.radians(latitude_deg)) ** 2
    gamma = _WGS84_GAMMA_E * (1.0 + _WGS84_K * s2) / math.sqrt(1.0 - _WGS84_E2 * s2)
    a = _WGS84_A
    correction = 1.0 - 2.0 / a * (1.0 + _WGS84_F + _WGS84_M - 2.0 * _WGS84_F * s2) * height_m
    return gamma * (correction + 3.0 * height_m**2 / a**2)


def accel_matrix(scale: FloatArray, misalignment: FloatArray) -> FloatArray:
    """M = T K from ``scale`` (k_x, k_y, k_z) and ``misalignment`` (t_xy, t_xz, t_yz)."""
    t = np.eye(3)
    t[0, 1], t[0, 2], t[1, 2] = misalignment
    m: FloatArray = t * np.asarray(scale)[None, :]
    return m


def _unpack(p: FloatArray) -> tuple[FloatArray, FloatArray]:
    return p[:3], accel_matrix(p[3:6], p[6:9])


def _residuals(p: FloatArray, means: FloatArray, g: float) -> FloatArray:
    bias, m = _unpack(p)
    cal = (means - bias) @ m.T
    out: FloatArray = g - np.linalg.norm(cal, axis=1)
    return out


def _jacobian(p: FloatArray, means: FloatArray, g: float) -> FloatArray:
    bias, m = _unpack(p)
    centred = means - bias  # (P, 3)
    cal = centred @ m.T
    u = cal / np.linalg.norm(cal, axis=1, keepdims=True)  # d|c|/dc
    k = p[3:6]
    t = np.eye(3)
    t[0, 1], t[0, 2], t[1, 2] = p[6:9]
    jac = np.empty((means.shape[0], 9))
    jac[:, 0:3] = -(u @ m)  # dc/db = -M
    jac[:, 3:6] = (u @ t) * centred  # dc/dk_i = T[:, i] (x - b)_i
    jac[:, 6] = u[:, 0] * k[1] * centred[:, 1]
    jac[:, 7] = u[:, 0] * k[2] * centred[:, 2]
    jac[:, 8] = u[:, 1] * k[2] * centred[:, 2]
    out: FloatArray = -jac  # residual is g - |c|
    return out


def initial_guess(means: FloatArray, g: float) -> FloatArray:
    """Data-driven start: an axis-aligned ellipsoid through the pose means.

    Solves ``Σ A_i x_i² + B_i x_i = 1`` by linear least squares; the centre is the bias
    and the semi-axes give the scales. Falls back to the per-axis mid-range and span
    when the ellipsoid is not real.

    Parameters
    ----------
    means
        Shape (P, 3), per-pose mean raw values.
    g
        Gravity, m/s².

    Returns
    -------
    numpy.ndarray
        Shape (9,): bias (3), scale (3), misalignment zeros (3).
    """
    x = np.asarray(means, dtype=np.float64)
    centre0 = 0.5 * (x.max(axis=0) + x.min(axis=0))
    span = 0.5 * (x.max(axis=0) - x.min(axis=0))
    span = np.where(span > 0, span, 1.0)
    z = (x - centre0) / span  # conditioned coordinates
    design = np.hstack([z * z, z])
    coef, *_ = np.linalg.lstsq(design, np.ones(x.shape[0]), rcond=None)
    a, b = coef[:3], coef[3:]
    if np.all(a > 0):
        centre_z = -b / (2.0 * a)
        level = 1.0 + float(np.sum(b * b / (4.0 * a)))
        semi = np.sqrt(level / a)  # semi-axes in z units
        bias = centre0 + centre_z * span
        scale = g / (semi * span)
    else:
        bias, scale = centre0, g / span
    return np.concatenate([bias, scale, np.zeros(3)])


@dataclass(frozen=True)
class AccelFit:
    """Result of the accelerometer calibration.

    Attributes
    ----------
    correction
        ``calibrated = matrix @ (raw − bias)``: bias in raw units, matrix = T K.
    scale
        Shape (3,), K diagonal, m/s² per raw unit.
    misalignment
        Shape (3,), (t_xy, t_xz, t_yz) of T, dimensionless (≈ rad).
    bias_sigma, scale_sigma, misalignment_sigma
        Shape (3,) each, 1σ from the fit (raw units; m/s² per raw unit; rad).
    non_orthogonality_deg
        Shape (3,), 90° minus the angle between the sensor's axis pairs (xy, xz, yz).
    non_orthogonality_sigma_deg
        Shape (3,), its 1σ, degrees.
    pose_residual_m_s2
        Shape (P,), ``‖calibrated pose mean‖ − g`` per pose after the fit, m/s².
    pose_residual_before_m_s2
        Shape (P,), the same before: with the raw values as they are when they are in
        m/s², or with the data-driven start when they are in other units.
    residual_rms_m_s2
        RMS of ``pose_residual_m_s2``, m/s².
    gravity_m_s2
        The gravity magnitude used, m/s².
    directions
        Shape (P, 3), unit vectors of the calibrated per-pose specific force (up).
    parameters
        Shape (9,): bias (3), scale (3), misalignment (3).
    covariance
        Shape (9, 9), covariance of ``parameters`` from the fit.
    """

    correction: SensorCorrection
    scale: FloatArray
    misalignment: FloatArray
    bias_sigma: FloatArray
    scale_sigma: FloatArray
    misalignment_sigma: FloatArray
    non_orthogonality_deg: FloatArray
    non_orthogonality_sigma_deg: FloatArray
    pose_residual_m_s2: FloatArray
    pose_residual_before_m_s2: FloatArray
    residual_rms_m_s2: float
    gravity_m_s2: float
    directions: FloatArray
    parameters: FloatArray
    covariance: FloatArray


def calibrated_directions(parameters: FloatArray, means: FloatArray) -> FloatArray:
    """Unit vectors of ``T K (means − b)`` for parameters (9,) and raw means (P, 3)."""
    bias, m = _unpack(np.asarray(parameters, dtype=np.float64))
    cal = (np.asarray(means) - bias) @ m.T
    out: FloatArray = cal / np.linalg.norm(cal, axis=1, keepdims=True)
    return out


def non_orthogonality_deg(matrix: FloatArray) -> FloatArray:
    """90° minus the angles between the sensor's axes (rows of inv(M)): xy, xz, yz."""
    axes = np.linalg.inv(matrix)
    axes = axes / np.linalg.norm(axes, axis=1, keepdims=True)
    pairs = ((0, 1), (0, 2), (1, 2))
    return np.array(
        [90.0 - math.degrees(math.acos(np.clip(axes[i] @ axes[j], -1, 1))) for i, j in pairs]
    )


def _solve(p0: FloatArray, x: FloatArray, g: float) -> OptimizeResult:
    """Levenberg-Marquardt on ``g − |calibrated|`` from ``p0`` (scipy's result)."""
    return least_squares(
        _residuals,
        p0,
        jac=_jacobian,
        args=(x, g),
        method="lm",
        x_scale="jac",
        xtol=1e-12,
        ftol=1e-12,
        gtol=1e-12,
        max_nfev=2000,
    )


def _solve_unmirrored(p0: FloatArray, x: FloatArray, g: float, unit: str) -> FloatArray:
    """The fitted parameters, with positive scales (a negative scale is the mirror
    solution: the axis sign is flipped back and the fit redone)."""
    result = _solve(p0, x, g)
    if not result.success or not np.all(np.isfinite(result.x)):
        raise CalibrationError(f"{unit}: accelerometer fit did not converge: {result.message}")
    p: FloatArray = result.x
    if np.any(p[3:6] <= 0):
        # A negative scale is the mirror solution; flip the axis sign back.
        p = p.copy()
        p[3:6] = np.abs(p[3:6])
        result = _solve(p, x, g)
        p = result.x
    return p


def _covariance(p: FloatArray, x: FloatArray, g: float, unit: str) -> tuple[FloatArray, FloatArray]:
    """The residuals, shape (P,), m/s², and the parameters' covariance, shape (9, 9),
    from the residual variance per degree of freedom; refuses a singular fit."""
    residual = _residuals(p, x, g)
    jac = _jacobian(p, x, g)
    dof = max(x.shape[0] - 9, 1)
    s2 = float(residual @ residual) / dof
    jtj = jac.T @ jac
    # identifiability judged on unit-norm columns: bias (counts ~1e4) and scale (~1e-3
    # m/s² per count) differ by many decades in raw counts without being degenerate
    norms = np.linalg.norm(jac, axis=0)
    scaled = jac / np.where(norms > 0, norms, 1.0)
    if np.linalg.cond(scaled.T @ scaled) > 1e14:
        raise CalibrationError(
            f"{unit}: accelerometer fit is singular: the poses do not determine all 9 "
            "parameters (add poses with every axis up and down)"
        )
    cov: FloatArray = s2 * np.linalg.inv(jtj)
    return residual, cov


def _non_orthogonality(p: FloatArray, cov: FloatArray) -> tuple[FloatArray, FloatArray]:
    """The non-orthogonality angles of the fitted matrix and their 1σ, shape (3,), deg."""
    # 1σ of the non-orthogonality angles by linear propagation of cov (finite differences).
    base = non_orthogonality_deg(_unpack(p)[1])
    dn = np.zeros((3, 9))
    for j in range(3, 9):
        step = 1e-7 * max(abs(p[j]), 1e-3)
        q = p.copy()
        q[j] += step
        dn[:, j] = (non_orthogonality_deg(_unpack(q)[1]) - base) / step
    no_sigma: FloatArray = np.sqrt(np.maximum(np.diag(dn @ cov @ dn.T), 0.0))
    return base, no_sigma


def fit_accelerometer(
    means: FloatArray,
    *,
    gravity_m_s2: float,
    raw_unit: str | None = "m/s^2",
    unit: str = "unit",
) -> AccelFit:
    """Fit bias, scale and non-orthogonality to per-pose mean raw values.

    Parameters
    ----------
    means
        Shape (P, 3), per-pose mean raw values (raw units: m/s² or counts), P ≥ 9.
    gravity_m_s2
        Local gravity magnitude, m/s².
    raw_unit
        Unit of ``means`` (written to the result); ``"m/s^2"`` also selects the
        "before" residual without calibration.
    unit
        Unit name for messages.

    Returns
    -------
    AccelFit

    Raises
    ------
    CalibrationError
        Fewer than 10 poses, or a fit that does not converge or is singular.
    """
    x = np.asarray(means, dtype=np.float64)
    if x.ndim != 2 or x.shape[1] != 3 or x.shape[0] < 10:
        raise CalibrationError(
            f"{unit}: accelerometer fit needs at least 10 poses, got {x.shape[0]}"
        )
    g = float(gravity_m_s2)
    p0 = initial_guess(x, g)
    p = _solve_unmirrored(p0, x, g, unit)
    residual, cov = _covariance(p, x, g, unit)
    sigma = np.sqrt(np.maximum(np.diag(cov), 0.0))
    bias, matrix = _unpack(p)
    base, no_sigma = _non_orthogonality(p, cov)
    before = np.linalg.norm(x, axis=1) - g if raw_unit == "m/s^2" else -_residuals(p0, x, g)
    cal = (x - bias) @ matrix.T
    rms = float(np.sqrt(np.mean(residual**2)))
    return AccelFit(
        correction=SensorCorrection(
            bias=bias,
            matrix=matrix,
            residual_rms=rms,
            raw_unit=raw_unit,
            extra={
                "model": "matrix = T K, T = [[1, t_xy, t_xz], [0, 1, t_yz], [0, 0, 1]]",
                "bias_sigma": sigma[:3],
                "scale": p[3:6],
                "scale_sigma": sigma[3:6],
                "misalignment": p[6:9],
                "misalignment_sigma": sigma[6:9],
                "non_orthogonality_deg": base,
                "non_orthogonality_sigma_deg": no_sigma,
                "gravity_m_s2": g,
                "poses": int(x.shape[0]),
                "pose_residual_m_s2": -residual,
            },
        ),
        scale=p[3:6].copy(),
        misalignment=p[6:9].copy(),
        bias_sigma=sigma[:3],
        scale_sigma=sigma[3:6],
        misalignment_sigma=sigma[6:9],
        non_orthogonality_deg=base,
        non_orthogonality_sigma_deg=no_sigma,
        pose_residual_m_s2=-residual,
        pose_residual_before_m_s2=np.asarray(before, dtype=np.float64),
        residual_rms_m_s2=rms,
        gravity_m_s2=g,
        directions=cal / np.linalg.norm(cal, axis=1, keepdims=True),
        parameters=p.copy(),
        covariance=cov,
    )
