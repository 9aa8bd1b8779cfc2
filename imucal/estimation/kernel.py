"""The filter loop compiled with numba: update, record, prediction, divergence check.

:func:`run_steps` runs a chunk of steps of :func:`imucal.estimation.run.run_filter`
entirely in compiled code. It evaluates the same equations, in the same order, as the
numpy reference implementation (:func:`observations.evaluate`, :func:`ekf.update`,
:func:`process.step`, :func:`process.propagate_covariance`, :func:`state.inject`), from
the same precomputed index arrays, flattened by :func:`pack_model` into a
:class:`KernelModel` of plain arrays and scalars (numba cannot take the dataclasses).
Results agree with the reference to round-off; they are not bit-identical to it (the
summation order of some products differs) but are deterministic.

Where the reference multiplies dense matrices, the kernel exploits their structure:

- H has a few non-zeros per row (their columns, ``h_ptr``/``h_cols``, are fixed by the
  model), so ``U = H P`` and ``S = U Hᵀ`` are sparse sums over those columns;
- E = F − I is a list of (row, column) entries (``e_row``/``e_col``), so ``E P`` and
  ``(F P) Eᵀ`` cost a few hundred row operations;
- with S = L Lᵀ, Kᵀ = S⁻¹ U is W = L⁻¹ U (forward substitution) then Kᵀ = L⁻ᵀ W (back
  substitution), and S Kᵀ = L W; S⁻¹ ν goes through its own two vector substitutions;
- the expanded Joseph form ``P − K U − (K U)ᵀ + K S Kᵀ``, symmetrised as in the
  reference, is evaluated as ``sym(P + K (S Kᵀ − 2 U))``: the same expression after the
  symmetrisation, for any K, with one n × m × n product (BLAS, through numpy.dot)
  instead of two;
- the work arrays of the update and the prediction are allocated once per
  :func:`run_steps` call (:class:`UpdateWork`, :class:`PredictWork`), not per step.

The module imports numba at import time; :mod:`run` imports it lazily, inside the filter
loop, so that ``import imucal`` does not load numba. Compiled code is cached on disk
(``cache=True``): the first run on a machine compiles (tens of seconds), later runs load
the cache.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba
import numpy as np
import numpy.typing as npt

from imucal.estimation.observations import ObservationModel
from imucal.estimation.process import NoiseIndex, ProcessModel

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

#: Failure kinds written to ``status[1]`` by :func:`run_steps`.
FAILED_NOT_FINITE = 1
FAILED_WINDOWED_NIS = 2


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


# ---------------------------------------------------------------------------- 3 × 3 helpers


@numba.njit(cache=True)
def _matvec(a: FloatArray, x: FloatArray, out: FloatArray) -> None:
    """out = a @ x for a (3, 3), x (3,)."""
    for i in range(3):
        out[i] = a[i, 0] * x[0] + a[i, 1] * x[1] + a[i, 2] * x[2]


@numba.njit(cache=True)
def _matmul3(a: FloatArray, b: FloatArray, out: FloatArray) -> None:
    """out = a @ b for (3, 3) matrices (out must not alias a or b)."""
    for i in range(3):
        for j in range(3):
            out[i, j] = a[i, 0] * b[0, j] + a[i, 1] * b[1, j] + a[i, 2] * b[2, j]


@numba.njit(cache=True)
def _skew(x: FloatArray, out: FloatArray) -> None:
    """out = [x]× (3, 3)."""
    out[0, 0] = 0.0
    out[0, 1] = -x[2]
    out[0, 2] = x[1]
    out[1, 0] = x[2]
    out[1, 1] = 0.0
    out[1, 2] = -x[0]
    out[2, 0] = -x[1]
    out[2, 1] = x[0]
    out[2, 2] = 0.0


@numba.njit(cache=True)
def _sinc(x: float) -> float:
    """numpy.sinc: sin(π x) / (π x)."""
    y = math.pi * (1.0e-20 if x == 0.0 else x)
    return math.sin(y) / y


@numba.njit(cache=True)
def _matrix_to_quat(a: FloatArray, q: FloatArray) -> None:
    """Unit quaternion (w ≥ 0) of a rotation matrix (Shepperd), as rotations.matrix_to_quat."""
    trace = a[0, 0] + a[1, 1] + a[2, 2]
    choice = 0
    best = trace
    for c in range(3):
        if a[c, c] > best:
            best = a[c, c]
            choice = c + 1
    if choice == 0:
        s = 2.0 * math.sqrt(1.0 + trace)
        q[0] = 0.25 * s
        q[1] = (a[2, 1] - a[1, 2]) / s
        q[2] = (a[0, 2] - a[2, 0]) / s
        q[3] = (a[1, 0] - a[0, 1]) / s
    elif choice == 1:
        s = 2.0 * math.sqrt(1.0 + a[0, 0] - a[1, 1] - a[2, 2])
        q[0] = (a[2, 1] - a[1, 2]) / s
        q[1] = 0.25 * s
        q[2] = (a[0, 1] + a[1, 0]) / s
        q[3] = (a[0, 2] + a[2, 0]) / s
    elif choice == 2:
        s = 2.0 * math.sqrt(1.0 + a[1, 1] - a[0, 0] - a[2, 2])
        q[0] = (a[0, 2] - a[2, 0]) / s
        q[1] = (a[0, 1] + a[1, 0]) / s
        q[2] = 0.25 * s
        q[3] = (a[1, 2] + a[2, 1]) / s
    else:
        s = 2.0 * math.sqrt(1.0 + a[2, 2] - a[0, 0] - a[1, 1])
        q[0] = (a[1, 0] - a[0, 1]) / s
        q[1] = (a[0, 2] + a[2, 0]) / s
        q[2] = (a[1, 2] + a[2, 1]) / s
        q[3] = 0.25 * s
    norm = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    sign = -1.0 if q[0] / norm < 0.0 else 1.0
    for i in range(4):
        q[i] = q[i] / norm * sign


@numba.njit(cache=True)
def _quat_to_matrix(q: FloatArray, out: FloatArray) -> None:
    """Rotation matrix of a unit quaternion, as rotations.quat_to_matrix."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    out[0, 0] = 1.0 - 2.0 * (y * y + z * z)
    out[0, 1] = 2.0 * (x * y - w * z)
    out[0, 2] = 2.0 * (x * z + w * y)
    out[1, 0] = 2.0 * (x * y + w * z)
    out[1, 1] = 1.0 - 2.0 * (x * x + z * z)
    out[1, 2] = 2.0 * (y * z - w * x)
    out[2, 0] = 2.0 * (x * z - w * y)
    out[2, 1] = 2.0 * (y * z + w * x)
    out[2, 2] = 1.0 - 2.0 * (x * x + y * y)


