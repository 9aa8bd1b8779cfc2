"""The measurement update in compiled code (:func:`update_into`), with the covariance
matching of R (:func:`adapt_noise_scale`) and the state injection.

As :func:`imucal.estimation.ekf.update` and :func:`imucal.estimation.ekf.match_noise`;
see :mod:`imucal.estimation.kernel` for how the structure of H is exploited.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba
import numpy as np

import imucal.estimation.kernel_cache  # noqa: F401  (numba's cache of all kernel files)
from imucal.estimation.kernel_model import FloatArray, IntArray, KernelModel
from imucal.estimation.kernel_observe import evaluate_into
from imucal.estimation.kernel_rotations import _copy3, _exp_so3, _matmul3


@numba.njit(cache=True)
def _inject(
    r_idx: IntArray,
    v_idx: IntArray,
    ba_idx: IntArray,
    th_idx: IntArray,
    bg_idx: IntArray,
    u_map: FloatArray,
    core: int,
    r: FloatArray,
    v: FloatArray,
    ba: FloatArray,
    att: FloatArray,
    bg: FloatArray,
    u: FloatArray,
    dx: FloatArray,
) -> None:
    """state.inject: add the correction dx (n,) to the nominal state, in place.

    The index arrays and ``core`` are the :class:`KernelModel` fields of those names (the
    fields, not the model: a function taking the model's 70 arrays costs seconds to
    compile).
    """
    nu, nb = r.shape[0], att.shape[0]
    for i in range(nu):
        for q in range(3):
            r[i, q] += dx[r_idx[i, q]]
            v[i, q] += dx[v_idx[i, q]]
            ba[i, q] += dx[ba_idx[i, q]]
    theta = np.empty((nb, 3))
    for b in range(nb):
        for q in range(3):
            bg[b, q] += dx[bg_idx[b, q]]
            theta[b, q] = dx[th_idx[b, q]]
    rot = np.empty((nb, 3, 3))
    _exp_so3(theta, rot)
    new = np.empty((3, 3))
    for b in range(nb):
        _matmul3(att[b], rot[b], new)
        _copy3(new, att[b])
    extra = dx.shape[0] - core
    if extra > 0:
        for j in range(u.shape[0]):
            for q in range(3):
                acc = 0.0
                for c in range(extra):
                    acc += u_map[3 * j + q, c] * dx[core + c]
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


class UpdateWork(NamedTuple):
    """Work arrays of one update (:func:`update_work`), reused from step to step.

    Shapes: ``h``, ``solved`` (m,); ``hmat``, ``umat``, ``kt`` (m, n; W = L⁻¹ U);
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
    dx: FloatArray
    acc: FloatArray
    x: FloatArray


@numba.njit(cache=True)
def update_work(km: KernelModel) -> UpdateWork:
    """Allocate the work arrays of :func:`update_into` for the model's sizes."""
    return _update_work(km.n, km.m, km.flat_index.shape[0], km.bg_cols.shape[0])


@numba.njit(cache=True)
def _update_work(n: int, m: int, values: int, bg_cols: int) -> UpdateWork:
    """:func:`update_work` from the sizes: n states, m rows, the lengths of
    ``flat_index`` and ``bg_cols``."""
    return UpdateWork(
        np.zeros(m),
        np.zeros((m, n)),
        np.zeros(values),
        np.zeros((m, n)),
        np.zeros((n, m)),
        np.zeros((m, m)),
        np.zeros((bg_cols, m)),
        np.zeros((m, m)),
        np.zeros((m, m)),
        np.zeros((m, n)),
        np.zeros(m),
        np.zeros(n),
        np.zeros(n),
        np.zeros((n, n)),
    )


@numba.njit(cache=True)
def _gain_terms(
    hmat: FloatArray,
    p: FloatArray,
    hp: IntArray,
    hc: IntArray,
    umat: FloatArray,
    ut: FloatArray,
    st: FloatArray,
) -> None:
    """U = H P (m, n) into ``umat`` and (H P Hᵀ)ᵀ (m, m) into ``st``, over the non-zeros of H.

    ``hp``/``hc`` are the sparsity pattern (:class:`KernelModel` ``h_ptr``/``h_cols``);
    ``ut`` (n, m) is a work array (Uᵀ).
    """
    m, n = umat.shape
    # U = H P over the non-zeros of each row of H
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
    for i in range(m):
        for j in range(n):
            ut[j, i] = umat[i, j]
    for j in range(m):
        for i in range(m):
            st[j, i] = 0.0
        for e in range(hp[j], hp[j + 1]):
            col = hc[e]
            f = hmat[j, col]
            for i in range(m):
                st[j, i] += f * ut[col, i]


