"""The filter loop for large mechanisms (:func:`run_steps_large`): the same steps as
:func:`imucal.estimation.kernel.run_steps`, with the dense linear algebra of the update
given to BLAS and LAPACK.

For n error states and m constraint rows the update's exact covariance form costs
O(m n²) (``P − Wᵀ W``) and O(m² n) (``W = L⁻¹ U``), the Cholesky factor O(m³). On the
pendulum (n = 60) hand-written loops are as fast as any BLAS rewrite (issue #12, fourth
session); from about a hundred states on (a chain of four bodies and more) BLAS wins:

- the Cholesky factor S = L Lᵀ by LAPACK (``potrf`` through ``numpy.linalg.cholesky``);
- the forward substitution W = L⁻¹ U in blocks of :data:`BLOCK_ROWS` rows: the part of a
  block that depends on the rows above it, ``L[I, :I] W[:I]``, is one BLAS product
  (``numpy.dot``), the triangle of the block a short substitution;
- of ``Wᵀ W`` only the upper block triangle, a few BLAS products (:func:`_upper_gram`);
- the adaptive Q_u's term of S over the rows that the adapted δξ touch only (now in
  :func:`kernel_update._adapt_vectors`, shared with the small loop).

The prediction is the small loop's (:func:`kernel_predict.predict_into`: E = F − I applied
entry by entry; applying it by 3 × 3 blocks was tried and gave nothing, 0.95–1.08× at 8
and 16 bodies).

Every result is the same filter to round-off (other summation orders); the kernel tests
compare this loop, like the small one, with the numpy reference step by step.

Why a separate entry: numba compiles every function in a compiled function's call tree
at its first call, whatever branch runs, so a large-mechanism branch inside
:func:`~imucal.estimation.kernel.run_steps` would add its compile (LAPACK's and BLAS's
wrappers, a few seconds) to every first run. :func:`imucal.estimation.kernel.steps_function`
chooses this loop in Python from the number of states; it compiles only when a large
mechanism is run (its first run: about 31 s of CPU, the whole loop again; then cached
like the other). kernel.py imports this module lazily (it imports kernel.py).
"""

from __future__ import annotations

import math

import numba
import numpy as np

import imucal.estimation.kernel_cache  # noqa: F401  (numba's cache of all kernel files)
from imucal.estimation.kernel import (
    FAILED_NOT_FINITE,
    FAILED_WINDOWED_NIS,
    _orthonormalise,
    _project_vectors,
)
from imucal.estimation.kernel_model import FloatArray, IntArray, KernelModel
from imucal.estimation.kernel_predict import _predict_work, predict_into
from imucal.estimation.kernel_rotations import _copy3
from imucal.estimation.kernel_update import (
    UpdateWork,
    _adapt_vectors,
    _correct_state,
    _innovation_terms,
    _update_work,
)

#: Rows per block of the blocked forward substitution (16: fastest at m = 70–290 on the
#: development machine; 8 and 32 within 20 %).
BLOCK_ROWS = 16

#: Rows per panel of the upper triangle of Wᵀ W (:func:`_upper_gram`): 3 panels for
#: 8 bodies (n = 252), 6 for 16; fewer products than one BLAS call of Wᵀ W but each
#: panel large enough for BLAS's speed (at 8 bodies: 0.73 of the CPU of the full product).
PANEL_ROWS = 96

#: Side of the square tiles in which the large loop transposes (cache-friendly passes).
TILE = 16


@numba.njit(cache=True)
def _cholesky_lapack(s: FloatArray, chol: FloatArray) -> bool:
    """S = L Lᵀ (m, m) into ``chol`` by LAPACK; False when S is not positive definite
    (or not finite), as :func:`kernel_update._cholesky` (``chol`` then undefined)."""
    m = s.shape[0]
    try:
        lower = np.linalg.cholesky(s)
    except Exception:  # numpy.linalg.LinAlgError: not positive definite, or not finite
        return False
    for i in range(m):
        # OpenBLAS's potrf lets a NaN pivot through; one in S's lower triangle reaches
        # the diagonal of its row
        if not lower[i, i] > 0.0:
            return False
        for j in range(m):
            chol[i, j] = lower[i, j]
    return True