@numba.njit(cache=True)
def _matrix_to_rotvec(a: FloatArray, out: FloatArray) -> None:
    """Rotation vector of a rotation matrix: quat_log(matrix_to_quat(a))."""
    q = np.empty(4)
    _matrix_to_quat(a, q)
    w = q[0]
    sign = -1.0 if w < 0.0 else 1.0
    w = w * sign
    vx, vy, vz = q[1] * sign, q[2] * sign, q[3] * sign
    s = math.sqrt(vx * vx + vy * vy + vz * vz)
    angle = 2.0 * math.atan2(s, w)
    factor = 2.0 / (1.0 if w == 0.0 else w) if s < 1e-8 else angle / s
    out[0] = vx * factor
    out[1] = vy * factor
    out[2] = vz * factor


@numba.njit(cache=True)
def _rodrigues(phi: FloatArray, rot: FloatArray, jr: FloatArray) -> None:
    """exp([φ]×) and J_r(φ) for φ of shape (B, 3), as process.rodrigues (batch branch)."""
    count = phi.shape[0]
    th2 = np.empty(count)
    th2max = 0.0
    for i in range(count):
        th2[i] = phi[i, 0] * phi[i, 0] + phi[i, 1] * phi[i, 1] + phi[i, 2] * phi[i, 2]
        th2max = max(th2max, th2[i])
    k = np.empty((3, 3))
    k2 = np.empty((3, 3))
    for i in range(count):
        t2 = th2[i]
        if th2max < 0.04:
            a = 1.0 - t2 / 6.0 * (1.0 - t2 / 20.0 * (1.0 - t2 / 42.0 * (1.0 - t2 / 72.0)))
            b = 0.5 - t2 / 24.0 * (1.0 - t2 / 30.0 * (1.0 - t2 / 56.0 * (1.0 - t2 / 90.0)))
            c = 1.0 / 6.0 - t2 / 120.0 * (1.0 - t2 / 42.0 * (1.0 - t2 / 72.0 * (1.0 - t2 / 110.0)))
        else:
            th = math.sqrt(t2)
            if th < 1e-4:
                a = 1.0 - t2 / 6.0
                b = 0.5 - t2 / 24.0
                c = 1.0 / 6.0 - t2 / 120.0
            else:
                a = math.sin(th) / th
                b = (1.0 - math.cos(th)) / (th * th)
                c = (1.0 - a) / (th * th)
        _skew(phi[i], k)
        _matmul3(k, k, k2)
        for r in range(3):
            for s in range(3):
                eye = 1.0 if r == s else 0.0
                rot[i, r, s] = eye + a * k[r, s] + b * k2[r, s]
                jr[i, r, s] = eye - b * k[r, s] + c * k2[r, s]


@numba.njit(cache=True)
def _exp_so3(phi: FloatArray, out: FloatArray) -> None:
    """exp([φ]×) for φ (B, 3), as state.exp_so3 (batch branch)."""
    count = phi.shape[0]
    th2 = np.empty(count)
    th2max = 0.0
    for i in range(count):
        th2[i] = phi[i, 0] * phi[i, 0] + phi[i, 1] * phi[i, 1] + phi[i, 2] * phi[i, 2]
        th2max = max(th2max, th2[i])
    k = np.empty((3, 3))
    k2 = np.empty((3, 3))
    for i in range(count):
        t2 = th2[i]
        if th2max < 1e-4:
            a = 1.0 - t2 / 6.0 * (1.0 - t2 / 20.0)
            b = 0.5 - t2 / 24.0 * (1.0 - t2 / 30.0)
        else:
            th = math.sqrt(t2)
            a = _sinc(th / math.pi)
            half = _sinc(th / (2.0 * math.pi))
            b = 0.5 * half * half
        _skew(phi[i], k)
        _matmul3(k, k, k2)
        for r in range(3):
            for s in range(3):
                out[i, r, s] = (1.0 if r == s else 0.0) + a * k[r, s] + b * k2[r, s]


# ------------------------------------------------------------------------- observations