@numba.njit(cache=True)
def _measurement_noise(
    hmat: FloatArray,
    bg_cols: IntArray,
    gyro_var: FloatArray,
    row_var: FloatArray,
    hbg_t: FloatArray,
    rmat: FloatArray,
) -> None:
    """R = diag(row_var) + H_bω Σ_ω H_bωᵀ (m, m) into ``rmat``, as ekf.measurement_noise.

    ``bg_cols``, ``gyro_var`` and ``row_var`` are the :class:`KernelModel` fields;
    ``hbg_t`` (len(bg_cols), m) is a work array (H_bωᵀ).
    """
    m = rmat.shape[0]
    nbg = bg_cols.shape[0]
    for q in range(nbg):
        for i in range(m):
            hbg_t[q, i] = hmat[i, bg_cols[q]]
    for i in range(m):
        for j in range(m):
            rmat[i, j] = 0.0
    for i in range(m):
        for q in range(nbg):
            # only the rows that involve a gyro bias (the velocity rows) contribute
            f = hbg_t[q, i] * gyro_var[q]
            if f != 0.0:
                for j in range(m):
                    rmat[i, j] += f * hbg_t[q, j]
        rmat[i, i] += row_var[i]


@numba.njit(cache=True)
def _adapt_vectors(
    adapt_n: FloatArray,
    adapt_indicator: FloatArray,
    adapt_trnn: FloatArray,
    adapt_cols: IntArray,
    adapt_ptr: IntArray,
    c0: int,
    c1: int,
    adaptive: int,
    innovation: FloatArray,
    hmat: FloatArray,
    s: FloatArray,
    umat: FloatArray,
    p_new: FloatArray,
    mu: FloatArray,
) -> None:
    """Adapt Q_u (paper eqs. 35-46): μ per adapted body into ``mu``; where μ > 0, P⁻ += μ I
    on the body's δξ (``p_new``), and U, S updated by the same rank-structured terms
    (U += μ H_u column-wise, S += μ H_u H_uᵀ). The S term is added over the rows where H_u is
    non-zero only: a body's δξ columns appear in a few rows of H and the other rows' terms
    are exact zeros, so this is the dense product to the bit at m² per body (150 µs of a
    step at 8 bodies when every body adapts, with the dense product over all rows).

    The ``adapt_*`` arrays are the :class:`KernelModel` fields; ``c0``/``c1`` the range of
    the u-consistency rows.
    """
    m = s.shape[0]
    na = adapt_trnn.shape[0]
    for b in range(na):
        mu[b] = 0.0
    if adaptive and na > 0:
        nc = c1 - c0
        quad_terms = np.empty(nc)
        lin_terms = np.empty(nc)
        for i in range(nc):
            an = 0.0
            sn = 0.0
            for j in range(nc):
                an += adapt_n[i, j] * innovation[c0 + j]
                sn += s[c0 + i, c0 + j] * adapt_n[i, j]
            quad_terms[i] = innovation[c0 + i] * an
            lin_terms[i] = sn
        any_positive = False
        for b in range(na):
            quad = 0.0
            lin = 0.0
            for i in range(nc):
                quad += adapt_indicator[b, i] * quad_terms[i]
                lin += adapt_indicator[b, i] * lin_terms[i]
            val = (quad - lin) / adapt_trnn[b]
            # numpy.maximum propagates nan
            mu[b] = val if (val != val or val > 0.0) else 0.0
            if mu[b] > 0.0:
                any_positive = True
        if any_positive:
            rows = np.empty(m, dtype=np.int64)
            for b in range(na):
                if mu[b] <= 0.0:
                    continue
                f = mu[b]
                for e in range(adapt_ptr[b], adapt_ptr[b + 1]):
                    col = adapt_cols[e]
                    p_new[col, col] += f
                    for i in range(m):
                        umat[i, col] += f * hmat[i, col]
                count = 0
                for i in range(m):
                    for e in range(adapt_ptr[b], adapt_ptr[b + 1]):
                        if hmat[i, adapt_cols[e]] != 0.0:
                            rows[count] = i
                            count += 1
                            break
                for a in range(count):
                    i = rows[a]
                    for c in range(count):
                        j = rows[c]
                        acc = 0.0
                        for e in range(adapt_ptr[b], adapt_ptr[b + 1]):
                            col = adapt_cols[e]
                            acc += hmat[i, col] * hmat[j, col]
                        s[i, j] += f * acc


