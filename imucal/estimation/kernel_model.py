"""The packed model of the compiled filter loop: :class:`KernelModel`, :func:`pack_model`.

The process and observation models flattened into plain C-contiguous arrays and scalars
(numba cannot take the dataclasses); see :mod:`imucal.estimation.kernel`.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import numpy.typing as npt

from imucal.estimation.observations import ObservationModel
from imucal.estimation.process import NoiseIndex, ProcessModel

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]


class KernelModel(NamedTuple):
    """The process and observation models as plain arrays (see :func:`pack_model`).

    Sizes: nu units, nb bodies, nv joint vectors, n error states, m constraint rows,
    T point terms, ne non-zeros of E. Attributes not listed keep the meaning (and
    shape) of the :class:`~imucal.estimation.process.ProcessModel` or
    :class:`~imucal.estimation.observations.ObservationModel` field of that name.

    Attributes
    ----------
    nu, nb, nv, n, core, m, groups
        Sizes; ``core`` as in the state layout, ``groups`` the point-constraint groups.
    identity_alignment, isotropic_accel, gyro_identity, vec_identity
        The models' fast-path flags as 0/1.
    r_idx, v_idx, ba_idx, th_idx, bg_idx
        Error-state indices (shape (nu, 3) / (nb, 3)).
    e_row, e_col
        Shape (ne,): error-state row and column of each value of E, in the order
        :func:`process.step` returns them.
    noise_all
        Flat indices into P (n × n) of the process-noise terms (``NoiseIndex.all``).
    t_src
        Shape (T,): source of each term's lever arm: a vector index (< nv) or
        ``nv + i`` for ``const_c[i]``.
    t_sign5
        Shape (T, 5): signs of the five Jacobian blocks of each term.
    flat_index
        Flat indices into H (m × n) of the Jacobian values (m·n: dropped).
    cons_start, cons_end
        Row range of the u-consistency rows.
    adapt_cols, adapt_ptr
        Concatenated δξ columns of the adapted bodies and the start of each body's
        (shape (len(adapt_bodies) + 1,)).
    h_ptr, h_cols
        Sparsity pattern of H: row i may be non-zero in columns
        ``h_cols[h_ptr[i]:h_ptr[i + 1]]`` (increasing).
    row_group, n_row_groups
        Constraint group of each row (``ObservationModel.row_group``) and their number.
    u_basis, u_index, u_dims
        The layout's bases B (nv, 3, 3), δξ indices (nv, 3) and estimated dimensions.
    """

    nu: int
    nb: int
    nv: int
    n: int
    core: int
    m: int
    groups: int
    identity_alignment: int
    isotropic_accel: int
    gyro_identity: int
    vec_identity: int
    unit_body: IntArray
    r_idx: IntArray
    v_idx: IntArray
    ba_idx: IntArray
    th_idx: IntArray
    bg_idx: IntArray
    u_map: FloatArray
    gravity: FloatArray
    alignment: FloatArray
    gyro_alignment: FloatArray
    accel_white_var: FloatArray
    accel_beta: FloatArray
    accel_gm_var: FloatArray
    accel_rw_var: FloatArray
    gyro_white_var: FloatArray
    gyro_beta: FloatArray
    gyro_gm_var: FloatArray
    gyro_rw_var: FloatArray
    e_row: IntArray
    e_col: IntArray
    noise_all: IntArray
    t_unit: IntArray
    t_body: IntArray
    t_src: IntArray
    t_g: FloatArray
    t_sign5: FloatArray
    obs_gyro_alignment: FloatArray
    const_c: FloatArray
    vec_alignment: FloatArray
    m_sum: FloatArray
    pos_const: FloatArray
    const_values: FloatArray
    flat_index: IntArray
    o_child: IntArray
    o_parent: IntArray
    o_axis: FloatArray
    o_axis_skew: FloatArray
    o_perp: FloatArray
    f_child: IntArray
    f_parent: IntArray
    f_r0t: FloatArray
    c_matrix: FloatArray
    c_const: FloatArray
    row_var: FloatArray
    gyro_var: FloatArray
    bg_cols: IntArray
    cons_start: int
    cons_end: int
    adapt_n: FloatArray
    adapt_indicator: FloatArray
    adapt_trnn: FloatArray
    adapt_cols: IntArray
    adapt_ptr: IntArray
    h_ptr: IntArray
    h_cols: IntArray
    row_group: IntArray
    n_row_groups: int
    u_basis: FloatArray
    u_index: IntArray
    u_dims: IntArray


def _f(a: object, ndim: int) -> FloatArray:
    out = np.ascontiguousarray(np.asarray(a, dtype=np.float64))
    if out.ndim != ndim:
        raise ValueError(f"expected {ndim} dimensions, got shape {out.shape}")
    return out


def _i(a: object, ndim: int = 1) -> IntArray:
    out = np.ascontiguousarray(np.asarray(a, dtype=np.int64))
    if out.ndim != ndim:
        raise ValueError(f"expected {ndim} dimensions, got shape {out.shape}")
    return out


def pack_model(process: ProcessModel, noise: NoiseIndex, obs: ObservationModel) -> KernelModel:
    """Flatten the models into a :class:`KernelModel` (C-contiguous float64/int64 arrays).

    Every field has the same type whatever the mechanism (empty arrays where a model
    has no joints of a kind), so the kernel compiles once.
    """
    layout = process.layout
    nu, nb, nv = len(layout.units), len(layout.bodies), len(layout.vectors)
    n, m, core = layout.size, obs.rows, layout.core
    first = 3 * nu
    width = core - first
    e_index = np.asarray(process.e_index, dtype=np.int64)
    # H's sparsity pattern from the flat indices of its values (the dummy m·n dropped)
    flat = np.asarray(obs.flat_index, dtype=np.int64)
    flat = np.unique(flat[flat < m * n])
    rows, cols = flat // n, flat % n
    h_ptr = np.searchsorted(rows, np.arange(m + 1)).astype(np.int64)
    adapt_ptr = np.zeros(len(obs.adapt_cols) + 1, dtype=np.int64)
    for i, c in enumerate(obs.adapt_cols):
        adapt_ptr[i + 1] = adapt_ptr[i] + len(c)
    adapt_cols = (
        np.concatenate([np.asarray(c, dtype=np.int64) for c in obs.adapt_cols])
        if obs.adapt_cols
        else np.zeros(0, dtype=np.int64)
    )
    return KernelModel(
        nu=nu,
        nb=nb,
        nv=nv,
        n=n,
        core=core,
        m=m,
        groups=int(obs.groups),
        identity_alignment=int(process.identity_alignment),
        isotropic_accel=int(process.isotropic_accel),
        gyro_identity=int(obs.gyro_identity),
        vec_identity=int(obs.vec_identity),
        unit_body=_i(layout.unit_body),
        r_idx=_i(layout.r, 2),
        v_idx=_i(layout.v, 2),
        ba_idx=_i(layout.ba, 2),
        th_idx=_i(layout.theta, 2),
        bg_idx=_i(layout.bg, 2),
        u_map=_f(layout.u_map, 2),
        gravity=_f(process.gravity_m_s2, 1),
        alignment=_f(process.alignment, 3),
        gyro_alignment=_f(process.gyro_alignment, 3),
        accel_white_var=_f(process.accel_white_var, 2),
        accel_beta=_f(process.accel_beta, 2),
        accel_gm_var=_f(process.accel_gm_var, 2),
        accel_rw_var=_f(process.accel_rw_var, 2),
        gyro_white_var=_f(process.gyro_white_var, 2),
        gyro_beta=_f(process.gyro_beta, 2),
        gyro_gm_var=_f(process.gyro_gm_var, 2),
        gyro_rw_var=_f(process.gyro_rw_var, 2),
        e_row=_i(e_index // width),
        e_col=_i(e_index % width + first),
        noise_all=_i(noise.all),
        t_unit=_i(obs.t_unit),
        t_body=_i(obs.t_body),
        t_src=_i(obs.t_src),
        t_g=_f(obs.t_g, 3),
        t_sign5=_f(np.asarray(obs.t_sign5).reshape(-1, 5), 2),
        obs_gyro_alignment=_f(obs.gyro_alignment, 3),
        const_c=_f(obs.const_c, 2),
        vec_alignment=_f(obs.vec_alignment, 3),
        m_sum=_f(obs.m_sum, 2),
        pos_const=_f(obs.pos_const, 2),
        const_values=_f(obs.const_values, 1),
        flat_index=_i(obs.flat_index),
        o_child=_i(obs.o_child),
        o_parent=_i(obs.o_parent),
        o_axis=_f(obs.o_axis, 2),
        o_axis_skew=_f(np.asarray(obs.o_axis_skew).reshape(-1, 3, 3), 3),
        o_perp=_f(obs.o_perp, 3),
        f_child=_i(obs.f_child),
        f_parent=_i(obs.f_parent),
        f_r0t=_f(obs.f_r0t, 3),
        c_matrix=_f(np.asarray(obs.c_matrix).reshape(-1, 3 * nv), 2),
        c_const=_f(obs.c_const, 1),
        row_var=_f(obs.row_var, 1),
        gyro_var=_f(obs.gyro_var, 1),
        bg_cols=_i(obs.bg_cols),
        cons_start=int(obs.consistency_rows.start),
        cons_end=int(obs.consistency_rows.stop),
        adapt_n=_f(np.asarray(obs.adapt_n).reshape(-1, max(1, obs.adapt_n.shape[-1])), 2),
        adapt_indicator=_f(
            np.asarray(obs.adapt_indicator).reshape(len(obs.adapt_bodies), -1)
            if obs.adapt_bodies
            else np.zeros((0, 0)),
            2,
        ),
        adapt_trnn=_f(obs.adapt_trnn, 1),
        adapt_cols=adapt_cols,
        adapt_ptr=adapt_ptr,
        h_ptr=h_ptr,
        h_cols=_i(cols),
        row_group=_i(obs.row_group),
        n_row_groups=len(obs.group_names),
        u_basis=_f(np.asarray(layout.u_basis).reshape(-1, 3, 3), 3),
        u_index=_i(np.asarray(layout.u_index).reshape(-1, 3), 2),
        u_dims=_i(np.asarray([spec.estimated_dims for spec in layout.vectors], dtype=np.int64)),
    )