@numba.njit(cache=True)
def evaluate_into(
    km: KernelModel,
    r: FloatArray,
    v: FloatArray,
    att: FloatArray,
    bg: FloatArray,
    u: FloatArray,
    gyro: FloatArray,
    gyro_jac: FloatArray,
    h: FloatArray,
    hmat: FloatArray,
    vals: FloatArray,
) -> None:
    """h(x) (m,) and H (m, n) into ``h`` and ``hmat``, as observations.evaluate.

    ``vals`` is a work array of the length of ``km.flat_index``.
    """
    nb, nv, n, m = km.nb, km.nv, km.n, km.m
    omega = np.empty((nb, 3))
    omega_j = np.empty((nb, 3))
    d = np.empty(3)
    dj = np.empty(3)
    for b in range(nb):
        for i in range(3):
            d[i] = gyro[b, i] - bg[b, i]
            dj[i] = gyro_jac[b, i] - bg[b, i]
        if km.gyro_identity:
            omega[b] = d
            omega_j[b] = dj
        else:
            _matvec(km.obs_gyro_alignment[b], d, omega[b])
            _matvec(km.obs_gyro_alignment[b], dj, omega_j[b])
    nterms = km.t_src.shape[0]
    groups = km.groups
    xpos = np.empty((nterms, 3))
    xvel = np.empty((nterms, 3))
    c = np.empty(3)
    wc = np.empty(3)
    tmp = np.empty(3)
    w_mat = np.empty((3, 3))
    x = np.empty((5, 3, 3))
    blk = np.empty((3, 3))
    nconst = km.const_values.shape[0]
    vals[:nconst] = km.const_values
    for t in range(nterms):
        src = km.t_src[t]
        if src < nv:
            if km.vec_identity:
                c[:] = u[src]
            else:
                _matvec(km.vec_alignment[src], u[src], c)
        else:
            c[:] = km.const_c[src - nv]
        b = km.t_body[t]
        a = att[b]
        _skew(omega[b], w_mat)
        _matvec(w_mat, c, wc)
        _matvec(a, c, tmp)
        unit = km.t_unit[t]
        for i in range(3):
            xpos[t, i] = r[unit, i] + tmp[i]
        _matvec(a, wc, tmp)
        for i in range(3):
            xvel[t, i] = v[unit, i] + tmp[i]
        # the five blocks θ_pos, θ_vel, bω_vel, u_pos, u_vel before A_b and the sign
        _skew(c, x[0])
        _skew(wc, x[1])
        if km.gyro_identity:
            x[2] = x[0]
        else:
            _matmul3(x[0], km.obs_gyro_alignment[b], x[2])
        x[3] = km.t_g[t]
        _skew(omega_j[b], w_mat)
        _matmul3(w_mat, km.t_g[t], x[4])
        base = nconst + 45 * t
        for j in range(5):
            _matmul3(a, x[j], blk)
            sign = km.t_sign5[t, j]
            for p in range(3):
                for q in range(3):
                    vals[base + 9 * j + 3 * p + q] = blk[p, q] * sign
    for g in range(groups):
        for i in range(3):
            hp = 0.0
            hv = 0.0
            for t in range(nterms):
                hp += km.m_sum[g, t] * xpos[t, i]
                hv += km.m_sum[g, t] * xvel[t, i]
            h[3 * g + i] = hp + km.pos_const[g, i]
            h[3 * groups + 3 * g + i] = hv
    row = 6 * groups
    pos = nconst + 45 * nterms
    a_c = np.empty((3, 3))
    a_p = np.empty((3, 3))
    eye = np.eye(3)
    n_or = km.o_child.shape[0]
    w = np.empty(3)
    ace = np.empty((3, 2))
    acw = np.empty(3)
    skw = np.empty((3, 3))
    apt_ace = np.empty((3, 2))
    for i in range(n_or):
        a_c[:, :] = att[km.o_child[i]]
        if km.o_parent[i] == nb:
            a_p[:, :] = eye
        else:
            a_p[:, :] = att[km.o_parent[i]]
        _matvec(a_p, km.o_axis[i], w)
        for p in range(3):
            for e in range(2):
                ace[p, e] = (
                    a_c[p, 0] * km.o_perp[i, 0, e]
                    + a_c[p, 1] * km.o_perp[i, 1, e]
                    + a_c[p, 2] * km.o_perp[i, 2, e]
                )
        for e in range(2):
            h[row + 2 * i + e] = w[0] * ace[0, e] + w[1] * ace[1, e] + w[2] * ace[2, e]
        for p in range(3):
            acw[p] = a_c[0, p] * w[0] + a_c[1, p] * w[1] + a_c[2, p] * w[2]
        _skew(acw, skw)
        # -h_cᵀ with h_c = [A_cᵀ w]× e (rows e, columns of δθ_c)
        for e in range(2):
            for p in range(3):
                hc = (
                    skw[p, 0] * km.o_perp[i, 0, e]
                    + skw[p, 1] * km.o_perp[i, 1, e]
                    + skw[p, 2] * km.o_perp[i, 2, e]
                )
                vals[pos + 6 * i + 3 * e + p] = hc * -1.0
        for p in range(3):
            for e in range(2):
                apt_ace[p, e] = (
                    a_p[0, p] * ace[0, e] + a_p[1, p] * ace[1, e] + a_p[2, p] * ace[2, e]
                )
        # h_pᵀ with h_p = [ā_p]× A_pᵀ A_c e
        for e in range(2):
            for p in range(3):
                vals[pos + 6 * n_or + 6 * i + 3 * e + p] = (
                    km.o_axis_skew[i, p, 0] * apt_ace[0, e]
                    + km.o_axis_skew[i, p, 1] * apt_ace[1, e]
                    + km.o_axis_skew[i, p, 2] * apt_ace[2, e]
                )
    row += 2 * n_or
    pos += 12 * n_or
    n_fx = km.f_child.shape[0]
    rel = np.empty((3, 3))
    tmp33 = np.empty((3, 3))
    phi = np.empty(3)
    jinv = np.empty((3, 3))
    k = np.empty((3, 3))
    k2 = np.empty((3, 3))
    for i in range(n_fx):
        a_c[:, :] = att[km.f_child[i]]
        if km.f_parent[i] == nb:
            a_p[:, :] = eye
        else:
            a_p[:, :] = att[km.f_parent[i]]
        # rel = R0ᵀ A_pᵀ A_c
        _matmul3(km.f_r0t[i], a_p.T.copy(), tmp33)
        _matmul3(tmp33, a_c, rel)
        _matrix_to_rotvec(rel, phi)
        th = math.sqrt(phi[0] * phi[0] + phi[1] * phi[1] + phi[2] * phi[2])
        if th < 1e-4:
            coef = 1.0 / 12.0 + th**2 / 720.0
        else:
            coef = 1.0 / th**2 - (1.0 + math.cos(th)) / (2.0 * th * math.sin(th))
        _skew(phi, k)
        _matmul3(k, k, k2)
        for p in range(3):
            for q in range(3):
                jinv[p, q] = (1.0 if p == q else 0.0) + 0.5 * k[p, q] + coef * k2[p, q]
        for p in range(3):
            h[row + 3 * i + p] = phi[p]
        # −J⁻¹ A_cᵀ A_p
        _matmul3(jinv, a_c.T.copy(), tmp33)
        _matmul3(tmp33, a_p, rel)
        for p in range(3):
            for q in range(3):
                vals[pos + 9 * i + 3 * p + q] = jinv[p, q]
                vals[pos + 9 * n_fx + 9 * i + 3 * p + q] = -rel[p, q]
    row += 3 * n_fx
    n_cons = km.c_const.shape[0]
    for i in range(n_cons):
        acc = 0.0
        for j in range(nv):
            for q in range(3):
                acc += km.c_matrix[i, 3 * j + q] * u[j, q]
        h[row + i] = acc - km.c_const[i]
    # assemble H as numpy.bincount does: values added in index order
    flat_h = hmat.reshape(m * n)
    flat_h[:] = 0.0
    dummy = m * n
    for p in range(km.flat_index.shape[0]):
        idx = km.flat_index[p]
        if idx != dummy:
            flat_h[idx] += vals[p]


# --------------------------------------------------------------------------------- update


@numba.njit(cache=True)
def _inject(
    km: KernelModel,
    r: FloatArray,
    v: FloatArray,
    ba: FloatArray,
    att: FloatArray,
    bg: FloatArray,
    u: FloatArray,
    dx: FloatArray,
) -> None:
    """state.inject: add the correction dx (n,) to the nominal state, in place."""
    nu, nb = km.nu, km.nb
    for i in range(nu):
        for q in range(3):
            r[i, q] += dx[km.r_idx[i, q]]
            v[i, q] += dx[km.v_idx[i, q]]
            ba[i, q] += dx[km.ba_idx[i, q]]
    theta = np.empty((nb, 3))
    for b in range(nb):
        for q in range(3):
            bg[b, q] += dx[km.bg_idx[b, q]]
            theta[b, q] = dx[km.th_idx[b, q]]
    rot = np.empty((nb, 3, 3))
    _exp_so3(theta, rot)
    new = np.empty((3, 3))
    for b in range(nb):
        _matmul3(att[b], rot[b], new)
        att[b] = new
    core = km.core
    extra = km.n - core
    if extra > 0:
        for j in range(km.nv):
            for q in range(3):
                acc = 0.0
                for c in range(extra):
                    acc += km.u_map[3 * j + q, c] * dx[core + c]
                u[j, q] += acc


