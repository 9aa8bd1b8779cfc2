"""The constraints h(x) and their Jacobian H in compiled code (:func:`evaluate_into`).

As :func:`imucal.estimation.observations.evaluate`; see :mod:`imucal.estimation.kernel`.
"""

from __future__ import annotations

import math

import numba
import numpy as np

import imucal.estimation.kernel_cache  # noqa: F401  (numba's cache of all kernel files)
from imucal.estimation.kernel_model import FloatArray, IntArray, KernelModel
from imucal.estimation.kernel_rotations import (
    _matmul3,
    _matmul3t,
    _matrix_to_rotvec,
    _matvec,
    _skew,
)


@numba.njit(cache=True)
def _pair(
    att: FloatArray, child: int, parent: int, ground: int, a_c: FloatArray, a_p: FloatArray
) -> None:
    """a_c = att[child]; a_p = att[parent], or the identity for ``parent == ground``."""
    for p in range(3):
        for q in range(3):
            a_c[p, q] = att[child, p, q]
            if parent == ground:
                a_p[p, q] = 1.0 if p == q else 0.0
            else:
                a_p[p, q] = att[parent, p, q]


@numba.njit(cache=True)
def _orientation_rows(
    o_child: IntArray,
    o_parent: IntArray,
    o_axis: FloatArray,
    o_perp: FloatArray,
    o_axis_skew: FloatArray,
    att: FloatArray,
    row: int,
    pos: int,
    h: FloatArray,
    vals: FloatArray,
) -> None:
    """The axis rows of the revolute joints: h from ``row`` on (2 per joint), their
    Jacobian values from ``vals[pos]`` on (12 per joint); the ``o_*`` arrays are the
    :class:`KernelModel` fields, ``att`` (nb, 3, 3) the attitudes (parent ``nb``: ground).
    """
    a_c = np.empty((3, 3))
    a_p = np.empty((3, 3))
    n_or = o_child.shape[0]
    nb = att.shape[0]
    w = np.empty(3)
    ace = np.empty((3, 2))
    acw = np.empty(3)
    skw = np.empty((3, 3))
    apt_ace = np.empty((3, 2))
    for i in range(n_or):
        _pair(att, o_child[i], o_parent[i], nb, a_c, a_p)
        _matvec(a_p, o_axis[i], w)
        for p in range(3):
            for e in range(2):
                ace[p, e] = (
                    a_c[p, 0] * o_perp[i, 0, e]
                    + a_c[p, 1] * o_perp[i, 1, e]
                    + a_c[p, 2] * o_perp[i, 2, e]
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
                    skw[p, 0] * o_perp[i, 0, e]
                    + skw[p, 1] * o_perp[i, 1, e]
                    + skw[p, 2] * o_perp[i, 2, e]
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
                    o_axis_skew[i, p, 0] * apt_ace[0, e]
                    + o_axis_skew[i, p, 1] * apt_ace[1, e]
                    + o_axis_skew[i, p, 2] * apt_ace[2, e]
                )


@numba.njit(cache=True)
def _fixed_rows(
    f_child: IntArray,
    f_parent: IntArray,
    f_r0t: FloatArray,
    att: FloatArray,
    row: int,
    pos: int,
    h: FloatArray,
    vals: FloatArray,
) -> None:
    """The relative-rotation rows of the fixed joints: h from ``row`` on (3 per joint),
    their Jacobian values from ``vals[pos]`` on (18 per joint); the ``f_*`` arrays are
    the :class:`KernelModel` fields.
    """
    n_fx = f_child.shape[0]
    nb = att.shape[0]
    a_c = np.empty((3, 3))
    a_p = np.empty((3, 3))
    rel = np.empty((3, 3))
    tmp33 = np.empty((3, 3))
    phi = np.empty(3)
    jinv = np.empty((3, 3))
    k = np.empty((3, 3))
    k2 = np.empty((3, 3))
    for i in range(n_fx):
        _pair(att, f_child[i], f_parent[i], nb, a_c, a_p)
        # rel = R0ᵀ A_pᵀ A_c
        _matmul3t(f_r0t[i], a_p, tmp33)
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
        _matmul3t(jinv, a_c, tmp33)
        _matmul3(tmp33, a_p, rel)
        for p in range(3):
            for q in range(3):
                vals[pos + 9 * i + 3 * p + q] = jinv[p, q]
                vals[pos + 9 * n_fx + 9 * i + 3 * p + q] = -rel[p, q]


@numba.njit(cache=True)
def _assemble_h(flat_index: IntArray, vals: FloatArray, hmat: FloatArray) -> None:
    """H (m, n) from its values, added in index order as numpy.bincount does (the index
    m·n: dropped)."""
    m, n = hmat.shape
    flat_h = hmat.reshape(m * n)
    for p in range(m * n):
        flat_h[p] = 0.0
    dummy = m * n
    for p in range(flat_index.shape[0]):
        idx = flat_index[p]
        if idx != dummy:
            flat_h[idx] += vals[p]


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
    nb, nv = km.nb, km.nv
    omega = np.empty((nb, 3))
    omega_j = np.empty((nb, 3))
    d = np.empty(3)
    dj = np.empty(3)
    for b in range(nb):
        for i in range(3):
            d[i] = gyro[b, i] - bg[b, i]
            dj[i] = gyro_jac[b, i] - bg[b, i]
        if km.gyro_identity:
            for i in range(3):
                omega[b, i] = d[i]
                omega_j[b, i] = dj[i]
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
    for i in range(nconst):
        vals[i] = km.const_values[i]
    for t in range(nterms):
        src = km.t_src[t]
        if src < nv:
            if km.vec_identity:
                for i in range(3):
                    c[i] = u[src, i]
            else:
                _matvec(km.vec_alignment[src], u[src], c)
        else:
            for i in range(3):
                c[i] = km.const_c[src - nv, i]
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
        for p in range(3):
            for q in range(3):
                x[3, p, q] = km.t_g[t, p, q]
                if km.gyro_identity:
                    x[2, p, q] = x[0, p, q]
        if not km.gyro_identity:
            _matmul3(x[0], km.obs_gyro_alignment[b], x[2])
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
    _orientation_rows(
        km.o_child, km.o_parent, km.o_axis, km.o_perp, km.o_axis_skew, att, row, pos, h, vals
    )
    n_or = km.o_child.shape[0]
    row += 2 * n_or
    pos += 12 * n_or
    _fixed_rows(km.f_child, km.f_parent, km.f_r0t, att, row, pos, h, vals)
    n_fx = km.f_child.shape[0]
    row += 3 * n_fx
    n_cons = km.c_const.shape[0]
    for i in range(n_cons):
        acc = 0.0
        for j in range(nv):
            for q in range(3):
                acc += km.c_matrix[i, 3 * j + q] * u[j, q]
        h[row + i] = acc - km.c_const[i]
    _assemble_h(km.flat_index, vals, hmat)