@numba.njit(cache=True)
def _forward_solve_blocked(
    chol: FloatArray, rhs: FloatArray, lbuf: FloatArray, tbuf: FloatArray, acc: FloatArray
) -> None:
    """rhs ← L⁻¹ rhs (L lower triangular) in blocks of :data:`BLOCK_ROWS` rows.

    For the rows I of a block, ``rhs[I] −= L[I, :I₀] rhs[:I₀]`` (one BLAS product with the
    rows already solved), then the forward substitution within the block's triangle.

    Parameters
    ----------
    chol
        Shape (m, m), L (upper triangle ignored).
    rhs
        Shape (m, q), C-contiguous right-hand sides, overwritten with the solution.
    lbuf, tbuf
        Work arrays of at least ``BLOCK_ROWS · m`` and ``BLOCK_ROWS · q`` elements.
    acc
        Shape (q,), work array.
    """
    m, width = rhs.shape
    for i0 in range(0, m, BLOCK_ROWS):
        i1 = min(m, i0 + BLOCK_ROWS)
        b = i1 - i0
        if i0 > 0:
            lb = lbuf[: b * i0].reshape((b, i0))
            for i in range(b):
                for k in range(i0):
                    lb[i, k] = chol[i0 + i, k]
            tb = tbuf[: b * width].reshape((b, width))
            np.dot(lb, rhs[:i0], tb)
            for i in range(b):
                for j in range(width):
                    rhs[i0 + i, j] -= tb[i, j]
        for i in range(i0, i1):
            for j in range(width):
                acc[j] = rhs[i, j]
            for k in range(i0, i):
                f = chol[i, k]
                for j in range(width):
                    acc[j] -= f * rhs[k, j]
            d = chol[i, i]
            for j in range(width):
                rhs[i, j] = acc[j] / d