@numba.njit(cache=True)
def _forward_solve(chol: FloatArray, rhs: FloatArray, acc: FloatArray) -> None:
    """rhs ← L⁻¹ rhs (L lower triangular): forward substitution.

    Row by row into the accumulator ``acc`` (a separate array, so that the compiler
    vectorises the inner loop over the contiguous row without aliasing checks).

    Parameters
    ----------
    chol
        Shape (m, m), L (upper triangle ignored).
    rhs
        Shape (m, q), C-contiguous right-hand sides, overwritten with the solution.
    acc
        Shape (q,), work array.
    """
    m = chol.shape[0]
    width = rhs.shape[1]
    for i in range(m):
        for j in range(width):
            acc[j] = rhs[i, j]
        for k in range(i):
            f = chol[i, k]
            for j in range(width):
                acc[j] -= f * rhs[k, j]
        d = chol[i, i]
        for j in range(width):
            rhs[i, j] = acc[j] / d


@numba.njit(cache=True)
def _back_solve(chol: FloatArray, rhs: FloatArray, acc: FloatArray) -> None:
    """rhs ← L⁻ᵀ rhs (L lower triangular): back substitution, as :func:`_forward_solve`."""
    m = chol.shape[0]
    width = rhs.shape[1]
    for i in range(m - 1, -1, -1):
        for j in range(width):
            acc[j] = rhs[i, j]
        for k in range(i + 1, m):
            f = chol[k, i]
            for j in range(width):
                acc[j] -= f * rhs[k, j]
        d = chol[i, i]
        for j in range(width):
            rhs[i, j] = acc[j] / d


class UpdateWork(NamedTuple):
    """Work arrays of one update (:func:`update_work`), reused from step to step.

    Shapes: ``h``, ``solved`` (m,); ``hmat``, ``umat``, ``kt``, ``vmat`` (m, n);
    ``vals`` (len(flat_index),); ``ut`` (n, m); ``st``, ``rmat``, ``chol`` (m, m);
    ``hbg_t`` (len(bg_cols), m); ``dx``, ``acc`` (n,); ``x`` (n, n). The upper triangle of
    ``chol`` stays zero (the Cholesky factorisation writes only the lower one).
    """

    h: FloatArray
    hmat: FloatArray
    vals: FloatArray
    umat: FloatArray
    ut: FloatArray
    st: FloatArray
    hbg_t: FloatArray
    rmat: FloatArray
    chol: FloatArray
    kt: FloatArray
    solved: FloatArray
    vmat: FloatArray
    dx: FloatArray
    acc: FloatArray
    x: FloatArray


@numba.njit(cache=True)
def update_work(km: KernelModel) -> UpdateWork:
    """Allocate the work arrays of :func:`update_into` for the model's sizes."""
    n, m = km.n, km.m
    return UpdateWork(
        np.zeros(m),
        np.zeros((m, n)),
        np.zeros(km.flat_index.shape[0]),
        np.zeros((m, n)),
        np.zeros((n, m)),
        np.zeros((m, m)),
        np.zeros((km.bg_cols.shape[0], m)),
        np.zeros((m, m)),
        np.zeros((m, m)),
        np.zeros((m, n)),
        np.zeros(m),
        np.zeros((m, n)),
        np.zeros(n),
        np.zeros(n),
        np.zeros((n, n)),
    )


