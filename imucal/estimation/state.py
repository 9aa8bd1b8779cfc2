"""State of the joint-constrained EKF: index layout of the error state and the nominal state.

Error state (the covariance ``P`` is over this vector), grouped by kind so that every
kind is one contiguous slice (units in body order, bodies in mechanism order)::

    δr_n  (3 per unit, m, reference frame)
    δv_n  (3 per unit, m/s, reference frame)
    δb_a,n (3 per unit, m/s², unit frame)
    δθ_b  (3 per body, rad, body frame: A_true = A (I + [δθ]×))
    δb_ω,b (3 per body, rad/s, frame of the body's rate gyroscope)
    δξ    (per joint vector u, joint order then unit order; KF1 only: 2 for a revolute
           joint, 3 for a spherical joint, in the unit-frame basis B)

The process couples only rows ``[0, core)`` with columns ``[3 nu, core)`` (see
:mod:`process`), which the covariance propagation exploits.

``u = u_nominal + B δξ``: for a revolute joint B spans the plane perpendicular to the
joint axis (expressed in the unit frame), so the component of u along the axis is not a
state at all — it cannot be observed from that joint's constraints and is held at its
prior. Vectors of fixed joints are held entirely (any point of a rigid connection is a
valid joint point). With ``estimate_vectors=False`` (KF2) no vector is a state.

The nominal state keeps attitudes as rotation matrices A_b (body to reference); the
results convert them to quaternions.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]


@dataclass(frozen=True)
class VectorSpec:
    """One joint vector u (from a unit to a joint centre, unit frame).

    Attributes
    ----------
    joint, unit
        Names.
    unit_index, body_index
        Indices into the layout's units and bodies.
    axis_unit
        Shape (3,) joint axis in the unit frame (revolute joints), else ``None``.
    estimated_dims
        Number of error-state components (0 held, 2 revolute, 3 spherical).
    """

    joint: str
    unit: str
    unit_index: int
    body_index: int
    axis_unit: FloatArray | None
    estimated_dims: int


@dataclass(frozen=True)
class StateLayout:
    """Index arrays of the error state (see the module docstring).

    Attributes
    ----------
    units, bodies
        Names in state order.
    unit_body
        Shape (nu,), body index of each unit.
    body_first_unit, gyro_unit
        Shape (nb,), index of each body's first unit and of the unit whose gyroscope
        gives the body's rate.
    r, v, ba
        Shape (nu, 3), error-state indices of each unit's position, velocity, accel bias.
    theta, bg
        Shape (nb, 3), indices of each body's attitude error and gyro bias.
    core
        9 nu + 6 nb: end of the unit and body states (start of the δξ).
    vectors
        The joint vectors u, in state order.
    u_index
        Shape (nv, 3), indices of each vector's δξ; unused slots hold ``size`` (a dummy
        index that addresses a zero appended to the error vector).
    u_basis
        Shape (nv, 3, 3), B: columns map δξ to δu in the unit frame (unused columns 0).
    size
        Length of the error state.
    """

    units: tuple[str, ...]
    bodies: tuple[str, ...]
    unit_body: IntArray
    body_first_unit: IntArray
    gyro_unit: IntArray
    r: IntArray
    v: IntArray
    ba: IntArray
    theta: IntArray
    bg: IntArray
    core: int
    vectors: tuple[VectorSpec, ...]
    u_index: IntArray
    u_basis: FloatArray
    u_map: FloatArray
    size: int

    @property
    def u_start(self) -> int:
        """Index of the first vector state (== ``core``)."""
        return self.core

    def vector_position(self, joint: str, unit: str) -> int:
        """Index of a vector in :attr:`vectors`."""
        for i, spec in enumerate(self.vectors):
            if spec.joint == joint and spec.unit == unit:
                return i
        raise KeyError((joint, unit))


def perpendicular_basis(axis: FloatArray) -> FloatArray:
    """Two unit vectors completing ``axis`` to a right-handed orthonormal frame.

    Parameters
    ----------
    axis
        Shape (3,), non-zero.

    Returns
    -------
    Shape (3, 2): columns e1, e2 with e1 × e2 = axis / |axis|.
    """
    a = np.asarray(axis, dtype=np.float64)
    a = a / np.linalg.norm(a)
    helper = np.eye(3)[int(np.argmin(np.abs(a)))]
    e1 = np.cross(helper, a)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(a, e1)
    return np.stack((e1, e2), axis=1)


def build_layout(
    bodies: list[tuple[str, list[str]]],
    gyro_units: list[str],
    vectors: list[tuple[str, str, FloatArray | None, str]],
    *,
    estimate_vectors: bool,
    held_joints: frozenset[str] = frozenset(),
) -> StateLayout:
    """Lay out the error state.

    Parameters
    ----------
    bodies
        (body name, its unit names) in mechanism order.
    gyro_units
        Per body, the unit whose gyroscope carries the body's rate.
    vectors
        (joint, unit, axis in the unit frame or None, joint type) per joint vector.
    estimate_vectors
        KF1 (True) or KF2 (False).
    held_joints
        Joints whose vectors are held entirely (no δξ), as a fixed joint's.
    """
    units: list[str] = []
    unit_body: list[int] = []
    first: list[int] = []
    for b, (_name, body_units) in enumerate(bodies):
        first.append(len(units))
        for unit in body_units:
            units.append(unit)
            unit_body.append(b)
    nu, nb = len(units), len(bodies)
    per_unit = np.arange(3 * nu, dtype=np.int64).reshape(nu, 3)
    per_body = np.arange(3 * nb, dtype=np.int64).reshape(nb, 3)
    r, v, ba = per_unit, per_unit + 3 * nu, per_unit + 6 * nu
    theta, bg = per_body + 9 * nu, per_body + 9 * nu + 3 * nb
    index = 9 * nu + 6 * nb
    core = index
    specs: list[VectorSpec] = []
    dims: list[int] = []
    bases: list[FloatArray] = []
    for joint, unit, axis, joint_type in vectors:
        basis = np.zeros((3, 3))
        if not estimate_vectors or joint_type == "fixed" or joint in held_joints:
            d = 0
        elif joint_type == "revolute":
            if axis is None:
                raise ValueError(f"revolute joint {joint} needs an axis")
            basis[:, :2] = perpendicular_basis(axis)
            d = 2
        else:
            basis = np.eye(3)
            d = 3
        u_index = units.index(unit)
        specs.append(
            VectorSpec(
                joint=joint,
                unit=unit,
                unit_index=u_index,
                body_index=unit_body[u_index],
                axis_unit=None if axis is None else np.asarray(axis, dtype=np.float64),
                estimated_dims=d,
            )
        )
        dims.append(d)
        bases.append(basis)
    size = index + int(sum(dims))
    u_idx = np.full((len(specs), 3), size, dtype=np.int64)
    u_map = np.zeros((3 * len(specs), size - core))
    for i, d in enumerate(dims):
        u_idx[i, :d] = np.arange(index, index + d)
        u_map[3 * i : 3 * i + 3, index - core : index - core + d] = bases[i][:, :d]
        index += d
    return StateLayout(
        units=tuple(units),
        bodies=tuple(name for name, _ in bodies),
        unit_body=np.asarray(unit_body, dtype=np.int64),
        body_first_unit=np.asarray(first, dtype=np.int64),
        gyro_unit=np.asarray([units.index(g) for g in gyro_units], dtype=np.int64),
        r=r,
        v=v,
        ba=ba,
        theta=theta,
        bg=bg,
        core=core,
        vectors=tuple(specs),
        u_index=u_idx,
        u_basis=np.asarray(bases, dtype=np.float64).reshape(-1, 3, 3),
        u_map=u_map,
        size=size,
    )


@dataclass
class NominalState:
    """The filter's nominal state (mutable; updated in place by the filter).

    Attributes
    ----------
    r, v
        Shape (nu, 3): unit positions (m) and velocities (m/s), reference frame.
    ba
        Shape (nu, 3): accelerometer biases, m/s², unit frame.
    att
        Shape (nb, 3, 3): A_b, body (first unit) frame to reference frame.
    bg
        Shape (nb, 3): gyro biases, rad/s, in the gyro unit's frame.
    u
        Shape (nv, 3): joint vectors, m, unit frame.
    """

    r: FloatArray
    v: FloatArray
    ba: FloatArray
    att: FloatArray
    bg: FloatArray
    u: FloatArray

    def copy(self) -> NominalState:
        """A deep copy."""
        return NominalState(
            r=self.r.copy(),
            v=self.v.copy(),
            ba=self.ba.copy(),
            att=self.att.copy(),
            bg=self.bg.copy(),
            u=self.u.copy(),
        )


def inject(state: NominalState, layout: StateLayout, dx: FloatArray) -> None:
    """Add an error-state correction to the nominal state, in place.

    ``r += δr``, ``v += δv``, ``b += δb``, ``A = A exp([δθ]×)``, ``u += B δξ``.

    Parameters
    ----------
    state
        Nominal state to correct.
    layout
        The error-state layout.
    dx
        Shape (size,), the correction.
    """
    nu = state.r.shape[0]
    nb = state.bg.shape[0]
    units = dx[: 9 * nu].reshape(3, nu, 3)
    state.r += units[0]
    state.v += units[1]
    state.ba += units[2]
    state.bg += dx[9 * nu + 3 * nb : layout.core].reshape(nb, 3)
    state.att[...] = state.att @ exp_so3(dx[9 * nu : 9 * nu + 3 * nb].reshape(nb, 3))
    if layout.size > layout.core:
        state.u += (layout.u_map @ dx[layout.core :]).reshape(-1, 3)


def exp_so3(phi: FloatArray) -> FloatArray:
    """Rotation matrices exp([phi]×) for phi of shape (B, 3) (Rodrigues), (B, 3, 3)."""
    th2 = np.sum(phi * phi, axis=1)
    if float(th2.max(initial=0.0)) < 1e-4:
        # |θ| < 0.01: Taylor series, exact to rounding (next terms below 1e-20)
        a = 1.0 - th2 / 6.0 * (1.0 - th2 / 20.0)  # sin θ / θ
        b = 0.5 - th2 / 24.0 * (1.0 - th2 / 30.0)  # (1 − cos θ) / θ²
    else:
        th = np.sqrt(th2)
        a = np.sinc(th / np.pi)
        half = np.sinc(th / (2.0 * np.pi))
        b = 0.5 * half * half
    k = np.zeros((phi.shape[0], 9))
    k[:, _SKEW_FLAT] = phi[:, _SKEW_SRC] * _SKEW_SIGN
    k3 = k.reshape(-1, 3, 3)
    out: FloatArray = np.eye(3) + a[:, None, None] * k3 + b[:, None, None] * (k3 @ k3)
    return out


_SKEW_FLAT = np.array([1, 2, 3, 5, 6, 7])
_SKEW_SRC = np.array([2, 1, 2, 0, 1, 0])
_SKEW_SIGN = np.array([-1.0, 1.0, 1.0, -1.0, -1.0, 1.0])


def project_vectors(
    state: NominalState,
    layout: StateLayout,
    covariance: FloatArray,
    reference_m: FloatArray,
    bound_m: float,
    clipped: IntArray,
) -> None:
    """Keep each u within ``bound_m`` of its reference in the estimated directions (in place).

    The deviation ``d = Bᵀ (u − u_ref)`` over the estimated columns of B (the plane ⊥ the
    axis of a revolute joint, all three for a spherical one) is shortened to
    ``bound_m`` when longer (estimate projection onto the plausible range, Simon & Chia
    2002), and the variance of those δξ raised to at least ``bound_m² / 3`` (uniform
    over the range): a vector at the edge of its range is not determined by the data.

    Parameters
    ----------
    state
        Nominal state; ``u`` (nv, 3) corrected in place, m, unit frames.
    layout
        State layout (bases, δξ indices).
    covariance
        Shape (n, n), posterior P; diagonal raised in place where clipped.
    reference_m
        Shape (nv, 3), the mechanism's vectors, m.
    bound_m
        Largest deviation, m (0: no projection).
    clipped
        Shape (nv,), steps each vector was clipped at; incremented.
    """
    if bound_m <= 0:
        return
    for i, spec in enumerate(layout.vectors):
        dims = spec.estimated_dims
        if dims == 0:
            continue
        basis = layout.u_basis[i][:, :dims]
        coords = basis.T @ (state.u[i] - reference_m[i])
        norm = float(np.sqrt(coords @ coords))
        if norm <= bound_m:
            continue
        state.u[i] += basis @ (coords * (bound_m / norm - 1.0))
        clipped[i] += 1
        for j in range(dims):
            col = int(layout.u_index[i][j])
            covariance[col, col] = max(covariance[col, col], bound_m * bound_m / 3.0)
