"""Observation model of the filter: the paper's constraints, eqs. 25–32, with Jacobians.

Every observation is a pseudo-measurement y = 0 = h(x) + noise. Row groups, in order:

1. **Joint position and velocity** (eqs. 8–9, 54–55). The joint point seen from unit m
   on body b is ``r_m + A_b c_m`` with ``c_m = A_1m u_m`` (u in the body frame); its
   velocity is ``v_m + A_b (ω_b × c_m)``. Per joint, the mean over the parent's units
   minus the mean over the child's units is zero (the paper's summed form of eq. 55;
   a ground parent is the fixed anchor point). 3 + 3 rows per joint.
2. **Placement** (eq. 28): for each further unit n of a body,
   ``r_n − r_1 − A_b ū_1n`` and ``v_n − v_1 − A_b (ω_b × ū_1n)``. 3 + 3 rows.
3. **Revolute orientation**: the child's axis stays the parent's axis; with e1, e2 ⊥ the
   axis in the child frame and ā_p the axis in the parent frame (the reference axis for
   a ground parent): ``(A_p ā_p)·(A_c e_i) = 0``, i = 1, 2. 2 rows per revolute joint.
4. **Fixed orientation**: ``log(R0ᵀ A_pᵀ A_c) = 0`` with R0 the initial relative
   rotation. 3 rows per fixed joint.
5. **u consistency** (eq. 30, KF1): for each joint and body with several units,
   ``u_1 − A_1n u_n − ū_1n = 0``, projected on the plane ⊥ the axis for a revolute
   joint (the along-axis row involves no state). 2 or 3 rows per further unit.

Measurement noise R: diagonal deviations per row (joints σ_j, placement and consistency
σ_p, orientation σ_o, velocity rows a floor σ_v), plus, for the rows that use the
gyroscope (every velocity row), the white gyro noise carried through: the rows depend on
ω̃ exactly as on −b_ω, so ``R += H_bω Σ_ω H_bωᵀ`` with Σ_ω = N_ω² f per axis (the
discrete variance of one sample at rate f). This couples the velocity rows of one body.

The Jacobian H is assembled from its blocks in one ``bincount`` over precomputed flat
indices (blocks of one row and state add up), so no Python loop runs per row.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from imucal.estimation.process import fast_skew
from imucal.estimation.state import NominalState, StateLayout
from imucal.kinematics.rotations import matrix_to_rotvec

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

GROUND = -1


@dataclass(frozen=True)
class JointDescription:
    """A joint as the observation model sees it (built by :mod:`run` from a Mechanism).

    Attributes
    ----------
    name, type
        Joint name and ``"revolute" | "spherical" | "fixed"``.
    parent, child
        Body indices (``GROUND`` = -1 for the ground).
    parent_vectors, child_vectors
        Indices into the layout's vectors of the u's of the parent's / child's units.
    anchor_m
        Shape (3,), the fixed joint point for a ground parent (reference frame), else 0.
    axis_parent
        Shape (3,), revolute axis in the parent body frame (reference frame for ground).
    child_perp
        Shape (3, 2), two unit vectors ⊥ the axis in the child body frame.
    relative_rotation
        Shape (3, 3), initial A_pᵀ A_c (fixed joints).
    """

    name: str
    type: str
    parent: int
    child: int
    parent_vectors: tuple[int, ...]
    child_vectors: tuple[int, ...]
    anchor_m: FloatArray
    axis_parent: FloatArray
    child_perp: FloatArray
    relative_rotation: FloatArray


@dataclass(frozen=True)
class ObservationModel:
    """Precomputed structure of the observations (build with :func:`build_observations`).

    Attributes
    ----------
    layout
        Error-state layout.
    rows
        Total number of rows m.
    row_group
        Shape (m,), index into ``group_names`` of each row.
    group_names
        Human-readable constraint names ("joint elbow position", ...).
    row_var
        Shape (m,), constant part of R's diagonal.
    gyro_var
        Shape (3 nb,), discrete gyro white-noise variance per body axis, (rad/s)².
    bg_cols
        Shape (3 nb,), error-state columns of the gyro biases.
    consistency_rows
        slice of the u-consistency rows.
    adapt_bodies
        Body indices that have consistency rows (adaptive Q_u), in row order.
    adapt_n
        Shape (Nc, Nc), block-diagonal N = H_u H_uᵀ of the consistency rows.
    adapt_indicator
        Shape (len(adapt_bodies), Nc), 1 where a consistency row belongs to a body.
    adapt_trnn
        Shape (len(adapt_bodies),), tr(N_i N_i).
    adapt_cols
        Per adapted body, the error-state columns of its vectors' δξ.
    """

    layout: StateLayout
    rows: int
    row_group: IntArray
    group_names: tuple[str, ...]
    row_var: FloatArray
    gyro_var: FloatArray
    bg_cols: IntArray
    consistency_rows: slice
    adapt_bodies: tuple[int, ...]
    adapt_n: FloatArray
    adapt_indicator: FloatArray
    adapt_trnn: FloatArray
    adapt_cols: tuple[IntArray, ...]
    # point terms
    t_unit: IntArray
    t_body: IntArray
    t_src: IntArray
    t_g: FloatArray
    t_sign5: FloatArray
    gyro_alignment: FloatArray
    gyro_alignment_t: FloatArray
    m_sum: FloatArray
    pos_const: FloatArray
    const_c: FloatArray
    vec_alignment: FloatArray
    groups: int
    # revolute orientation
    o_child: IntArray
    o_parent: IntArray
    o_axis: FloatArray
    o_axis_skew: FloatArray
    o_perp: FloatArray
    # fixed orientation
    f_child: IntArray
    f_parent: IntArray
    f_r0t: FloatArray
    # consistency
    c_first: IntArray
    c_other: IntArray
    c_proj: FloatArray
    c_proj_align: FloatArray
    c_offset: FloatArray
    c_valid: IntArray
    c_matrix: FloatArray
    c_const: FloatArray
    # assembly
    const_values: FloatArray
    flat_index: IntArray
    gyro_identity: bool
    vec_identity: bool
    workspace: FloatArray = field(repr=False, compare=False)
    c_all: FloatArray = field(repr=False, compare=False)


def _flat(rows: IntArray, cols: IntArray, n: int, m: int) -> IntArray:
    """rows (..., p, 1) and cols (..., 1, q) -> flat indices, dummy columns -> m·n."""
    out = rows * n + cols
    return np.where(cols >= n, m * n, out)


@dataclass
class _PointTerms:
    """The point terms of the joint and placement groups (see :func:`_point_terms`)."""

    unit: IntArray
    body: IntArray
    sign: FloatArray
    src: IntArray
    group: IntArray
    const_c: list[FloatArray]
    pos_const: list[FloatArray]
    labels: list[str]
    sigmas: list[float]
    g: FloatArray
    ucols: IntArray
    m_sum: FloatArray


def _point_terms(
    layout: StateLayout,
    joints: list[JointDescription],
    offsets_body: FloatArray,
    vec_alignment: FloatArray,
    sigma_joint_m: float,
    sigma_placement_m: float,
) -> _PointTerms:
    """Rows 1 and 2 of the module docstring: one group per joint and per further unit.

    Each group sums signed point terms ``r_m + A_b c`` (c a vector u, or a placement
    offset ū_1n for the ``src`` entries ≥ nv).
    """
    n = layout.size
    vectors = layout.vectors
    nv = len(vectors)
    t_unit: list[int] = []
    t_body: list[int] = []
    t_sign: list[float] = []
    t_src: list[int] = []
    t_group: list[int] = []
    const_c: list[FloatArray] = [np.zeros(3)]
    pos_const: list[FloatArray] = []
    group_label: list[str] = []
    group_sigma: list[float] = []
    for joint in joints:
        g = len(pos_const)
        sides = [(joint.parent_vectors, 1.0), (joint.child_vectors, -1.0)]
        for vec_ids, sign in sides:
            for vid in vec_ids:
                t_unit.append(vectors[vid].unit_index)
                t_body.append(vectors[vid].body_index)
                t_sign.append(sign / len(vec_ids))
                t_src.append(vid)
                t_group.append(g)
        pos_const.append(joint.anchor_m if joint.parent == GROUND else np.zeros(3))
        group_label.append(f"joint {joint.name}")
        group_sigma.append(sigma_joint_m)
    for b, body in enumerate(layout.bodies):
        first = int(layout.body_first_unit[b])
        for unit in np.nonzero(layout.unit_body == b)[0]:
            if unit == first:
                continue
            g = len(pos_const)
            const_c.append(np.asarray(offsets_body[unit], dtype=np.float64))
            t_unit += [int(unit), first]
            t_body += [b, b]
            t_sign += [1.0, -1.0]
            t_src += [nv, nv + len(const_c) - 1]
            t_group += [g, g]
            pos_const.append(np.zeros(3))
            group_label.append(f"placement {body}/{layout.units[unit]}")
            group_sigma.append(sigma_placement_m)
    ngroups = len(pos_const)
    nterms = len(t_unit)
    t_sign_a = np.asarray(t_sign)
    t_src_a = np.asarray(t_src, dtype=np.int64)
    t_group_a = np.asarray(t_group, dtype=np.int64)
    m_sum = np.zeros((ngroups, nterms))
    m_sum[t_group_a, np.arange(nterms)] = t_sign_a
    t_g = np.zeros((nterms, 3, 3))
    t_ucols = np.full((nterms, 3), n, dtype=np.int64)
    for t in np.nonzero(t_src_a < nv)[0]:
        vid = int(t_src_a[t])
        t_g[t] = vec_alignment[vid] @ layout.u_basis[vid]
        t_ucols[t] = layout.u_index[vid]
    return _PointTerms(
        unit=np.asarray(t_unit, dtype=np.int64),
        body=np.asarray(t_body, dtype=np.int64),
        sign=t_sign_a,
        src=t_src_a,
        group=t_group_a,
        const_c=const_c,
        pos_const=pos_const,
        labels=group_label,
        sigmas=group_sigma,
        g=t_g,
        ucols=t_ucols,
        m_sum=m_sum,
    )


@dataclass
class _Consistency:
    """The u-consistency pairs (row 5 of the module docstring), sorted by body."""

    first: list[int]
    other: list[int]
    proj: list[FloatArray]
    offset: list[FloatArray]
    dims: list[int]
    body: list[int]
    label: list[int]
    labels: list[str]

    @property
    def rows(self) -> int:
        """Number of consistency rows."""
        return int(sum(self.dims))


def _consistency_pairs(
    layout: StateLayout,
    joints: list[JointDescription],
    offsets_body: FloatArray,
    vec_alignment: FloatArray,
) -> _Consistency:
    """For each joint and body with several units, one pair (first unit's u, another's)."""
    vectors = layout.vectors
    c_first: list[int] = []
    c_other: list[int] = []
    c_proj: list[FloatArray] = []
    c_offset: list[FloatArray] = []
    c_dims: list[int] = []
    c_body: list[int] = []
    c_label: list[int] = []
    cons_labels: list[str] = []
    for joint in joints:
        for vec_ids in (joint.parent_vectors, joint.child_vectors):
            if len(vec_ids) < 2 or vectors[vec_ids[0]].estimated_dims == 0:
                continue
            first_vec = vec_ids[0]
            spec = vectors[first_vec]
            proj = np.zeros((3, 3))
            dims = spec.estimated_dims
            if dims == 2:
                proj[:2] = layout.u_basis[first_vec][:, :2].T
            else:
                proj = np.eye(3)
            cons_labels.append(f"u consistency {joint.name}/{layout.bodies[spec.body_index]}")
            for vid in vec_ids[1:]:
                c_first.append(first_vec)
                c_other.append(vid)
                c_proj.append(proj)
                first_unit = vectors[first_vec].unit_index
                c_offset.append(
                    vec_alignment[first_vec].T
                    @ (offsets_body[vectors[vid].unit_index] - offsets_body[first_unit])
                )
                c_dims.append(dims)
                c_body.append(spec.body_index)
                c_label.append(len(cons_labels) - 1)
    order = np.argsort(np.asarray(c_body, dtype=np.int64), kind="stable")
    return _Consistency(
        first=[c_first[i] for i in order],
        other=[c_other[i] for i in order],
        proj=[c_proj[i] for i in order],
        offset=[c_offset[i] for i in order],
        dims=[c_dims[i] for i in order],
        body=[c_body[i] for i in order],
        label=[c_label[i] for i in order],
        labels=cons_labels,
    )


@dataclass
class _Rows:
    """Row bookkeeping: group names, each row's group and constant variance."""

    m: int
    names: list[str]
    row_group: IntArray
    row_var: FloatArray
    cons_start: int
    c_rows: list[IntArray]