@numba.njit(cache=True)
def update_into(
    km: KernelModel,
    r: FloatArray,
    v: FloatArray,
    ba: FloatArray,
    att: FloatArray,
    bg: FloatArray,
    u: FloatArray,
    p: FloatArray,
    gyro: FloatArray,
    gyro_jac: FloatArray,
    adaptive: int,
    p_new: FloatArray,
    innovation: FloatArray,
    s: FloatArray,
    mu: FloatArray,
    work: UpdateWork,
    noise_scale: FloatArray,
    noise_match: FloatArray,
    noise_settings: FloatArray,
    noise_cap: FloatArray,
) -> float:
    """ekf.update: apply all constraints (state corrected in place), return the NIS.

    Parameters
    ----------
    km
        Packed model.
    r, v, ba, att, bg, u
        Nominal state; corrected in place when the update succeeds.
    p
        Shape (n, n), prior covariance (not modified).
    gyro, gyro_jac
        Shape (nb, 3), the step's rates and those for the u-Jacobian, rad/s.
    adaptive
        Adapt Q_u (1) or not (0).
    p_new
        Shape (n, n), out: the posterior covariance (the prior plus the adapted Q_u when
        S is not positive definite).
    innovation, s
        Shape (m,) and (m, m), out: ν and S (including the adapted Q_u).
    mu
        Shape (len(adapt_bodies),), out: the adapted factors.
    work
        Work arrays from :func:`update_work` (reused from step to step); on return
        ``work.rmat`` holds the unscaled R.
    noise_scale, noise_match, noise_settings, noise_cap
        Covariance matching of R (:func:`adapt_noise_scale`, applied first when
        ``noise_settings[0] > 0``): the variance ε_i added to R's diagonal ((m,), in and
        out), the running state ((5, m), in and out), ``[α, α_fast, thresholds]`` and
        the largest ε per row (m,).

    Returns
    -------
    The NIS νᵀ S⁻¹ ν, ``nan`` when S is not positive definite (state not corrected).
    """
    n, m = km.n, km.m
    h = work.h
    hmat = work.hmat
    evaluate_into(km, r, v, att, bg, u, gyro, gyro_jac, h, hmat, work.vals)
    for i in range(m):
        innovation[i] = -h[i]
    hp = km.h_ptr
    hc = km.h_cols
    # U = H P over the non-zeros of each row of H
    umat = work.umat
    for i in range(m):
        for j in range(n):
            umat[i, j] = 0.0
        for e in range(hp[i], hp[i + 1]):
            col = hc[e]
            a = hmat[i, col]
            for j in range(n):
                umat[i, j] += a * p[col, j]
    # S = U Hᵀ + R, R = diag(row_var) + H_bω Σ_ω H_bωᵀ; (U Hᵀ)ᵀ row by row from the
    # non-zeros of H and the rows of Uᵀ (contiguous)
    ut = work.ut
    for i in range(m):
        for j in range(n):
            ut[j, i] = umat[i, j]
    st = work.st
    for j in range(m):
        for i in range(m):
            st[j, i] = 0.0
        for e in range(hp[j], hp[j + 1]):
            col = hc[e]
            f = hmat[j, col]
            for i in range(m):
                st[j, i] += f * ut[col, i]
    nbg = km.bg_cols.shape[0]
    hbg_t = work.hbg_t
    for q in range(nbg):
        for i in range(m):
            hbg_t[q, i] = hmat[i, km.bg_cols[q]]
    rmat = work.rmat
    for i in range(m):
        for j in range(m):
            rmat[i, j] = 0.0
    for i in range(m):
        for q in range(nbg):
            # only the rows that involve a gyro bias (the velocity rows) contribute
            f = hbg_t[q, i] * km.gyro_var[q]
            if f != 0.0:
                for j in range(m):
                    rmat[i, j] += f * hbg_t[q, j]
        rmat[i, i] += km.row_var[i]
    if noise_settings[0] > 0.0:
        # work.h and work.solved are free here: diag(H P Hᵀ) and diag(R)
        for i in range(m):
            work.h[i] = st[i, i]
            work.solved[i] = rmat[i, i]
        adapt_noise_scale(
            km, innovation, work.h, work.solved, noise_scale, noise_match, noise_settings, noise_cap
        )
    for i in range(m):
        for j in range(m):
            s[i, j] = st[j, i] + rmat[i, j]
        s[i, i] += noise_scale[i]
    p_new[:, :] = p
    na = km.adapt_trnn.shape[0]
    mu[:] = 0.0
    if adaptive and na > 0:
        c0, c1 = km.cons_start, km.cons_end
        nc = c1 - c0
        quad_terms = np.empty(nc)
        lin_terms = np.empty(nc)
        for i in range(nc):
            an = 0.0
            sn = 0.0
            for j in range(nc):
                an += km.adapt_n[i, j] * innovation[c0 + j]
                sn += s[c0 + i, c0 + j] * km.adapt_n[i, j]
            quad_terms[i] = innovation[c0 + i] * an
            lin_terms[i] = sn
        any_positive = False
        for b in range(na):
            quad = 0.0
            lin = 0.0
            for i in range(nc):
                quad += km.adapt_indicator[b, i] * quad_terms[i]
                lin += km.adapt_indicator[b, i] * lin_terms[i]
            val = (quad - lin) / km.adapt_trnn[b]
            # numpy.maximum propagates nan
            mu[b] = val if (val != val or val > 0.0) else 0.0
            if mu[b] > 0.0:
                any_positive = True
        if any_positive:
            for b in range(na):
                if mu[b] <= 0.0:
                    continue
                f = mu[b]
                for e in range(km.adapt_ptr[b], km.adapt_ptr[b + 1]):
                    col = km.adapt_cols[e]
                    p_new[col, col] += f
                    for i in range(m):
                        umat[i, col] += f * hmat[i, col]
                for i in range(m):
                    for j in range(m):
                        acc = 0.0
                        for e in range(km.adapt_ptr[b], km.adapt_ptr[b + 1]):
                            col = km.adapt_cols[e]
                            acc += hmat[i, col] * hmat[j, col]
                        s[i, j] += f * acc
    # Cholesky S = L Lᵀ (the upper triangle of chol is never read)
    chol = work.chol
    for j in range(m):
        for i in range(j, m):
            acc = s[i, j]
            for k in range(j):
                acc -= chol[i, k] * chol[j, k]
            if i == j:
                if not acc > 0.0:
                    return math.nan
                chol[j, j] = math.sqrt(acc)
            else:
                chol[i, j] = acc / chol[j, j]
    # S⁻¹ ν (NIS and correction): one vector through both substitutions
    solved = work.solved
    for i in range(m):
        acc = innovation[i]
        for k in range(i):
            acc -= chol[i, k] * solved[k]
        solved[i] = acc / chol[i, i]
    for i in range(m - 1, -1, -1):
        acc = solved[i]
        for k in range(i + 1, m):
            acc -= chol[k, i] * solved[k]
        solved[i] = acc / chol[i, i]
    nis = 0.0
    for i in range(m):
        nis += innovation[i] * solved[i]
    dx = work.dx
    dx[:] = 0.0
    for i in range(m):
        f = solved[i]
        for j in range(n):
            dx[j] += umat[i, j] * f
    _inject(km, r, v, ba, att, bg, u, dx)
    # Kᵀ = S⁻¹ U = L⁻ᵀ W with W = L⁻¹ U; then S Kᵀ = L Lᵀ Kᵀ = L W, with vmat = S Kᵀ − 2 U.
    # L W through BLAS (numpy.dot; the upper triangle of chol is zero): several times
    # faster per multiplication than loops at these sizes, so the dense product beats a
    # triangular loop of half the multiplications.
    kt = work.kt
    kt[:, :] = umat
    _forward_solve(chol, kt, work.acc)
    vmat = work.vmat
    np.dot(chol, kt, vmat)
    for i in range(m):
        for j in range(n):
            vmat[i, j] -= 2.0 * umat[i, j]
    _back_solve(chol, kt, work.acc)
    # expanded Joseph form P − K U − (K U)ᵀ + K S Kᵀ with K = ktᵀ, symmetrised. After the
    # symmetrisation it equals P + sym(K (S Kᵀ − 2 U)) for any K (the two terms in K U
    # combine), which takes one n × m × n product (BLAS, through numpy.dot) instead of two.
    x = work.x
    np.dot(kt.T, vmat, x)
    for i in range(n):
        for j in range(i, n):
            val = ((x[i, j] + p_new[i, j]) + (x[j, i] + p_new[j, i])) * 0.5
            p_new[i, j] = val
            p_new[j, i] = val
    return nis


# ------------------------------------------------------------------------------ prediction


class PredictWork(NamedTuple):
    """Work arrays of one prediction (:func:`predict_work`), reused from step to step.

    Shapes: ``e_val`` (ne,); ``ep``, ``me_t`` (core, n); ``mt`` (core, n), the columns
    ``first … core − 1`` of M transposed (rows below ``first`` unused).
    """

    e_val: FloatArray
    ep: FloatArray
    mt: FloatArray
    me_t: FloatArray


@numba.njit(cache=True)
def predict_work(km: KernelModel) -> PredictWork:
    """Allocate the work arrays of :func:`predict_into` for the model's sizes."""
    n, core = km.n, km.core
    return PredictWork(
        np.zeros(km.e_row.shape[0]), np.zeros((core, n)), np.zeros((core, n)), np.zeros((core, n))
    )


