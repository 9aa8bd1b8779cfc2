"""What the joint fits share: the prior constants, a side (one body seen through its first
unit), the prior of u, a joint's fit result, and Γ_ω(u) (conventions in
:mod:`imucal.identify.joint`).

Moved from :mod:`imucal.identify.joint`, which still gives every name.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]

#: Weight of the prior (1 / rad, whitened) that fixes the gauge of the nuisance angles.
NUISANCE_WEIGHT = 1.0
#: Prior 1σ of the accelerometer biases estimated with the vectors, m/s².
ACCEL_BIAS_PRIOR = 0.03
#: Prior 1σ of the gyro biases left after the rest means, rad/s.
GYRO_BIAS_PRIOR = 0.02
#: 1σ of the weak prior u ~ N(0, VECTOR_PRIOR_M² I) per component, m: a unit sits within
#: about half a metre of its joint on a lab rig. It changes nothing where the motion
#: determines u (σ of millimetres) and keeps u physical where it does not (a slow motion
#: whose centripetal accelerations are below the accelerometer's noise).
VECTOR_PRIOR_M = 0.5
#: 1σ of the sketch's axis guesses as priors, deg (weak: only unobserved directions).
AXIS_PRIOR_DEG = 20.0
#: 1σ of the hold on the heading of a parent's axis about the parent's only rotation
#: axis (:func:`fit_revolute`'s ``hold_parent_heading``), deg: it pins the heading the
#: motion does not observe to the sketch's, without moving what the motion observes.
HEADING_HOLD_DEG = 0.01
#: Largest number of samples entering the residuals of the final fit.
MAX_SAMPLES = 2500
#: Starts refined after ranking all of them by their initial cost.
N_REFINED_STARTS = 4
#: Samples of the quick multi-start fits.
START_SAMPLES = 600


@dataclass(frozen=True)
class Side:
    """One body of a joint (or the ground) on the stretch's time base.

    Attributes
    ----------
    omega
        Shape (K, 3), body rate, rad/s, body frame (zeros for the ground).
    domega
        Shape (K, 3), its derivative, rad/s².
    force
        Shape (K, 3), the first unit's specific force, m/s², body frame (−g for ground).
    ground
        Whether this side is the ground.
    """

    omega: FloatArray
    domega: FloatArray
    force: FloatArray
    ground: bool = False


@dataclass(frozen=True)
class VectorPrior:
    """The prior of a joint's vectors u: u ~ N(mean, σ² I) per side, body frames.

    A u the sketch gives is a guess: the mean, with the guess's σ
    (``results.VECTOR_GUESS_SIGMA_M`` by default); a u it does not give has the weak
    prior N(0, :data:`VECTOR_PRIOR_M`²). The prior only decides u in the directions the
    motion does not observe.

    Attributes
    ----------
    parent_mean, child_mean
        Shape (3,), m, the sides' first units' frames (``parent_mean`` unused for the
        ground).
    parent_sigma, child_sigma
        1σ per component, m.
    parent_guess, child_guess
        Whether the mean is the sketch's guess (else 0 with the weak prior).
    """

    parent_mean: FloatArray = field(default_factory=lambda: np.zeros(3))
    parent_sigma: float = VECTOR_PRIOR_M
    child_mean: FloatArray = field(default_factory=lambda: np.zeros(3))
    child_sigma: float = VECTOR_PRIOR_M
    parent_guess: bool = False
    child_guess: bool = False

    def stacked(self, ground: bool) -> tuple[FloatArray, FloatArray]:
        """(mean, σ), shape (n_u,) each, m: the child's for the ground (n_u = 3), else
        the parent's then the child's (n_u = 6)."""
        if ground:
            return np.asarray(self.child_mean, dtype=float), np.full(3, self.child_sigma)
        mean = np.concatenate([self.parent_mean, self.child_mean]).astype(float)
        return mean, np.repeat([self.parent_sigma, self.child_sigma], 3).astype(float)

    @property
    def any_guess(self) -> bool:
        """Whether the sketch gave a guess for some side."""
        return self.parent_guess or self.child_guess


@dataclass(frozen=True)
class JointFit:
    """Result of one joint's fit.

    Attributes
    ----------
    axis_parent, axis_child
        Shape (3,) unit axis in the parent's body frame (reference frame n for the
        ground) and in the child's body frame; ``None`` for a spherical joint.
    u_parent, u_child
        Shape (3,) m, from the sides' first units to the joint centre (``u_parent`` is
        ``None`` for the ground). Along-axis: Seel's convention (the point on the axis
        closest to the midpoint of the two units; to the unit for a ground joint).
    cov
        Covariance of the parameters (axis tangent angles in rad², u in m²), keyed by
        ``"axis_parent"``, ``"axis_child"`` (2 × 2, tangent plane), ``"u_parent"``,
        ``"u_child"`` (3 × 3, along-axis component removed).
    information_sv
        Per key, the singular values of the block's information matrix (inverse
        covariance), ascending: the excitation of each direction (1/rad², 1/m²).
    residual_rms
        Robust RMS of the final residuals: ``"gyro"`` (rad/s, vector fit),
        ``"accel_vector"`` (m/s², vector fit), ``"accel"`` (m/s², norm constraint) and
        ``"accel_without_u"`` (the norm constraint's residual with u = 0 and no biases:
        how much the joint model explains).
    correlation_factor
        Variance inflation applied for the residuals' autocorrelation (≥ 1).
    angle_range_deg, rate_rms_rad_s
        Range of the integrated joint angle over the stretch, deg, and RMS joint rate.
    phi0_rad
        Per window, the axis-perpendicular rotation from parent to child at the start.
    cost
        Final cost (robust, whitened).
    basis_parent, basis_child
        Shape (3, 3), columns (j, e1, e2) of each side (revolute joints): a parent
        vector v appears in the child frame as B_c diag(1, R(φ)) B_pᵀ v.
    cov_data
        ``"u_parent"``, ``"u_child"``: the covariance of u with the weak prior
        N(0, :data:`VECTOR_PRIOR_M`²) in place of the sketch's guesses (m², 3 × 3, the
        along-axis gauge removed): what the data alone locate, whatever the guess. Empty:
        as ``cov``.
    """

    axis_parent: FloatArray | None
    axis_child: FloatArray | None
    u_parent: FloatArray | None
    u_child: FloatArray
    cov: dict[str, FloatArray]
    information_sv: dict[str, FloatArray]
    residual_rms: dict[str, float]
    correlation_factor: float
    angle_range_deg: float
    rate_rms_rad_s: float
    phi0_rad: FloatArray = field(default_factory=lambda: np.zeros(0))
    cost: float = 0.0
    basis_parent: FloatArray | None = None
    basis_child: FloatArray | None = None
    cov_data: dict[str, FloatArray] = field(default_factory=dict)


def _cross(a: FloatArray, b: FloatArray) -> FloatArray:
    """Row-wise a × b for (K, 3) arrays (either may be a (3,) vector)."""
    a = np.broadcast_to(a, np.broadcast_shapes(np.shape(a), np.shape(b)))
    b = np.broadcast_to(b, a.shape)
    return np.stack(
        [
            a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1],
            a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2],
            a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0],
        ],
        axis=-1,
    )


def _gamma(omega: FloatArray, domega: FloatArray, u: FloatArray) -> FloatArray:
    """Γ_ω(u) = ω × (ω × u) + ω̇ × u, rows (K, 3)."""
    return _cross(omega, _cross(omega, u)) + _cross(domega, u)