def _rows(
    terms: _PointTerms,
    n_revolute: int,
    n_fixed: int,
    cons: _Consistency,
    revolute: list[JointDescription],
    fixed: list[JointDescription],
    sigma_placement_m: float,
    sigma_orientation_rad: float,
    sigma_velocity_floor_m_s: float,
) -> _Rows:
    """Rows in order: point positions, point velocities, orientations, consistency."""
    ngroups = len(terms.pos_const)
    n_or, n_fx = 2 * n_revolute, 3 * n_fixed
    m = 6 * ngroups + n_or + n_fx + cons.rows
    names: list[str] = []
    row_group = np.zeros(m, dtype=np.int64)
    row_var = np.zeros(m)
    for g in range(ngroups):
        names.append(terms.labels[g] + " position")
        row_group[3 * g : 3 * g + 3] = len(names) - 1
        row_var[3 * g : 3 * g + 3] = terms.sigmas[g] ** 2
    for g in range(ngroups):
        names.append(terms.labels[g] + " velocity")
        rows = slice(3 * ngroups + 3 * g, 3 * ngroups + 3 * g + 3)
        row_group[rows] = len(names) - 1
        row_var[rows] = sigma_velocity_floor_m_s**2
    base = 6 * ngroups
    for i, joint in enumerate(revolute):
        names.append(f"joint {joint.name} orientation")
        row_group[base + 2 * i : base + 2 * i + 2] = len(names) - 1
    row_var[base : base + n_or + n_fx] = sigma_orientation_rad**2
    base += n_or
    for i, joint in enumerate(fixed):
        names.append(f"joint {joint.name} orientation")
        row_group[base + 3 * i : base + 3 * i + 3] = len(names) - 1
    base += n_fx
    cons_start = base
    label_offset = len(names)
    names += cons.labels
    row = base
    c_rows: list[IntArray] = []
    for q, dims in enumerate(cons.dims):
        row_group[row : row + dims] = label_offset + cons.label[q]
        row_var[row : row + dims] = sigma_placement_m**2
        c_rows.append(np.arange(row, row + dims))
        row += dims
    return _Rows(m, names, row_group, row_var, cons_start, c_rows)