@numba.njit(cache=True)
def predict_into(
    km: KernelModel,
    r: FloatArray,
    v: FloatArray,
    ba: FloatArray,
    att: FloatArray,
    bg: FloatArray,
    p: FloatArray,
    accel_body: FloatArray,
    gyro: FloatArray,
    dt: float,
    work: PredictWork,
) -> None:
    """process.step and process.propagate_covariance, in place (u is constant).

    Parameters
    ----------
    km
        Packed model.
    r, v, ba, att, bg
        Nominal state at step k, replaced by the state at k+1.
    p
        Shape (n, n), covariance at k, replaced by the predicted one.
    accel_body, gyro
        Shape (nu, 3) / (nb, 3), the step's inputs (means of both ends).
    dt
        Step, s.
    work
        Work arrays from :func:`predict_work` (reused from step to step).
    """
    nu, nb, n, core = km.nu, km.nb, km.n, km.core
    ub = km.unit_body
    ident = km.identity_alignment
    omega = np.empty((nb, 3))
    d = np.empty(3)
    for b in range(nb):
        for i in range(3):
            d[i] = gyro[b, i] - bg[b, i]
        if ident:
            omega[b] = d
        else:
            _matvec(km.gyro_alignment[b], d, omega[b])
    phi = np.empty((2 * nb, 3))
    for b in range(nb):
        for i in range(3):
            phi[b, i] = 0.5 * dt * omega[b, i]
            phi[nb + b, i] = dt * omega[b, i]
    rot_all = np.empty((2 * nb, 3, 3))
    jr_all = np.empty((2 * nb, 3, 3))
    _rodrigues(phi, rot_all, jr_all)
    f_body = np.empty((nu, 3))
    for i in range(nu):
        if ident:
            for q in range(3):
                f_body[i, q] = accel_body[i, q] - ba[i, q]
        else:
            _matvec(km.alignment[i], ba[i], d)
            for q in range(3):
                f_body[i, q] = accel_body[i, q] - d[q]
    att_mid = np.empty((nb, 3, 3))
    for b in range(nb):
        _matmul3(att[b], rot_all[b], att_mid[b])
    accel_ref = np.empty((nu, 3))
    for i in range(nu):
        _matvec(att_mid[ub[i]], f_body[i], d)
        for q in range(3):
            accel_ref[i, q] = d[q] + km.gravity[q]
    phi_a = np.empty((nu, 3))
    phi_g = np.empty((nb, 3))
    for i in range(nu):
        for q in range(3):
            phi_a[i, q] = math.exp(-km.accel_beta[i, q] * dt)
    for b in range(nb):
        for q in range(3):
            phi_g[b, q] = math.exp(-km.gyro_beta[b, q] * dt)
    # Jacobian blocks (E = F − I), in the order of ProcessModel.e_index
    e_val = work.e_val
    pos = 0
    for _ in range(3 * nu):
        e_val[pos] = dt
        pos += 1
    c_unit = np.empty((nu, 3, 3))
    af = np.empty((nu, 3, 3))
    v_theta = np.empty((nu, 3, 3))
    v_bg = np.empty((nu, 3, 3))
    fx = np.empty((3, 3))
    rht = np.empty((3, 3))
    jga = np.empty((nb, 3, 3))
    for b in range(nb):
        if ident:
            jga[b] = jr_all[b]
        else:
            _matmul3(jr_all[b], km.gyro_alignment[b], jga[b])
    for i in range(nu):
        a_unit = att_mid[ub[i]]
        if ident:
            c_unit[i] = a_unit
        else:
            _matmul3(a_unit, km.alignment[i], c_unit[i])
        _skew(f_body[i], fx)
        _matmul3(a_unit, fx, af[i])
        rht[:, :] = rot_all[ub[i]].T
        _matmul3(af[i], rht, v_theta[i])
        _matmul3(af[i], jga[ub[i]], v_bg[i])
        for p_ in range(3):
            for q in range(3):
                v_theta[i, p_, q] *= -dt
                v_bg[i, p_, q] *= 0.5 * dt * dt
    for i in range(nu):
        for p_ in range(3):
            for q in range(3):
                e_val[pos] = v_theta[i, p_, q]
                pos += 1
    for i in range(nu):
        for p_ in range(3):
            for q in range(3):
                e_val[pos] = (0.5 * dt) * v_theta[i, p_, q]
                pos += 1
    for i in range(nu):
        for p_ in range(3):
            for q in range(3):
                e_val[pos] = c_unit[i, p_, q] * (-dt)
                pos += 1
    for i in range(nu):
        for p_ in range(3):
            for q in range(3):
                e_val[pos] = (0.5 * dt) * (c_unit[i, p_, q] * (-dt))
                pos += 1
    for i in range(nu):
        for q in range(3):
            e_val[pos] = phi_a[i, q] - 1.0
            pos += 1
    for b in range(nb):
        for p_ in range(3):
            for q in range(3):
                e_val[pos] = rot_all[nb + b, q, p_] - (1.0 if p_ == q else 0.0)
                pos += 1
    tmp33 = np.empty((3, 3))
    for b in range(nb):
        if ident:
            tmp33[:, :] = jr_all[nb + b]
        else:
            _matmul3(jr_all[nb + b], km.gyro_alignment[b], tmp33)
        for p_ in range(3):
            for q in range(3):
                e_val[pos] = tmp33[p_, q] * (-dt)
                pos += 1
    for b in range(nb):
        for q in range(3):
            e_val[pos] = phi_g[b, q] - 1.0
            pos += 1
    for i in range(nu):
        for p_ in range(3):
            for q in range(3):
                e_val[pos] = v_bg[i, p_, q]
                pos += 1
    for i in range(nu):
        for p_ in range(3):
            for q in range(3):
                e_val[pos] = (0.5 * dt) * v_bg[i, p_, q]
                pos += 1
    # new nominal state
    for i in range(nu):
        for q in range(3):
            r[i, q] = r[i, q] + v[i, q] * dt + (0.5 * dt * dt) * accel_ref[i, q]
            v[i, q] = v[i, q] + accel_ref[i, q] * dt
            ba[i, q] = ba[i, q] * phi_a[i, q]
    for b in range(nb):
        _matmul3(att[b], rot_all[nb + b], tmp33)
        att[b] = tmp33
        for q in range(3):
            bg[b, q] = bg[b, q] * phi_g[b, q]
    # P⁻ = F P Fᵀ + Q with F = I + E: M = P + E P[first:core], M += M[:, first:core] Eᵀ
    ne = e_val.shape[0]
    ep = work.ep
    ep[:, :] = 0.0
    for e in range(ne):
        row = km.e_row[e]
        col = km.e_col[e]
        f = e_val[e]
        for j in range(n):
            ep[row, j] += f * p[col, j]
    for i in range(core):
        for j in range(n):
            p[i, j] += ep[i, j]
    # (M[:, first:core] Eᵀ)ᵀ = E M[:, first:core]ᵀ as row operations on Mᵀ (E reads only
    # the columns first … core − 1 of M, so only those are transposed)
    first = 3 * nu
    mt = work.mt
    for j in range(n):
        for i in range(first, core):
            mt[i, j] = p[j, i]
    me_t = work.me_t
    me_t[:, :] = 0.0
    for e in range(ne):
        row = km.e_row[e]
        col = km.e_col[e]
        f = e_val[e]
        for j in range(n):
            me_t[row, j] += f * mt[col, j]
    for j in range(n):
        for i in range(core):
            p[j, i] += me_t[i, j]
    # process noise, in the order of NoiseIndex.all
    qa = np.empty((nu, 3, 3))
    for i in range(nu):
        if km.isotropic_accel:
            for p_ in range(3):
                for q in range(3):
                    qa[i, p_, q] = (1.0 if p_ == q else 0.0) * (km.accel_white_var[i, 0] * dt)
        else:
            for p_ in range(3):
                for q in range(3):
                    acc = 0.0
                    for k in range(3):
                        acc += c_unit[i, p_, k] * km.accel_white_var[i, k] * c_unit[i, q, k]
                    qa[i, p_, q] = acc * dt
    flat = p.reshape(n * n)
    idx = km.noise_all
    pos = 0
    for factor in (1.0, 0.5 * dt, 0.5 * dt, 0.25 * dt * dt):
        for i in range(nu):
            for p_ in range(3):
                for q in range(3):
                    flat[idx[pos]] += factor * qa[i, p_, q]
                    pos += 1
    for i in range(nu):
        for q in range(3):
            flat[idx[pos]] += km.accel_gm_var[i, q] * (1.0 - phi_a[i, q] * phi_a[i, q]) + (
                km.accel_rw_var[i, q] * dt
            )
            pos += 1
    for b in range(nb):
        ga = km.gyro_alignment[b]
        for p_ in range(3):
            for q in range(3):
                acc = 0.0
                for k in range(3):
                    acc += ga[p_, k] * km.gyro_white_var[b, k] * ga[q, k]
                flat[idx[pos]] += acc * dt
                pos += 1
    for b in range(nb):
        for q in range(3):
            flat[idx[pos]] += km.gyro_gm_var[b, q] * (1.0 - phi_g[b, q] * phi_g[b, q]) + (
                km.gyro_rw_var[b, q] * dt
            )
            pos += 1