@numba.njit(cache=True)
def _upper_gram(wt: FloatArray, buf: FloatArray) -> int:
    """The upper block triangle of Wᵀ W (n, n) from ``wt`` = Wᵀ (n, m, C-contiguous),
    in panels of about :data:`PANEL_ROWS` rows, packed into ``buf`` (at least n²
    elements): panel I (rows I₀ … I₁ − 1) is one BLAS product ``Wᵀ[I] W[:, I₀:]``, of
    shape (I₁ − I₀, n − I₀), stored after the panels before it; the blocks below the
    diagonal (about a third of the products for three panels) are not computed. Returns
    the rows per panel (the last panel may have fewer)."""
    n = wt.shape[0]
    panels = max(1, -(-n // PANEL_ROWS))
    rows = -(-n // panels)
    offset = 0
    for i0 in range(0, n, rows):
        i1 = min(n, i0 + rows)
        size = (i1 - i0) * (n - i0)
        out = buf[offset : offset + size].reshape((i1 - i0, n - i0))
        np.dot(wt[i0:i1], wt[i0:].T, out)
        offset += size
    return rows


@numba.njit(cache=True)
def _posterior_blocked(
    chol: FloatArray,
    umat: FloatArray,
    wt: FloatArray,
    acc: FloatArray,
    lbuf: FloatArray,
    tbuf: FloatArray,
    pbuf: FloatArray,
    p_new: FloatArray,
) -> None:
    """P⁺ = sym(P − Wᵀ W), W = L⁻¹ U, into ``p_new`` (holding P on entry), as
    :func:`kernel_update._posterior` with the blocked forward substitution and only the
    upper block triangle of Wᵀ W (:func:`_upper_gram`; the symmetrised P minus the upper
    triangle, mirrored).

    ``umat`` (m, n) holds U on entry and W on return (the forward substitution in place:
    fewer arrays for the cache); ``wt`` (n, m), ``acc`` (n,), ``lbuf``, ``tbuf`` and
    ``pbuf`` (n²) are work arrays.
    """
    m, n = umat.shape
    _forward_solve_blocked(chol, umat, lbuf, tbuf, acc)
    for i0 in range(0, m, TILE):
        for j0 in range(0, n, TILE):
            for i in range(i0, min(m, i0 + TILE)):
                for j in range(j0, min(n, j0 + TILE)):
                    wt[j, i] = umat[i, j]
    rows = _upper_gram(wt, pbuf)
    for i0 in range(0, n, TILE):
        i1 = min(n, i0 + TILE)
        for j0 in range(i0, n, TILE):
            j1 = min(n, j0 + TILE)
            for i in range(i0, i1):
                # (Wᵀ W)[i, j] in the packed panel of row i
                panel = i // rows
                first = panel * rows
                base = 0
                for q in range(panel):
                    base += rows * (n - q * rows)
                base += (i - first) * (n - first) - first
                for j in range(max(i, j0), j1):
                    val = (p_new[i, j] + p_new[j, i]) * 0.5 - pbuf[base + j]
                    p_new[i, j] = val
                    p_new[j, i] = val


@numba.njit(cache=True)
def update_into_large(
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
    lbuf: FloatArray,
    tbuf: FloatArray,
    pbuf: FloatArray,
) -> float:
    """:func:`kernel_update.update_into` with the Cholesky factor by LAPACK and the
    blocked forward substitution and half the products of Wᵀ W (same parameters;
    ``lbuf``, ``tbuf`` and ``pbuf`` work arrays of at least ``BLOCK_ROWS · m``,
    ``BLOCK_ROWS · n`` and n² elements).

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
    if not _cholesky_lapack(s, chol):
        return math.nan
    nis = _correct_state(km, r, v, ba, att, bg, u, innovation, work)
    # work.ut (Uᵀ in _gain_terms) is free here: Wᵀ; U (no longer needed) becomes W
    _posterior_blocked(chol, umat, work.ut, work.acc, lbuf, tbuf, pbuf, p_new)
    return nis


@numba.njit(cache=True)
def run_steps_large(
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
    """:func:`kernel.run_steps` for large mechanisms (same parameters, same steps and
    records): the update by :func:`update_into_large`, the prediction by the small loop's
    :func:`kernel_predict.predict_into`.

    Steps ``k0 … k1 − 1`` of the filter loop of :func:`run.run_filter`, in place.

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
    u_work = _update_work(km.n, km.m, km.flat_index.shape[0], km.bg_cols.shape[0])
    p_work = _predict_work(km.n, km.core, km.e_row.shape[0])
    lbuf = np.empty(BLOCK_ROWS * km.m)
    tbuf = np.empty(BLOCK_ROWS * max(km.n, km.m))
    pbuf = np.empty(km.n * km.n)
    window_sum = status[0]
    status[1] = 0.0
    for k in range(k0, k1):
        nis = update_into_large(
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
            lbuf,
            tbuf,
            pbuf,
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
        for i in range(n):
            for j in range(n):
                p[i, j] = p_new[i, j]
        if vector_bound > 0.0:
            _project_vectors(
                km.u_dims,
                km.u_basis,
                km.u_index,
                u,
                p,
                vector_reference,
                vector_bound,
                vector_clipped,
            )
        if store_posteriors:
            for i in range(n):
                for j in range(n):
                    posteriors[k - k0, i, j] = p[i, j]
        for i in range(km.nu):
            for q in range(3):
                rec_r[k, i, q] = r[i, q]
                rec_v[k, i, q] = v[i, q]
                rec_ba[k, i, q] = ba[i, q]
        for b in range(km.nb):
            for q in range(3):
                rec_bg[k, b, q] = bg[b, q]
            _copy3(att[b], rec_att[k, b])
        for j in range(km.nv):
            for q in range(3):
                rec_u[k, j, q] = u[j, q]
        rec_nis[k] = nis
        for i in range(km.m):
            rec_scale[k, km.row_group[i]] = noise_scale[i]
        if k + 1 < k_total:
            predict_into(km, r, v, ba, att, bg, p, accel_mid[k], gyro_mid[k], dt[k], p_work)
            if k % 1000 == 999:
                _orthonormalise(att)
    status[0] = window_sum
    return -1
