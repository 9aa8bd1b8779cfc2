"""The filter loop with the constraint update every K-th sample
(:func:`run_steps_decimated`, ``FilterSettings.constraint_update_every``).

The exact filter's cost per step is dominated by the update (the covariance form's
``P − Wᵀ W`` is O(m n²); at 8 bodies about 85 % of a step), and the prediction's
``F P Fᵀ`` is the rest. Here the nominal state is predicted at every sample, as in
:func:`imucal.estimation.kernel.run_steps`, while the constraints update the state only
at the steps k with ``k % K == 0``; the covariance between two updates is carried in
the product form

    P_{j+i} = Φ P_j Φᵀ + Q̄,    Φ = F_{j+i−1} ⋯ F_j,    Q̄ ← F Q̄ Fᵀ + Q  (Q̄_j = 0),

which is the sequence of the K predictions ``P ← F P Fᵀ + Q`` rearranged, not an
approximation (the same to round-off; ``tests/test_estimation_large_decimated.py``
compares it with the numpy reference loop run with the same K step by step). It is
cheap because of the structure of F = I + E:

- Φ − I has the non-zero pattern of E closed under E's products (:func:`decimation_plan`;
  for this process model E's own pattern: a unit's position and velocity depend on its
  body's attitude, gyroscope bias and its accelerometer bias, and nothing depends on a
  position), so Φ P Φᵀ costs one prediction's ``F P Fᵀ``
  (:func:`kernel_predict._propagate_covariance` with Φ − I's values), once per update;
- F couples only the states of one body (its units' r, v, b_a and its θ, b_ω) and Q is
  block-diagonal over the same blocks, so Q̄ stays block-diagonal: per sample it costs
  the non-zeros of E times a block's size (24 for a body of two units), not times n.

What is approximate is the lower update rate itself: the steps between updates record
the prediction (their NIS is NaN and counts no degrees of freedom). K = 1 is not run
here: :func:`imucal.estimation.kernel.steps_function` keeps the exact loops for it.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba
import numpy as np

import imucal.estimation.kernel_cache  # noqa: F401  (numba's cache of all kernel files)
from imucal.estimation.kernel import (
    FAILED_NOT_FINITE,
    FAILED_WINDOWED_NIS,
    _orthonormalise,
    _project_vectors,
)
from imucal.estimation.kernel_large import BLOCK_ROWS, update_into_large
from imucal.estimation.kernel_model import FloatArray, IntArray, KernelModel
from imucal.estimation.kernel_predict import (
    _add_process_noise,
    _predict_work,
    _propagate_covariance,
    predict_state_into,
)
from imucal.estimation.kernel_rotations import _copy3
from imucal.estimation.kernel_update import _update_work


class DecimationPlan(NamedTuple):
    """Index arrays of the product form of the covariance between updates
    (:func:`decimation_plan`).

    Sizes: ne non-zeros of E, na of Φ − I, nt products, core states in nblk blocks of
    at most ``width`` states, nq distinct process-noise entries.

    Attributes
    ----------
    a_row, a_col
        Shape (na,): the pattern of Φ − I (E's pattern closed under products with E).
    e_to_a
        Shape (ne,): the entry of Φ − I at E's entry e.
    t_e, t_a, t_out
        Shape (nt,): (E (Φ − I)) at ``t_out`` gets ``E[t_e] · (Φ − I)[t_a]``.
    block_of, local
        Shape (core,): the block of each core state and its place in the block.
    blocks, block_len
        Shape (nblk, width) and (nblk,): each block's states (padded with −1).
    q_flat, q_row, q_local
        Shape (nq,): the distinct flat indices into P (n × n) of the process noise, and
        their row and column as (state, place in the row's block).
    """

    a_row: IntArray
    a_col: IntArray
    e_to_a: IntArray
    t_e: IntArray
    t_a: IntArray
    t_out: IntArray
    block_of: IntArray
    local: IntArray
    blocks: IntArray
    block_len: IntArray
    q_flat: IntArray
    q_row: IntArray
    q_local: IntArray


def decimation_plan(km: KernelModel) -> DecimationPlan:
    """The index arrays of :class:`DecimationPlan` for a packed model (numpy, once per run).

    Parameters
    ----------
    km
        The packed model (:func:`imucal.estimation.kernel_model.pack_model`).

    Returns
    -------
    The plan: Φ − I's pattern (E's, closed under left products with E), the products,
    and the blocks of states that F and Q couple (connected components).
    """
    n, core = km.n, km.core
    e_row = np.asarray(km.e_row, dtype=np.int64)
    e_col = np.asarray(km.e_col, dtype=np.int64)
    # the pattern of Φ − I: start from E's, add E·A's until closed
    index: dict[tuple[int, int], int] = {}
    for row, col in zip(e_row.tolist(), e_col.tolist(), strict=True):
        index.setdefault((row, col), len(index))
    by_row: dict[int, list[int]] = {}
    changed = True
    while changed:
        changed = False
        by_row = {}
        for (row, _), a in index.items():
            by_row.setdefault(row, []).append(a)
        cols = {a: col for (_, col), a in index.items()}
        for row_e, col_e in zip(e_row.tolist(), e_col.tolist(), strict=True):
            for a in by_row.get(col_e, []):
                key = (row_e, cols[a])
                if key not in index:
                    index[key] = len(index)
                    changed = True
    keys = sorted(index, key=index.__getitem__)
    a_row = np.array([k[0] for k in keys], dtype=np.int64)
    a_col = np.array([k[1] for k in keys], dtype=np.int64)
    e_to_a = np.array([index[(r, c)] for r, c in zip(e_row, e_col, strict=True)], dtype=np.int64)
    t_e, t_a, t_out = [], [], []
    for e, (row_e, col_e) in enumerate(zip(e_row.tolist(), e_col.tolist(), strict=True)):
        for a in by_row.get(col_e, []):
            t_e.append(e)
            t_a.append(a)
            t_out.append(index[(row_e, int(a_col[a]))])
    # blocks: connected components of the core states under E's and Q's entries
    parent = list(range(core))

    def find(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    noise = np.unique(np.asarray(km.noise_all, dtype=np.int64))
    pairs = [*zip(e_row.tolist(), e_col.tolist(), strict=True)]
    pairs += [(int(f) // n, int(f) % n) for f in noise]
    for i, j in pairs:
        if i >= core or j >= core:
            raise ValueError(f"process entry ({i}, {j}) outside the core states (< {core})")
        ri, rj = find(i), find(j)
        if ri != rj:
            parent[max(ri, rj)] = min(ri, rj)
    roots = sorted({find(i) for i in range(core)})
    number = {root: b for b, root in enumerate(roots)}
    block_of = np.array([number[find(i)] for i in range(core)], dtype=np.int64)
    members: list[list[int]] = [[] for _ in roots]
    local = np.zeros(core, dtype=np.int64)
    for i in range(core):
        local[i] = len(members[block_of[i]])
        members[block_of[i]].append(i)
    width = max(len(m) for m in members)
    blocks = np.full((len(members), width), -1, dtype=np.int64)
    for b, m in enumerate(members):
        blocks[b, : len(m)] = m
    q_row = noise // n
    return DecimationPlan(
        a_row=a_row,
        a_col=a_col,
        e_to_a=e_to_a,
        t_e=np.array(t_e, dtype=np.int64),
        t_a=np.array(t_a, dtype=np.int64),
        t_out=np.array(t_out, dtype=np.int64),
        block_of=block_of,
        local=local,
        blocks=blocks,
        block_len=np.array([len(m) for m in members], dtype=np.int64),
        q_flat=noise,
        q_row=q_row,
        q_local=local[noise % n],
    )


class ProductForm(NamedTuple):
    """The covariance's product form carried from one call of
    :func:`run_steps_decimated` to the next (:func:`product_form`), so that the results
    do not depend on where the run is cut into calls.

    Attributes
    ----------
    a_val
        Shape (na,): Φ − I on the pattern of :class:`DecimationPlan`.
    qc
        Shape (core, width): Q̄, row i in the columns of i's block.
    pending
        Shape (1,): 1 when predictions are accumulated and not yet applied to P.
    """

    a_val: FloatArray
    qc: FloatArray
    pending: IntArray


def product_form(plan: DecimationPlan) -> ProductForm:
    """An empty product form (Φ = I, Q̄ = 0, nothing pending) for ``plan``."""
    return ProductForm(
        a_val=np.zeros(plan.a_row.shape[0]),
        qc=np.zeros((plan.block_of.shape[0], plan.blocks.shape[1])),
        pending=np.zeros(1, dtype=np.int64),
    )


@numba.njit(cache=True)
def _rows_e(
    plan: DecimationPlan,
    e_row: IntArray,
    e_col: IntArray,
    e_val: FloatArray,
    src: FloatArray,
    out: FloatArray,
) -> None:
    """``out += E src`` for block-compact (core, width) matrices (row i holds the
    columns of i's block; E couples the states of one block only)."""
    for e in range(e_val.shape[0]):
        row = e_row[e]
        col = e_col[e]
        f = e_val[e]
        size = plan.block_len[plan.block_of[row]]
        for j in range(size):
            out[row, j] += f * src[col, j]


@numba.njit(cache=True)
def _accumulate(
    plan: DecimationPlan,
    e_row: IntArray,
    e_col: IntArray,
    e_val: FloatArray,
    a_val: FloatArray,
    a_new: FloatArray,
    qc: FloatArray,
    qm: FloatArray,
    qbuf: FloatArray,
) -> None:
    """One prediction into the product form: Φ ← F Φ (``a_val`` = Φ − I, in place) and
    Q̄ ← F Q̄ Fᵀ + Q (``qc``, (core, width): row i's entries in the columns of i's block).

    ``qbuf`` (n × n, flat, zero on entry and on return) holds the step's Q as
    :func:`kernel_predict._add_process_noise` wrote it; ``a_new`` (na,) and ``qm``
    (core, width) are work arrays.
    """
    na = a_val.shape[0]
    # (I + E)(I + A) = I + E + A + E A
    for a in range(na):
        a_new[a] = a_val[a]
    for e in range(e_val.shape[0]):
        a_new[plan.e_to_a[e]] += e_val[e]
    for t in range(plan.t_e.shape[0]):
        a_new[plan.t_out[t]] += e_val[plan.t_e[t]] * a_val[plan.t_a[t]]
    for a in range(na):
        a_val[a] = a_new[a]
    core, width = qc.shape
    # M = F Q̄ = Q̄ + E Q̄ (row operations within a block), then F Q̄ Fᵀ = (F Mᵀ)ᵀ = F Mᵀ
    # (symmetric): Mᵀ by blocks, and the same row operations on it
    for i in range(core):
        for j in range(width):
            qm[i, j] = qc[i, j]
    _rows_e(plan, e_row, e_col, e_val, qc, qm)
    for i in range(core):
        b = plan.block_of[i]
        li = plan.local[i]
        for j in range(plan.block_len[b]):
            qc[i, j] = qm[plan.blocks[b, j], li]
    for i in range(core):
        for j in range(width):
            qm[i, j] = qc[i, j]
    _rows_e(plan, e_row, e_col, e_val, qm, qc)
    for q in range(plan.q_flat.shape[0]):
        flat = plan.q_flat[q]
        qc[plan.q_row[q], plan.q_local[q]] += qbuf[flat]
        qbuf[flat] = 0.0


@numba.njit(cache=True)
def _flush(
    plan: DecimationPlan,
    first: int,
    a_val: FloatArray,
    qc: FloatArray,
    p: FloatArray,
    ep: FloatArray,
    mt: FloatArray,
    me_t: FloatArray,
) -> None:
    """P ← Φ P Φᵀ + Q̄ (in place), then Φ ← I and Q̄ ← 0 (see :func:`_accumulate`)."""
    _propagate_covariance(plan.a_row, plan.a_col, a_val, first, p, ep, mt, me_t)
    for i in range(qc.shape[0]):
        b = plan.block_of[i]
        for j in range(plan.block_len[b]):
            p[i, plan.blocks[b, j]] += qc[i, j]
            qc[i, j] = 0.0
    for a in range(a_val.shape[0]):
        a_val[a] = 0.0


@numba.njit(cache=True)
def run_steps_decimated(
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
    update_every: int,
    plan: DecimationPlan,
    carry: ProductForm,
) -> int:
    """:func:`kernel.run_steps` with the constraint update at the steps k with
    ``k % update_every == 0`` only (the update of :func:`kernel_large.update_into_large`).

    Parameters and records as :func:`kernel.run_steps`, and ``update_every`` (K ≥ 1),
    ``plan`` (:func:`decimation_plan` of ``km``) and ``carry`` (:func:`product_form`: the
    predictions accumulated since the last update, in and out). A step without an update
    records the prediction and a NaN NIS (the windowed NIS sum counts only the updates:
    ``limit`` is for the updates within ``window``); the divergence check on a
    non-finite position runs at every step. The product form is applied to ``p`` before
    every update, after the last sample, on a failure and, with ``store_posteriors``,
    at every step; otherwise ``p`` and ``carry`` together hold the prior of step k1.

    Returns
    -------
    The failing step, or −1.
    """
    n = km.n
    k_total = gyro.shape[0]
    p_new = np.empty((n, n))
    mu = np.empty(km.adapt_trnn.shape[0])
    u_work = _update_work(km.n, km.m, km.flat_index.shape[0], km.bg_cols.shape[0])
    p_work = _predict_work(km.n, km.core, km.e_row.shape[0])
    lbuf = np.empty(BLOCK_ROWS * km.m)
    tbuf = np.empty(BLOCK_ROWS * max(km.n, km.m))
    pbuf = np.empty(km.n * km.n)
    # the product form: Φ − I, Q̄ by blocks, and their work arrays
    width = plan.blocks.shape[1]
    a_val = carry.a_val
    qc = carry.qc
    a_new = np.empty(plan.a_row.shape[0])
    qm = np.empty((km.core, width))
    qbuf = np.zeros(n * n)
    c_unit = np.empty((km.nu, 3, 3))
    phi_a = np.empty((km.nu, 3))
    phi_g = np.empty((km.nb, 3))
    first = 3 * km.nu
    pending = carry.pending[0] == 1
    window_sum = status[0]
    status[1] = 0.0
    for k in range(k0, k1):
        update = k % update_every == 0
        if pending and (update or store_posteriors):
            _flush(plan, first, a_val, qc, p, p_work.ep, p_work.mt, p_work.me_t)
            pending = False
        nis = math.nan
        if update:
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
        if (update and not math.isfinite(nis)) or not finite:
            if pending:
                _flush(plan, first, a_val, qc, p, p_work.ep, p_work.mt, p_work.me_t)
            carry.pending[0] = 0
            status[0] = window_sum
            status[1] = FAILED_NOT_FINITE
            return k
        old = rec_nis[k - window] if k >= window else 0.0
        if not math.isfinite(old):
            old = 0.0
        if update:
            window_sum += nis - old
        else:
            window_sum -= old
        if update and k >= window and window_sum > limit:
            carry.pending[0] = 0  # flushed before the update
            status[0] = window_sum
            status[1] = FAILED_WINDOWED_NIS
            return k
        if update:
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
            predict_state_into(
                km,
                r,
                v,
                ba,
                att,
                bg,
                accel_mid[k],
                gyro_mid[k],
                dt[k],
                p_work.e_val,
                c_unit,
                phi_a,
                phi_g,
            )
            _add_process_noise(
                km.isotropic_accel,
                km.accel_white_var,
                km.accel_gm_var,
                km.accel_rw_var,
                km.gyro_alignment,
                km.gyro_white_var,
                km.gyro_gm_var,
                km.gyro_rw_var,
                km.noise_all,
                c_unit,
                phi_a,
                phi_g,
                dt[k],
                qbuf.reshape((n, n)),
            )
            _accumulate(plan, km.e_row, km.e_col, p_work.e_val, a_val, a_new, qc, qm, qbuf)
            pending = True
            if k % 1000 == 999:
                _orthonormalise(att)
    if pending and k1 >= k_total:
        _flush(plan, first, a_val, qc, p, p_work.ep, p_work.mt, p_work.me_t)
        pending = False
    carry.pending[0] = 1 if pending else 0
    status[0] = window_sum
    return -1