@numba.njit(cache=True)
def _orthonormalise(att: FloatArray) -> None:
    """Attitudes through their quaternions (quat_to_matrix(matrix_to_quat(att)))."""
    q = np.empty(4)
    out = np.empty((3, 3))
    for b in range(att.shape[0]):
        _matrix_to_quat(att[b], q)
        _quat_to_matrix(q, out)
        att[b] = out


# ------------------------------------------------------------- measurement-noise matching


#: A held burst variance below this fraction of the group's nominal R is dropped (ekf).
_HELD_NEGLIGIBLE = 0.01  # = ekf.HELD_NEGLIGIBLE


@numba.njit(cache=True)
def adapt_noise_scale(
    km: KernelModel,
    innovation: FloatArray,
    predicted: FloatArray,
    r_diag: FloatArray,
    extra: FloatArray,
    match: FloatArray,
    settings: FloatArray,
    cap: FloatArray,
) -> None:
    """ekf.match_noise: covariance matching of R at one update, in place.

    ``match`` (5, m): slow and fast averages of ``ν_i² − (H P Hᵀ)_ii`` and of
    ``ν_i² / (H P Hᵀ + R)_ii`` (the fast one with ``max(R_ii, slow average)``), and the
    held burst variance; ``settings`` =
    ``[α, α_fast, threshold_slow (groups), threshold_fast (groups)]``. Per group
    ``ε_g = clip(max(slow, held), 0, min_g cap_i)``, slow only where its test rejects.
    """
    alpha = settings[0]
    alpha_fast = settings[1]
    ng = km.n_row_groups
    cnt = np.zeros(ng)
    ex_s = np.zeros(ng)
    ex_f = np.zeros(ng)
    q_s = np.zeros(ng)
    q_f = np.zeros(ng)
    held = np.zeros(ng)
    cur = np.zeros(ng)
    rsum = np.zeros(ng)
    hi = np.full(ng, np.inf)
    for i in range(km.m):
        nu2 = innovation[i] * innovation[i]
        sample = nu2 - predicted[i]
        if alpha > 0.0:
            match[0, i] = (1.0 - alpha) * match[0, i] + alpha * sample
            match[2, i] = (1.0 - alpha) * match[2, i] + alpha * nu2 / (predicted[i] + r_diag[i])
        if alpha_fast > 0.0:
            ratio = nu2 / (predicted[i] + max(r_diag[i], match[0, i]))
            match[1, i] = (1.0 - alpha_fast) * match[1, i] + alpha_fast * sample
            match[3, i] = (1.0 - alpha_fast) * match[3, i] + alpha_fast * ratio
        g = km.row_group[i]
        cnt[g] += 1.0
        ex_s[g] += match[0, i] - r_diag[i]
        ex_f[g] += match[1, i] - r_diag[i]
        cur[g] += sample - r_diag[i]
        rsum[g] += r_diag[i]
        q_s[g] += match[2, i]
        q_f[g] += match[3, i]
        held[g] += match[4, i]
        hi[g] = min(hi[g], cap[i])
    out = np.zeros(ng)
    for g in range(ng):
        slow = 0.0
        if q_s[g] / cnt[g] > settings[2 + g]:
            slow = max(ex_s[g] / cnt[g], 0.0)
        h = held[g] / cnt[g] * (1.0 - alpha)
        if alpha_fast > 0.0 and q_f[g] / cnt[g] > settings[2 + ng + g]:
            h = max(h, ex_f[g] / cnt[g], cur[g] / cnt[g])
        h = min(h, hi[g])
        if h < _HELD_NEGLIGIBLE * rsum[g] / cnt[g]:
            h = 0.0
        held[g] = h
        out[g] = min(max(max(slow, h), 0.0), hi[g])
    for i in range(km.m):
        g = km.row_group[i]
        match[4, i] = held[g]
        extra[i] = out[g]