@numba.njit(cache=True)
def _cholesky(s: FloatArray, chol: FloatArray) -> bool:
    """S = L Lᵀ into the lower triangle of ``chol`` (m, m); False when S is not positive
    definite (``chol`` then partly written)."""
    m = s.shape[0]
    # Cholesky S = L Lᵀ (the upper triangle of chol is never read)
    for j in range(m):
        for i in range(j, m):
            acc = s[i, j]
            for k in range(j):
                acc -= chol[i, k] * chol[j, k]
            if i == j:
                if not acc > 0.0:
                    return False
                chol[j, j] = math.sqrt(acc)
            else:
                chol[i, j] = acc / chol[j, j]
    return True


@numba.njit(cache=True)
def _solve_nis(chol: FloatArray, innovation: FloatArray, solved: FloatArray) -> float:
    """S⁻¹ ν (m,) into ``solved`` through both substitutions; returns the NIS νᵀ S⁻¹ ν."""
    m = chol.shape[0]
    # S⁻¹ ν (NIS and correction): one vector through both substitutions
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
    return nis


@numba.njit(cache=True)
def _posterior(
    chol: FloatArray,
    umat: FloatArray,
    wmat: FloatArray,
    x: FloatArray,
    acc: FloatArray,
    p_new: FloatArray,
) -> None:
    """P⁺ = sym(P − Wᵀ W), W = L⁻¹ U, into ``p_new`` (holding P on entry).

    ``wmat`` (m, n), ``x`` (n, n) and ``acc`` (n,) are work arrays.
    """
    m, n = umat.shape
    # The expanded Joseph form P − K U − (K U)ᵀ + K S Kᵀ with the optimal gain
    # K = Uᵀ S⁻¹ is P − Uᵀ S⁻¹ U = P − Wᵀ W with W = L⁻¹ U (S = L Lᵀ): one forward
    # substitution and one n × m × n product (BLAS, through numpy.dot), symmetrised as in
    # the reference. (The two agree to round-off: K S Kᵀ = K U exactly.)
    for i in range(m):
        for j in range(n):
            wmat[i, j] = umat[i, j]
    _forward_solve(chol, wmat, acc)
    np.dot(wmat.T, wmat, x)
    for i in range(n):
        for j in range(i, n):
            val = ((p_new[i, j] - x[i, j]) + (p_new[j, i] - x[j, i])) * 0.5
            p_new[i, j] = val
            p_new[j, i] = val


@numba.njit(cache=True)
def _innovation_terms(
    km: KernelModel,
    r: FloatArray,
    v: FloatArray,
    att: FloatArray,
    bg: FloatArray,
    u: FloatArray,
    p: FloatArray,
    gyro: FloatArray,
    gyro_jac: FloatArray,
    p_new: FloatArray,
    innovation: FloatArray,
    s: FloatArray,
    work: UpdateWork,
    noise_scale: FloatArray,
    noise_match: FloatArray,
    noise_settings: FloatArray,
    noise_cap: FloatArray,
) -> None:
    """The part of an update before the adaptation of Q_u, shared by :func:`update_into`
    and the large-mechanism update: ν = −h into ``innovation``, H into ``work.hmat``,
    U = H P into ``work.umat``, R into ``work.rmat``, the matching of R
    (:func:`adapt_noise_scale`, when ``noise_settings[0] > 0``), S = H P Hᵀ + R + ε into
    ``s``, and P copied into ``p_new`` (parameters as :func:`update_into`'s)."""
    n, m = km.n, km.m
    h = work.h
    hmat = work.hmat
    evaluate_into(km, r, v, att, bg, u, gyro, gyro_jac, h, hmat, work.vals)
    for i in range(m):
        innovation[i] = -h[i]
    # U = H P and (H P Hᵀ)ᵀ over the non-zeros of H; R; the matching of R; S
    umat = work.umat
    st = work.st
    rmat = work.rmat
    _gain_terms(hmat, p, km.h_ptr, km.h_cols, umat, work.ut, st)
    _measurement_noise(hmat, km.bg_cols, km.gyro_var, km.row_var, work.hbg_t, rmat)
    if noise_settings[0] > 0.0:
        # work.h and work.solved are free here: diag(H P Hᵀ) and diag(R)
        for i in range(m):
            work.h[i] = st[i, i]
            work.solved[i] = rmat[i, i]
        adapt_noise_scale(
            km.row_group,
            km.n_row_groups,
            innovation,
            work.h,
            work.solved,
            noise_scale,
            noise_match,
            noise_settings,
            noise_cap,
        )
    for i in range(m):
        for j in range(m):
            s[i, j] = st[j, i] + rmat[i, j]
        s[i, i] += noise_scale[i]
    for i in range(n):
        for j in range(n):
            p_new[i, j] = p[i, j]


