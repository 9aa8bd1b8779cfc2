"""Rotation A_mn between two units on one body (``v_m = A_mn v_n``).

Two independent estimates, fused by their covariances:

- gravity: the calibrated per-pose gravity directions of both units, Wahba's problem
  (``scipy.spatial.transform.Rotation.align_vectors``);
- rates: the calibrated angular rates during the moves, sample by sample
  (``ω_m = A_mn ω_n``), again Wahba's problem — where both units have gyroscopes.

Covariance of either estimate, for a small rotation error δ (rad, about unit m's axes,
``A = exp(δ) Â``): ``s² (Σ_i (‖v_i‖² I − v_i v_iᵀ))⁻¹`` with ``v_i = Â b_i`` and ``s²``
the residual variance per noise degree of freedom (2 per unit vector, 3 per rate
sample). The rate estimate also carries the gyroscope calibration's misalignment 1σ as
a floor, since errors in the gyro matrices rotate all rates alike. Expected accuracy of
the gravity estimate: about √(σ_m² + σ_n²)/g · √(3/(2N)) per axis.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt
from scipy.spatial.transform import Rotation

from imucal.errors import CalibrationError

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class WahbaEstimate:
    """One Wahba solution.

    Attributes
    ----------
    matrix
        Shape (3, 3), A_mn.
    covariance_rad2
        Shape (3, 3), covariance of the rotation error about m's axes, rad².
    residual_deg
        RMS angle between ``A b_i`` and ``a_i`` over the pairs, degrees.
    count
        Number of vector pairs.
    """

    matrix: FloatArray
    covariance_rad2: FloatArray
    residual_deg: float
    count: int

    @property
    def sigma_deg(self) -> FloatArray:
        """Shape (3,), 1σ about m's x, y, z axes, degrees."""
        out: FloatArray = np.degrees(np.sqrt(np.maximum(np.diag(self.covariance_rad2), 0.0)))
        return out


def _angles_deg(a: FloatArray, b: FloatArray) -> FloatArray:
    cross = np.linalg.norm(np.cross(a, b), axis=-1)
    dot = np.sum(a * b, axis=-1)
    return np.degrees(np.arctan2(cross, dot))


def wahba(a: FloatArray, b: FloatArray, *, unit_vectors: bool) -> WahbaEstimate:
    """Rotation A with ``a_i ≈ A b_i`` and its covariance (see the module docstring).

    Parameters
    ----------
    a, b
        Shape (K, 3): vectors in frames m and n (unit vectors, or rates in rad/s).
    unit_vectors
        Whether the pairs are unit directions (2 noise dof each) or full vectors (3).
    """
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    count = a.shape[0]
    if unit_vectors:
        # scipy's sensitivity matrix is (Σ (I − v vᵀ))⁻¹ for unit weights and vectors.
        rotation, _, sensitivity = Rotation.align_vectors(a, b, return_sensitivity=True)
    else:
        rotation, _ = Rotation.align_vectors(a, b)
    v = rotation.apply(b)
    resid = a - v
    dof_per = 2 if unit_vectors else 3
    dof = max(dof_per * count - 3, 1)
    s2 = float(np.sum(resid**2)) / dof
    if not unit_vectors:
        norms = np.sum(v * v, axis=1)
        sensitivity = np.linalg.inv(norms.sum() * np.eye(3) - v.T @ v)
    cov = s2 * np.asarray(sensitivity, dtype=np.float64)
    return WahbaEstimate(
        matrix=rotation.as_matrix(),
        covariance_rad2=cov,
        residual_deg=float(np.sqrt(np.mean(_angles_deg(a, v) ** 2))),
        count=count,
    )


@dataclass(frozen=True)
class AlignmentFit:
    """A_mn of unit n relative to unit m.

    Attributes
    ----------
    matrix
        Shape (3, 3), fused A_mn.
    covariance_rad2
        Shape (3, 3), covariance of its rotation error about m's axes, rad².
    residual_deg
        RMS angle between ``A d_n`` and ``d_m`` over the common poses, degrees.
    pose_residual_deg
        Shape (P,), that angle per pose, degrees.
    gravity
        The estimate from the gravity directions.
    rates
        The estimate from the rates during the moves, or ``None``.
    difference_deg
        Angle between the two estimates, degrees, or ``None``.
    notes
        Warnings (e.g. the two estimates disagree).
    """

    matrix: FloatArray
    covariance_rad2: FloatArray
    residual_deg: float
    pose_residual_deg: FloatArray
    gravity: WahbaEstimate
    rates: WahbaEstimate | None
    difference_deg: float | None
    notes: list[str] = field(default_factory=list)

    @property
    def sigma_deg(self) -> FloatArray:
        """Shape (3,), 1σ about m's x, y, z axes, degrees."""
        out: FloatArray = np.degrees(np.sqrt(np.maximum(np.diag(self.covariance_rad2), 0.0)))
        return out

    @property
    def euler_zyx_deg(self) -> FloatArray:
        """``[z, y, x]``, degrees, ``A = Rz(z) Ry(y) Rx(x)``."""
        out: FloatArray = Rotation.from_matrix(self.matrix).as_euler("ZYX", degrees=True)
        return out


