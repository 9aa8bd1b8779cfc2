"""State of the joint-constrained EKF: index layout of the error state and the nominal state.

Error state (the covariance ``P`` is over this vector), body-major::

    for each body b (mechanism order):
        for each unit n of b (file order):
            δr_n (3, m, ref.)  δv_n (3, m/s, ref.)  δb_a,n (3, m/s², unit frame)
        δθ_b (3, rad, body frame: A_true = A (I + [δθ]×))   δb_ω,b (3, rad/s, gyro unit frame)
    for each joint vector u (joint order, then unit order; KF1 only):
        δξ (2 for a revolute joint, 3 for a spherical joint, in the unit frame basis B)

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

from imucal.kinematics.rotations import rotvec_to_matrix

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
    body_blocks
        Per body (start, stop): its contiguous block of the error state.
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
    body_blocks: tuple[tuple[int, int], ...]
    vectors: tuple[VectorSpec, ...]
    u_index: IntArray
    u_basis: FloatArray
    size: int

    @property
    def u_start(self) -> int:
        """Index of the first vector state (== the end of the body blocks)."""
        return self.body_blocks[-1][1]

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
    """
    units: list[str] = []
    unit_body: list[int] = []
    r, v, ba, theta, bg = [], [], [], [], []
    blocks: list[tuple[int, int]] = []
    first: list[int] = []
    index = 0
    for b, (_name, body_units) in enumerate(bodies):
        start = index
        first.append(len(units))
        for unit in body_units:
            units.append(unit)
            unit_body.append(b)
            r.append(range(index, index + 3))
            v.append(range(index + 3, index + 6))
            ba.append(range(index + 6, index + 9))
            index += 9
        theta.append(range(index, index + 3))
        bg.append(range(index + 3, index + 6))
        index += 6
        blocks.append((start, index))
    specs: list[VectorSpec] = []
    dims: list[int] = []
    bases: list[FloatArray] = []
    for joint, unit, axis, joint_type in vectors:
        basis = np.zeros((3, 3))
        if not estimate_vectors or joint_type == "fixed":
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
    for i, d in enumerate(dims):
        u_idx[i, :d] = np.arange(index, index + d)
        index += d
    return StateLayout(
        units=tuple(units),
        bodies=tuple(name for name, _ in bodies),
        unit_body=np.asarray(unit_body, dtype=np.int64),
        body_first_unit=np.asarray(first, dtype=np.int64),
        gyro_unit=np.asarray([units.index(g) for g in gyro_units], dtype=np.int64),
        r=np.asarray(r, dtype=np.int64).reshape(-1, 3),
        v=np.asarray(v, dtype=np.int64).reshape(-1, 3),
        ba=np.asarray(ba, dtype=np.int64).reshape(-1, 3),
        theta=np.asarray(theta, dtype=np.int64).reshape(-1, 3),
        bg=np.asarray(bg, dtype=np.int64).reshape(-1, 3),
        body_blocks=tuple(blocks),
        vectors=tuple(specs),
        u_index=u_idx,
        u_basis=np.asarray(bases, dtype=np.float64).reshape(-1, 3, 3),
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
    state.r += dx[layout.r]
    state.v += dx[layout.v]
    state.ba += dx[layout.ba]
    state.bg += dx[layout.bg]
    state.att[...] = state.att @ rotvec_to_matrix(dx[layout.theta])
    if layout.vectors and layout.size > layout.u_start:
        ext = np.append(dx, 0.0)
        state.u += np.einsum("vij,vj->vi", layout.u_basis, ext[layout.u_index])