def _consistency_blocks(
    layout: StateLayout, cons: _Consistency, vec_alignment: FloatArray
) -> list[tuple[FloatArray, FloatArray]]:
    """Per pair, the constant H blocks (dims, 3) of its first and other vector's δξ."""
    blocks = []
    for q in range(len(cons.first)):
        proj = cons.proj[q][: cons.dims[q]]
        f_vec, o_vec = cons.first[q], cons.other[q]
        block_f = proj @ layout.u_basis[f_vec]
        block_o = -proj @ vec_alignment_rel(vec_alignment, f_vec, o_vec) @ layout.u_basis[o_vec]
        blocks.append((block_f, block_o))
    return blocks


def _jacobian_indices(
    layout: StateLayout,
    terms: _PointTerms,
    cons: _Consistency,
    rows: _Rows,
    revolute: list[JointDescription],
    fixed: list[JointDescription],
    vec_alignment: FloatArray,
) -> tuple[FloatArray, IntArray]:
    """The constant values of H and the flat indices of all its blocks, in value order.

    First the constant blocks (point terms' r and v, the consistency rows), then the
    varying ones: point terms (T, 5, 3, 3) θ_pos, θ_vel, bω_vel, u_pos, u_vel, then the
    revolute and the fixed orientation rows (child θ, parent θ).
    """
    n, m = layout.size, rows.m
    nb = len(layout.bodies)
    ngroups = len(terms.pos_const)
    diag = np.arange(3)
    pos_rows = 3 * terms.group[:, None] + diag[None, :]
    vel_rows = pos_rows + 3 * ngroups
    idx_const: list[IntArray] = []
    val_const: list[FloatArray] = []
    idx_const.append(_flat(pos_rows, layout.r[terms.unit], n, m).ravel())
    val_const.append(np.repeat(terms.sign, 3))
    idx_const.append(_flat(vel_rows, layout.v[terms.unit], n, m).ravel())
    val_const.append(np.repeat(terms.sign, 3))
    for q, (block_f, block_o) in enumerate(_consistency_blocks(layout, cons, vec_alignment)):
        q_rows = rows.c_rows[q][:, None]
        f_vec, o_vec = cons.first[q], cons.other[q]
        idx_const.append(_flat(q_rows, layout.u_index[f_vec][None, :], n, m).ravel())
        val_const.append(block_f.ravel())
        idx_const.append(_flat(q_rows, layout.u_index[o_vec][None, :], n, m).ravel())
        val_const.append(block_o.ravel())
    th_cols = layout.theta[terms.body]
    bg_cols_t = layout.bg[terms.body]
    var_idx = np.stack(
        (
            _flat(pos_rows[:, :, None], th_cols[:, None, :], n, m),
            _flat(vel_rows[:, :, None], th_cols[:, None, :], n, m),
            _flat(vel_rows[:, :, None], bg_cols_t[:, None, :], n, m),
            _flat(pos_rows[:, :, None], terms.ucols[:, None, :], n, m),
            _flat(vel_rows[:, :, None], terms.ucols[:, None, :], n, m),
        ),
        axis=1,
    )
    idx_var = [var_idx.ravel()]
    theta_ext = np.vstack((layout.theta, np.full((1, 3), n)))
    base = 6 * ngroups
    if revolute:
        o_child = np.asarray([j.child for j in revolute], dtype=np.int64)
        o_parent = np.asarray([nb if j.parent == GROUND else j.parent for j in revolute])
        o_rows = base + 2 * np.arange(len(revolute))[:, None] + np.arange(2)[None, :]
        child_cols = layout.theta[o_child]
        parent_cols = theta_ext[o_parent]
        idx_var.append(_flat(o_rows[:, :, None], child_cols[:, None, :], n, m).ravel())
        idx_var.append(_flat(o_rows[:, :, None], parent_cols[:, None, :], n, m).ravel())
    base += 2 * len(revolute)
    if fixed:
        f_child = np.asarray([j.child for j in fixed], dtype=np.int64)
        f_parent = np.asarray([nb if j.parent == GROUND else j.parent for j in fixed])
        f_rows = base + 3 * np.arange(len(fixed))[:, None] + diag[None, :]
        idx_var.append(_flat(f_rows[:, :, None], layout.theta[f_child][:, None, :], n, m).ravel())
        idx_var.append(_flat(f_rows[:, :, None], theta_ext[f_parent][:, None, :], n, m).ravel())
    values = np.concatenate(val_const) if val_const else np.zeros(0)
    return values, np.concatenate(idx_const + idx_var)