@numba.njit(cache=True)
def _project_vectors(
    km: KernelModel,
    u: FloatArray,
    p: FloatArray,
    reference: FloatArray,
    bound: float,
    clipped: IntArray,
) -> None:
    """state.project_vectors: keep each u within ``bound`` of its reference (in place)."""
    coords = np.zeros(3)
    for v in range(km.nv):
        dims = km.u_dims[v]
        if dims == 0:
            continue
        norm2 = 0.0
        for j in range(dims):
            acc = 0.0
            for q in range(3):
                acc += km.u_basis[v, q, j] * (u[v, q] - reference[v, q])
            coords[j] = acc
            norm2 += acc * acc
        norm = math.sqrt(norm2)
        if norm <= bound:
            continue
        f = bound / norm - 1.0
        for q in range(3):
            acc = 0.0
            for j in range(dims):
                acc += km.u_basis[v, q, j] * (coords[j] * f)
            u[v, q] += acc
        clipped[v] += 1
        for j in range(dims):
            col = km.u_index[v, j]
            p[col, col] = max(p[col, col], bound * bound / 3.0)


# --------------------------------------------------------------------------------- the loop


@numba.njit(cache=True)
def run_steps(
    km: KernelModel,
    r: FloatArray,
    v: FloatArray,
    ba: FloatArray,
    att: FloatArray,
    bg: FloatArray,
    u: FloatArray,
    p: FloatArray,
    gyro: FloatArray,
    gyro_jac: FloatArray,
    accel_mid: FloatArray,
    gyro_mid: FloatArray,
    dt: FloatArray,
    rec_r: FloatArray,
    rec_v: FloatArray,
    rec_ba: FloatArray,
    rec_att: FloatArray,
    rec_bg: FloatArray,
    rec_u: FloatArray,
    rec_nis: FloatArray,
    k0: int,
    k1: int,
    window: int,
    limit: float,
    adaptive: int,
    status: FloatArray,
    innovation: FloatArray,
    s: FloatArray,
    posteriors: FloatArray,
    store_posteriors: int,
    noise_match: FloatArray,
    noise_scale: FloatArray,
    noise_settings: FloatArray,
    noise_cap: FloatArray,
    rec_scale: FloatArray,
    vector_reference: FloatArray,
    vector_bound: float,
    vector_clipped: IntArray,
) -> int:
    """Steps ``k0 … k1 − 1`` of the filter loop of :func:`run.run_filter`, in place.

    Per step k: update with ``gyro[k]`` / ``gyro_jac[k]``; the divergence check (NIS not
    finite or a non-finite position; the windowed NIS sum over ``window`` steps above
    ``limit``); record the posterior in ``rec_*[k]``; unless k is the last sample,
    predict with ``accel_mid[k]``, ``gyro_mid[k]`` and ``dt[k]`` (and re-orthonormalise
    the attitudes every 1000 steps).

    Parameters
    ----------
    km
        Packed model.
    r, v, ba, att, bg, u
        Nominal state at step k0 (prior), updated in place.
    p
        Shape (n, n), prior covariance at k0; on return the prior at the next step (or,
        after the last sample, the posterior), or the prior of the failing step.
    gyro, gyro_jac
        Shape (K, nb, 3).
    accel_mid, gyro_mid, dt
        Shape (K−1, nu, 3), (K−1, nb, 3), (K−1,).
    rec_r, rec_v, rec_ba, rec_att, rec_bg, rec_u, rec_nis
        Records of the whole run (shape (K, …)); steps before k0 must be filled.
    k0, k1
        Step range.
    window, limit
        Divergence window (steps) and limit of the NIS summed over it.
    adaptive
        Adapt Q_u (1) or not (0).
    status
        Shape (2,): in and out ``status[0]``, the running windowed NIS sum; out
        ``status[1]``, 0 or the failure kind (``FAILED_NOT_FINITE``,
        ``FAILED_WINDOWED_NIS``).
    innovation, s
        Shape (m,) and (m, m), out: ν and S of the last update (for diagnostics).
    posteriors
        Shape (≥ k1 − k0, n, n) when ``store_posteriors``, out: the posterior covariance
        of step k in ``posteriors[k − k0]``; else any shape.
    store_posteriors
        1 to fill ``posteriors``.
    noise_match, noise_scale
        Shapes (5, m) and (m,), in and out: the running state of the covariance matching
        and the variance ε_i added to each row's R (see :func:`adapt_noise_scale`).
    noise_settings
        Shape (2 + 2 groups,): the slow and fast forgetting factors per step (slow 0: R
        held) and the slow and fast thresholds per group.
    noise_cap
        Shape (m,): the largest ε of each row.
    rec_scale
        Shape (K, n_row_groups), out: the ε of each group used at each step.
    vector_reference, vector_bound, vector_clipped
        The plausible range of u (:func:`_project_vectors`, after each update): the
        reference vectors (nv, 3), the bound (m, 0: none) and the clip counts (nv,).

    Returns
    -------
    The failing step, or −1.
    """
    n = km.n
    k_total = gyro.shape[0]
    p_new = np.empty((n, n))
    mu = np.empty(km.adapt_trnn.shape[0])
    # work arrays allocated once per call, not per step
    u_work = update_work(km)
    p_work = predict_work(km)
    window_sum = status[0]
    status[1] = 0.0
    for k in range(k0, k1):
        nis = update_into(
            km,
            r,
            v,
            ba,
            att,
            bg,
            u,
            p,
            gyro[k],
            gyro_jac[k],
            adaptive,
            p_new,
            innovation,
            s,
            mu,
            u_work,
            noise_scale,
            noise_match,
            noise_settings,
            noise_cap,
        )
        finite = True
        for i in range(r.shape[0]):
            for q in range(3):
                if not math.isfinite(r[i, q]):
                    finite = False
        if not math.isfinite(nis) or not finite:
            status[0] = window_sum
            status[1] = FAILED_NOT_FINITE
            return k
        window_sum += nis - (rec_nis[k - window] if k >= window else 0.0)
        if k >= window and window_sum > limit:
            status[0] = window_sum
            status[1] = FAILED_WINDOWED_NIS
            return k
        p[:, :] = p_new
        if vector_bound > 0.0:
            _project_vectors(km, u, p, vector_reference, vector_bound, vector_clipped)
        if store_posteriors:
            posteriors[k - k0] = p
        rec_r[k] = r
        rec_v[k] = v
        rec_ba[k] = ba
        rec_att[k] = att
        rec_bg[k] = bg
        rec_u[k] = u
        rec_nis[k] = nis
        for i in range(km.m):
            rec_scale[k, km.row_group[i]] = noise_scale[i]
        if k + 1 < k_total:
            predict_into(km, r, v, ba, att, bg, p, accel_mid[k], gyro_mid[k], dt[k], p_work)
            if k % 1000 == 999:
                _orthonormalise(att)
    status[0] = window_sum
    return -1