@numba.njit(cache=True)
def _correct_state(
    km: KernelModel,
    r: FloatArray,
    v: FloatArray,
    ba: FloatArray,
    att: FloatArray,
    bg: FloatArray,
    u: FloatArray,
    innovation: FloatArray,
    work: UpdateWork,
) -> float:
    """With S = L Lᵀ in ``work.chol``: s = S⁻¹ ν into ``work.solved``, δx = Uᵀ s injected
    into the nominal state (in place); returns the NIS νᵀ s. Shared by
    :func:`update_into` and the large-mechanism update."""
    n, m = km.n, km.m
    umat = work.umat
    solved = work.solved
    nis = _solve_nis(work.chol, innovation, solved)
    dx = work.dx
    for j in range(n):
        dx[j] = 0.0
    for i in range(m):
        f = solved[i]
        for j in range(n):
            dx[j] += umat[i, j] * f
    _inject(
        km.r_idx,
        km.v_idx,
        km.ba_idx,
        km.th_idx,
        km.bg_idx,
        km.u_map,
        km.core,
        r,
        v,
        ba,
        att,
        bg,
        u,
        dx,
    )
    return nis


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
    _innovation_terms(
        km,
        r,
        v,
        att,
        bg,
        u,
        p,
        gyro,
        gyro_jac,
        p_new,
        innovation,
        s,
        work,
        noise_scale,
        noise_match,
        noise_settings,
        noise_cap,
    )
    umat = work.umat
    _adapt_vectors(
        km.adapt_n,
        km.adapt_indicator,
        km.adapt_trnn,
        km.adapt_cols,
        km.adapt_ptr,
        km.cons_start,
        km.cons_end,
        adaptive,
        innovation,
        work.hmat,
        s,
        umat,
        p_new,
        mu,
    )
    chol = work.chol
    if not _cholesky(s, chol):
        return math.nan
    nis = _correct_state(km, r, v, ba, att, bg, u, innovation, work)
    _posterior(chol, umat, work.kt, work.x, work.acc, p_new)
    return nis


# ------------------------------------------------------------- measurement-noise matching


#: A held burst variance below this fraction of the group's nominal R is dropped (ekf).
_HELD_NEGLIGIBLE = 0.01  # = ekf.HELD_NEGLIGIBLE


@numba.njit(cache=True)
def adapt_noise_scale(
    row_group: IntArray,
    n_groups: int,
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
    ``row_group`` (m,) and ``n_groups`` are the :class:`KernelModel` fields
    ``row_group`` and ``n_row_groups``.
    """
    alpha = settings[0]
    alpha_fast = settings[1]
    ng = n_groups
    m = row_group.shape[0]
    cnt = np.zeros(ng)
    ex_s = np.zeros(ng)
    ex_f = np.zeros(ng)
    q_s = np.zeros(ng)
    q_f = np.zeros(ng)
    held = np.zeros(ng)
    cur = np.zeros(ng)
    rsum = np.zeros(ng)
    hi = np.empty(ng)
    for g in range(ng):
        hi[g] = np.inf
    for i in range(m):
        nu2 = innovation[i] * innovation[i]
        sample = nu2 - predicted[i]
        if alpha > 0.0:
            match[0, i] = (1.0 - alpha) * match[0, i] + alpha * sample
            match[2, i] = (1.0 - alpha) * match[2, i] + alpha * nu2 / (predicted[i] + r_diag[i])
        if alpha_fast > 0.0:
            ratio = nu2 / (predicted[i] + max(r_diag[i], match[0, i]))
            match[1, i] = (1.0 - alpha_fast) * match[1, i] + alpha_fast * sample
            match[3, i] = (1.0 - alpha_fast) * match[3, i] + alpha_fast * ratio
        g = row_group[i]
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
    for i in range(m):
        g = row_group[i]
        match[4, i] = held[g]
        extra[i] = out[g]