@dataclass
class _Adaptive:
    """Structure of the adaptive Q_u (paper §3.3) over the consistency rows."""

    bodies: tuple[int, ...]
    n: FloatArray
    indicator: FloatArray
    trnn: FloatArray
    cols: tuple[IntArray, ...]


def _adaptive_structure(
    layout: StateLayout, cons: _Consistency, vec_alignment: FloatArray
) -> _Adaptive:
    """Per body with consistency rows: N = H_u H_uᵀ, its rows, tr(N N), its δξ columns."""
    n = layout.size
    vectors = layout.vectors
    n_cons = cons.rows
    h_cons = np.zeros((n_cons, n + 1))
    r0 = 0
    for q, (block_f, block_o) in enumerate(_consistency_blocks(layout, cons, vec_alignment)):
        dims = cons.dims[q]
        f_vec, o_vec = cons.first[q], cons.other[q]
        h_cons[r0 : r0 + dims, layout.u_index[f_vec]] += block_f
        h_cons[r0 : r0 + dims, layout.u_index[o_vec]] += block_o
        r0 += dims
    h_cons = h_cons[:, :n]
    adapt_bodies = tuple(dict.fromkeys(cons.body))
    indicator = np.zeros((len(adapt_bodies), n_cons))
    adapt_n = np.zeros((n_cons, n_cons))
    trnn = np.zeros(len(adapt_bodies))
    cols_per: list[IntArray] = []
    row_body = np.concatenate(
        [np.full(d, b) for d, b in zip(cons.dims, cons.body, strict=True)] + [np.zeros(0)]
    )
    for i, b in enumerate(adapt_bodies):
        sel = np.nonzero(row_body == b)[0] if n_cons else np.zeros(0, dtype=np.int64)
        indicator[i, sel] = 1.0
        block = h_cons[sel] @ h_cons[sel].T
        adapt_n[np.ix_(sel, sel)] = block
        trnn[i] = float(np.sum(block * block))
        cols = np.unique(
            np.concatenate(
                [
                    layout.u_index[v][: vectors[v].estimated_dims]
                    for v in range(len(vectors))
                    if vectors[v].body_index == b
                ]
            )
        )
        cols_per.append(cols.astype(np.int64))
    return _Adaptive(adapt_bodies, adapt_n, indicator, trnn, tuple(cols_per))