def wahba_covariance_from_inputs(
    directions_m: FloatArray,
    directions_n: FloatArray,
    jacobians_m: FloatArray,
    covariance_m: FloatArray,
    jacobians_n: FloatArray,
    covariance_n: FloatArray,
) -> FloatArray:
    """Covariance of the gravity Wahba rotation due to the accelerometer calibrations.

    The per-pose directions depend on each unit's calibration parameters; their errors
    are common to all poses, so they do not show in the Wahba residual. First order:
    ``δθ = (Σ [v]ₓᵀ[v]ₓ)⁻¹ Σ [v]ₓᵀ (δa − Â δb)`` with ``v = Â b``.

    Parameters
    ----------
    directions_m, directions_n
        Shape (P, 3), unit directions (a, b of the Wahba problem).
    jacobians_m, jacobians_n
        Shape (P, 3, q), derivative of each direction w.r.t. its unit's q parameters.
    covariance_m, covariance_n
        Shape (q, q), the parameters' covariances.

    Returns
    -------
    numpy.ndarray
        Shape (3, 3), rad².
    """
    rotation, _ = Rotation.align_vectors(directions_m, directions_n)
    a_hat = rotation.as_matrix()
    v = directions_n @ a_hat.T
    norms = np.sum(v * v, axis=1)
    info = norms.sum() * np.eye(3) - v.T @ v
    # residual e = a - A b ≈ -[v]x δθ + δa - A δb; δθ = info⁻¹ Σ [v]xᵀ (δa - A δb)
    skew = np.zeros((v.shape[0], 3, 3))
    skew[:, 0, 1], skew[:, 0, 2], skew[:, 1, 2] = -v[:, 2], v[:, 1], -v[:, 0]
    skew[:, 1, 0], skew[:, 2, 0], skew[:, 2, 1] = v[:, 2], -v[:, 1], v[:, 0]
    lhs = np.linalg.inv(info)
    g_m = lhs @ np.einsum("pji,pjq->iq", -skew, jacobians_m)
    g_n = lhs @ np.einsum("pji,pjq->iq", -skew, -(a_hat @ jacobians_n))
    out: FloatArray = g_m @ covariance_m @ g_m.T + g_n @ covariance_n @ g_n.T
    return out


def align_units(
    directions_m: FloatArray,
    directions_n: FloatArray,
    *,
    calibration_covariance_rad2: FloatArray | None = None,
    rates_m: FloatArray | None = None,
    rates_n: FloatArray | None = None,
    rate_floor_rad: float = 0.0,
    names: tuple[str, str] = ("m", "n"),
) -> AlignmentFit:
    """Estimate A_mn from common poses and, optionally, rates during the moves.

    Parameters
    ----------
    directions_m, directions_n
        Shape (P, 3), calibrated unit gravity directions of the same poses, P ≥ 3.
    rates_m, rates_n
        Shape (K, 3), calibrated rates of time-matched samples during the moves, rad/s.
    calibration_covariance_rad2
        Shape (3, 3), covariance of the gravity estimate due to the accelerometer
        calibrations (:func:`wahba_covariance_from_inputs`), added to its noise part.
    rate_floor_rad
        1σ per axis added to the rate estimate for the gyro calibrations' misalignment
        uncertainty, rad.
    names
        Unit names (m, n) for messages.

    Returns
    -------
    AlignmentFit

    Raises
    ------
    CalibrationError
        Fewer than 3 poses, or directions that do not span two dimensions.
    """
    d_m = np.asarray(directions_m, dtype=np.float64)
    d_n = np.asarray(directions_n, dtype=np.float64)
    if d_m.shape[0] < 3:
        raise CalibrationError(
            f"{names[1]} relative to {names[0]}: need at least 3 common poses, got {d_m.shape[0]}"
        )
    singular = np.linalg.svd(d_n, compute_uv=False)
    if singular[1] < 0.05 * singular[0]:
        raise CalibrationError(
            f"{names[1]} relative to {names[0]}: the common poses' gravity directions are "
            "(nearly) parallel; the rotation is not determined"
        )
    gravity = wahba(d_m, d_n, unit_vectors=True)
    if calibration_covariance_rad2 is not None:
        gravity = WahbaEstimate(
            matrix=gravity.matrix,
            covariance_rad2=gravity.covariance_rad2 + calibration_covariance_rad2,
            residual_deg=gravity.residual_deg,
            count=gravity.count,
        )
    rates = None
    difference = None
    notes: list[str] = []
    matrix, cov = gravity.matrix, gravity.covariance_rad2
    if rates_m is not None and rates_n is not None and rates_m.shape[0] >= 10:
        rates = wahba(rates_m, rates_n, unit_vectors=False)
        cov_r = rates.covariance_rad2 + rate_floor_rad**2 * np.eye(3)
        delta = Rotation.from_matrix(rates.matrix) * Rotation.from_matrix(gravity.matrix).inv()
        dvec = delta.as_rotvec()
        difference = float(np.degrees(np.linalg.norm(dvec)))
        info_g = np.linalg.inv(gravity.covariance_rad2)
        info_r = np.linalg.inv(cov_r)
        cov = np.linalg.inv(info_g + info_r)
        step = cov @ info_r @ dvec
        matrix = (Rotation.from_rotvec(step) * Rotation.from_matrix(gravity.matrix)).as_matrix()
        chi2 = float(dvec @ np.linalg.solve(gravity.covariance_rad2 + cov_r, dvec))
        if chi2 > 16.0 * 3 and difference > 0.05:
            notes.append(
                f"{names[1]} relative to {names[0]}: the estimates from gravity and from the "
                f"gyro rates differ by {difference:.3f}° (more than their 1σ suggests); check "
                "that the units were rigidly mounted and their clocks agree"
            )
    pose_res = _angles_deg(d_m, d_n @ matrix.T)
    return AlignmentFit(
        matrix=matrix,
        covariance_rad2=cov,
        residual_deg=float(math.sqrt(float(np.mean(pose_res**2)))),
        pose_residual_deg=pose_res,
        gravity=gravity,
        rates=rates,
        difference_deg=difference,
        notes=notes,
    )