def _consistency_map(
    cons: _Consistency, vec_alignment: FloatArray, nv: int
) -> tuple[FloatArray, FloatArray]:
    """The consistency residual as a linear map of the stacked vectors: ``C u − c``."""
    n_cons = cons.rows
    c_matrix = np.zeros((n_cons, 3 * nv))
    c_const = np.zeros(n_cons)
    r0 = 0
    for q in range(len(cons.first)):
        dims = cons.dims[q]
        proj = cons.proj[q][:dims]
        f_vec, o_vec = cons.first[q], cons.other[q]
        c_matrix[r0 : r0 + dims, 3 * f_vec : 3 * f_vec + 3] += proj
        c_matrix[r0 : r0 + dims, 3 * o_vec : 3 * o_vec + 3] -= proj @ vec_alignment_rel(
            vec_alignment, f_vec, o_vec
        )
        c_const[r0 : r0 + dims] = proj @ cons.offset[q]
        r0 += dims
    return c_matrix, c_const


def build_observations(
    layout: StateLayout,
    joints: list[JointDescription],
    offsets_body: FloatArray,
    vec_alignment: FloatArray,
    gyro_alignment: FloatArray,
    gyro_white_var: FloatArray,
    rate_hz: float,
    *,
    sigma_joint_m: float,
    sigma_placement_m: float,
    sigma_orientation_rad: float,
    sigma_velocity_floor_m_s: float,
) -> ObservationModel:
    """Precompute the observation structure.

    Parameters
    ----------
    layout
        Error-state layout.
    joints
        Joint descriptions in mechanism order.
    offsets_body
        Shape (nu, 3): ū_1n, each unit's position relative to its body's first unit in
        the body frame, m (zero for first units).
    vec_alignment
        Shape (nv, 3, 3): A_1m of each vector's unit.
    gyro_alignment
        Shape (nb, 3, 3): A_1g.
    gyro_white_var
        Shape (nb, 3): N_ω² per axis of each body's rate gyroscope, (rad/s)²/Hz.
    rate_hz
        Sampling rate (for the discrete gyro noise), Hz.
    sigma_joint_m, sigma_placement_m, sigma_orientation_rad, sigma_velocity_floor_m_s
        Row deviations (see the module docstring).
    """
    nb = len(layout.bodies)
    nv = len(layout.vectors)
    terms = _point_terms(
        layout, joints, offsets_body, vec_alignment, sigma_joint_m, sigma_placement_m
    )
    revolute = [j for j in joints if j.type == "revolute"]
    fixed = [j for j in joints if j.type == "fixed"]
    cons = _consistency_pairs(layout, joints, offsets_body, vec_alignment)
    rows = _rows(
        terms,
        len(revolute),
        len(fixed),
        cons,
        revolute,
        fixed,
        sigma_placement_m,
        sigma_orientation_rad,
        sigma_velocity_floor_m_s,
    )
    const_values, flat_index = _jacobian_indices(
        layout, terms, cons, rows, revolute, fixed, vec_alignment
    )
    adaptive = _adaptive_structure(layout, cons, vec_alignment)
    c_matrix, c_const = _consistency_map(cons, vec_alignment, nv)
    sign5 = terms.sign[:, None] * np.array([-1.0, -1.0, 1.0, 1.0, 1.0])[None, :]
    workspace = np.zeros((len(terms.unit), 5, 3, 3))
    workspace[:, 3] = terms.g
    valid = (
        np.concatenate([3 * q + np.arange(d) for q, d in enumerate(cons.dims)]).astype(np.int64)
        if cons.dims
        else np.zeros(0, dtype=np.int64)
    )
    axes = np.asarray([j.axis_parent for j in revolute]).reshape(-1, 3)
    const_c = np.asarray(terms.const_c).reshape(-1, 3)
    return ObservationModel(
        layout=layout,
        rows=rows.m,
        row_group=rows.row_group,
        group_names=tuple(rows.names),
        row_var=rows.row_var,
        gyro_var=(np.asarray(gyro_white_var) * rate_hz).ravel(),
        bg_cols=layout.bg.ravel(),
        consistency_rows=slice(rows.cons_start, rows.cons_start + cons.rows),
        adapt_bodies=adaptive.bodies,
        adapt_n=adaptive.n,
        adapt_indicator=adaptive.indicator,
        adapt_trnn=adaptive.trnn,
        adapt_cols=adaptive.cols,
        t_unit=terms.unit,
        t_body=terms.body,
        t_src=terms.src,
        t_g=terms.g,
        t_sign5=sign5[:, :, None, None],
        gyro_alignment=np.asarray(gyro_alignment, dtype=np.float64),
        gyro_alignment_t=np.asarray(gyro_alignment)[terms.body],
        m_sum=terms.m_sum,
        pos_const=np.asarray(terms.pos_const).reshape(-1, 3),
        const_c=const_c,
        vec_alignment=np.asarray(vec_alignment).reshape(-1, 3, 3),
        groups=len(terms.pos_const),
        o_child=np.asarray([j.child for j in revolute], dtype=np.int64),
        o_parent=np.asarray(
            [nb if j.parent == GROUND else j.parent for j in revolute], dtype=np.int64
        ),
        o_axis=axes,
        o_axis_skew=fast_skew(axes),
        o_perp=np.asarray([j.child_perp for j in revolute]).reshape(-1, 3, 2),
        f_child=np.asarray([j.child for j in fixed], dtype=np.int64),
        f_parent=np.asarray(
            [nb if j.parent == GROUND else j.parent for j in fixed], dtype=np.int64
        ),
        f_r0t=np.asarray([j.relative_rotation.T for j in fixed]).reshape(-1, 3, 3),
        c_first=np.asarray(cons.first, dtype=np.int64),
        c_other=np.asarray(cons.other, dtype=np.int64),
        c_proj=np.asarray(cons.proj).reshape(-1, 3, 3),
        c_proj_align=np.asarray(
            [
                cons.proj[q] @ vec_alignment_rel(vec_alignment, cons.first[q], cons.other[q])
                for q in range(len(cons.first))
            ]
        ).reshape(-1, 3, 3),
        c_offset=np.asarray(cons.offset).reshape(-1, 3),
        c_valid=valid,
        c_matrix=c_matrix,
        c_const=c_const,
        gyro_identity=bool(np.allclose(gyro_alignment, np.eye(3), rtol=0, atol=0)),
        vec_identity=bool(np.allclose(vec_alignment, np.eye(3), rtol=0, atol=0)),
        workspace=workspace,
        c_all=np.vstack((np.zeros((nv, 3)), const_c)),
        const_values=const_values,
        flat_index=flat_index,
    )


def vec_alignment_rel(vec_alignment: FloatArray, first: int, other: int) -> FloatArray:
    """A_mn between the units of two vectors of one body: A_1mᵀ A_1n, shape (3, 3)."""
    rel: FloatArray = vec_alignment[first].T @ vec_alignment[other]
    return rel


def inverse_right_jacobian(phi: FloatArray) -> FloatArray:
    """J_r⁻¹(phi) for phi of shape (B, 3), returns (B, 3, 3)."""
    th = np.linalg.norm(phi, axis=-1)
    k = fast_skew(phi)
    small = th < 1e-4
    safe = np.where(small, 1.0, th)
    coef = np.where(
        small,
        1.0 / 12.0 + th**2 / 720.0,
        1.0 / safe**2 - (1.0 + np.cos(safe)) / (2.0 * safe * np.sin(safe)),
    )
    out: FloatArray = np.eye(3) + 0.5 * k + coef[:, None, None] * (k @ k)
    return out


def evaluate(
    model: ObservationModel,
    state: NominalState,
    gyro: FloatArray,
    gyro_jacobian: FloatArray | None = None,
) -> tuple[FloatArray, FloatArray]:
    """Constraint values h(x) and the Jacobian H at the nominal state.

    Parameters
    ----------
    model
        Observation structure.
    state
        Nominal state.
    gyro
        Shape (nb, 3): measured rate of each body's rate gyroscope, its frame, rad/s.
    gyro_jacobian
        Shape (nb, 3): the rate used in the velocity rows' u-Jacobian ``A_b [ω]× A_1m B``;
        default ``gyro`` (the exact derivative). The filter passes a rate whose noise is
        independent of this sample's (the mean of the neighbouring samples), see below.

    Notes
    -----
    With the measured rate in both the residual and the u-Jacobian of a velocity row,
    the same gyro noise n enters ν (through ``A (n × u)``) and H_u (through ``[n]×``);
    their correlation biases the update of u by about ``−σ_ω² P_u`` per step: at rest,
    where u is not observable, it pulls u towards the joint (errors in variables). Using
    a rate with independent noise in H_u removes that correlation.

    Returns
    -------
    h, H
        Shape (m,) and (m, size).
    """
    n = model.layout.size
    m = model.rows
    att = state.att
    if model.gyro_identity:
        omega = gyro - state.bg
    else:
        omega = (model.gyro_alignment @ (gyro - state.bg)[:, :, None])[:, :, 0]
    w_body = fast_skew(omega)
    x = model.workspace
    c_all = model.c_all
    if model.vec_identity:
        c_all[: state.u.shape[0]] = state.u
    else:
        c_all[: state.u.shape[0]] = (model.vec_alignment @ state.u[:, :, None])[:, :, 0]
    c_t = c_all[model.t_src]
    a_t = att[model.t_body]
    w_t = w_body[model.t_body]
    cw = np.empty((c_t.shape[0], 3, 2))
    cw[:, :, 0] = c_t
    cw[:, :, 1:] = w_t @ c_t[:, :, None]
    wc = cw[:, :, 1]
    ac = a_t @ cw
    h_pos = model.m_sum @ (state.r[model.t_unit] + ac[:, :, 0]) + model.pos_const
    h_vel = model.m_sum @ (state.v[model.t_unit] + ac[:, :, 1])
    flat = x.reshape(x.shape[0], 5, 9)
    flat[:, 0, _SKEW_FLAT] = c_t[:, _SKEW_SRC] * _SKEW_SIGN
    flat[:, 1, _SKEW_FLAT] = wc[:, _SKEW_SRC] * _SKEW_SIGN
    if model.gyro_identity:
        x[:, 2] = x[:, 0]
    else:
        x[:, 2] = x[:, 0] @ model.gyro_alignment_t
    if gyro_jacobian is None:
        x[:, 4] = w_t @ model.t_g
    else:
        if model.gyro_identity:
            omega_j = gyro_jacobian - state.bg
        else:
            omega_j = (model.gyro_alignment @ (gyro_jacobian - state.bg)[:, :, None])[:, :, 0]
        x[:, 4] = fast_skew(omega_j)[model.t_body] @ model.t_g
    blocks = (a_t[:, None] @ x) * model.t_sign5
    parts_h = [h_pos.ravel(), h_vel.ravel()]
    parts_v = [model.const_values, blocks.ravel()]
    if model.o_child.size:
        att_ext = np.concatenate((att, _EYE3))
        a_c = att_ext[model.o_child]
        a_p = att_ext[model.o_parent]
        w = (a_p @ model.o_axis[:, :, None])[:, :, 0]
        ace = a_c @ model.o_perp
        parts_h.append((w[:, None, :] @ ace).ravel())
        acw = (np.swapaxes(a_c, 1, 2) @ w[:, :, None])[:, :, 0]
        h_c = fast_skew(acw) @ model.o_perp
        h_p = model.o_axis_skew @ (np.swapaxes(a_p, 1, 2) @ ace)
        parts_v.append(np.swapaxes(h_c, 1, 2).ravel() * -1.0)
        parts_v.append(np.swapaxes(h_p, 1, 2).ravel())
    if model.f_child.size:
        att_ext = np.concatenate((att, _EYE3))
        a_c = att_ext[model.f_child]
        a_p = att_ext[model.f_parent]
        rel = model.f_r0t @ np.swapaxes(a_p, 1, 2) @ a_c
        phi = matrix_to_rotvec(rel)
        jinv = inverse_right_jacobian(phi)
        parts_h.append(phi.ravel())
        parts_v.append(jinv.ravel())
        parts_v.append((-(jinv @ np.swapaxes(a_c, 1, 2) @ a_p)).ravel())
    if model.c_first.size:
        parts_h.append(model.c_matrix @ state.u.ravel() - model.c_const)
    h = np.concatenate(parts_h)
    hmat = np.bincount(model.flat_index, weights=np.concatenate(parts_v), minlength=m * n + 1)
    out: FloatArray = hmat[: m * n].reshape(m, n).astype(np.float64, copy=False)
    return h, out


_EYE3 = np.eye(3)[None]
_SKEW_FLAT = np.array([1, 2, 3, 5, 6, 7])
_SKEW_SRC = np.array([2, 1, 2, 0, 1, 0])
_SKEW_SIGN = np.array([-1.0, 1.0, 1.0, -1.0, -1.0, 1.0])
