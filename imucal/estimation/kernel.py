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
- with S = L Lᵀ (Cholesky), W = L⁻¹ U (forward substitution); S⁻¹ ν goes through two
  vector substitutions;
- the expanded Joseph form ``P − K U − (K U)ᵀ + K S Kᵀ`` with the optimal gain
  K = Uᵀ S⁻¹ equals ``P − Uᵀ S⁻¹ U = P − Wᵀ W`` (K S Kᵀ = K U): one forward substitution
  and one n × m × n product (BLAS, through numpy.dot), symmetrised as in the reference;
- the work arrays of the update and the prediction are allocated once per
  :func:`run_steps` call (:class:`UpdateWork`, :class:`PredictWork`), not per step.

The code is split by responsibility; this module holds the step loop and re-exports
every name of the others:

- :mod:`~imucal.estimation.kernel_model`: :class:`KernelModel` and :func:`pack_model`;
- :mod:`~imucal.estimation.kernel_rotations`: 3 × 3 and rotation helpers;
- :mod:`~imucal.estimation.kernel_observe`: h(x) and H (:func:`evaluate_into`);
- :mod:`~imucal.estimation.kernel_update`: the update and the covariance matching of R;
- :mod:`~imucal.estimation.kernel_predict`: the prediction;
- :mod:`~imucal.estimation.kernel_large`: the loop for large mechanisms (BLAS and LAPACK
  in the update), chosen by :func:`steps_function`;
- :mod:`~imucal.estimation.kernel_decimated`: the loop with the constraint update every
  K-th sample (``FilterSettings.constraint_update_every`` > 1), chosen by
  :func:`steps_function`;
- here: :func:`run_steps` (update, divergence check, record, prediction per step).

The module imports numba at import time; :mod:`run` imports it lazily, inside the filter
loop, so that ``import imucal`` does not load numba. Compiled code is cached on disk
(``cache=True``): the first run on a machine compiles (tens of seconds), later runs load
the cache.
"""

from __future__ import annotations

import math
from typing import Any

import numba
import numpy as np

import imucal.estimation.kernel_cache  # noqa: F401  (numba's cache of all kernel files)
from imucal.estimation.kernel_model import (
    FloatArray,
    IntArray,
    KernelModel,
    pack_model,
)
from imucal.estimation.kernel_observe import evaluate_into
from imucal.estimation.kernel_predict import (
    PredictWork,
    _predict_work,
    predict_into,
    predict_work,
)
from imucal.estimation.kernel_rotations import (
    _copy3,
    _exp_so3,
    _matmul3,
    _matrix_to_quat,
    _matrix_to_rotvec,
    _matvec,
    _quat_to_matrix,
    _rodrigues,
    _sinc,
    _skew,
)
from imucal.estimation.kernel_update import (
    _HELD_NEGLIGIBLE,
    UpdateWork,
    _forward_solve,
    _inject,
    _update_work,
    adapt_noise_scale,
    update_into,
    update_work,
)

#: Failure kinds written to ``status[1]`` by :func:`run_steps`.
FAILED_NOT_FINITE = 1
FAILED_WINDOWED_NIS = 2


@numba.njit(cache=True)
def _orthonormalise(att: FloatArray) -> None:
    """Attitudes through their quaternions (quat_to_matrix(matrix_to_quat(att)))."""
    q = np.empty(4)
    out = np.empty((3, 3))
    for b in range(att.shape[0]):
        _matrix_to_quat(att[b], q)
        _quat_to_matrix(q, out)
        _copy3(out, att[b])


@numba.njit(cache=True)
def _project_vectors(
    u_dims: IntArray,
    u_basis: FloatArray,
    u_index: IntArray,
    u: FloatArray,
    p: FloatArray,
    reference: FloatArray,
    bound: float,
    clipped: IntArray,
) -> None:
    """state.project_vectors: keep each u within ``bound`` of its reference (in place).

    ``u_dims``, ``u_basis`` and ``u_index`` are the :class:`KernelModel` fields.
    """
    coords = np.zeros(3)
    for v in range(u.shape[0]):
        dims = u_dims[v]
        if dims == 0:
            continue
        norm2 = 0.0
        for j in range(dims):
            acc = 0.0
            for q in range(3):
                acc += u_basis[v, q, j] * (u[v, q] - reference[v, q])
            coords[j] = acc
            norm2 += acc * acc
        norm = math.sqrt(norm2)
        if norm <= bound:
            continue
        f = bound / norm - 1.0
        for q in range(3):
            acc = 0.0
            for j in range(dims):
                acc += u_basis[v, q, j] * (coords[j] * f)
            u[v, q] += acc
        clipped[v] += 1
        for j in range(dims):
            col = u_index[v, j]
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
    u_work = _update_work(km.n, km.m, km.flat_index.shape[0], km.bg_cols.shape[0])
    p_work = _predict_work(km.n, km.core, km.e_row.shape[0])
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


#: From this many error states and :data:`LARGE_MIN_ROWS` constraint rows on,
#: :func:`steps_function` chooses the large-mechanism loop
#: (:func:`imucal.estimation.kernel_large.run_steps_large`, BLAS and LAPACK in the
#: update): the pendulum has 60 states (KF1), a chain of four bodies 124 and 70 rows,
#: where the large loop is already 1.15–1.24× faster; the real KUKA arm (112 states, 48
#: rows: one unit per body) gains nothing from it and keeps the small loop
#: (docs/estimate.md, "Speed").
LARGE_MIN_STATES = 100
#: See :data:`LARGE_MIN_STATES`.
LARGE_MIN_ROWS = 64


def steps_function(n: int, m: int, update_every: int = 1) -> Any:
    """The compiled loop for a model of ``n`` error states and ``m`` constraint rows,
    with :func:`run_steps`'s parameters: :func:`run_steps`, or from
    :data:`LARGE_MIN_STATES` states and :data:`LARGE_MIN_ROWS` rows on
    :func:`imucal.estimation.kernel_large.run_steps_large` (imported, and compiled, only
    then: numba compiles a function's whole call tree at its first call, so the large
    loop's BLAS and LAPACK code stays out of the small mechanisms' first run).

    With the constraint update every ``update_every`` > 1 samples, whatever the size:
    :func:`imucal.estimation.kernel_decimated.run_steps_decimated`, which takes two more
    parameters (``update_every`` and the model's
    :func:`~imucal.estimation.kernel_decimated.decimation_plan`)."""
    if update_every > 1:
        from imucal.estimation.kernel_decimated import run_steps_decimated

        return run_steps_decimated
    if n < LARGE_MIN_STATES or m < LARGE_MIN_ROWS:
        return run_steps
    from imucal.estimation.kernel_large import run_steps_large

    return run_steps_large


#: Every name importable from here (most live in the kernel_* modules, see the notes).
__all__ = [
    "FAILED_NOT_FINITE",
    "FAILED_WINDOWED_NIS",
    "LARGE_MIN_ROWS",
    "LARGE_MIN_STATES",
    "_HELD_NEGLIGIBLE",
    "FloatArray",
    "IntArray",
    "KernelModel",
    "PredictWork",
    "UpdateWork",
    "_exp_so3",
    "_forward_solve",
    "_inject",
    "_matmul3",
    "_matrix_to_quat",
    "_matrix_to_rotvec",
    "_matvec",
    "_orthonormalise",
    "_project_vectors",
    "_quat_to_matrix",
    "_rodrigues",
    "_sinc",
    "_skew",
    "adapt_noise_scale",
    "evaluate_into",
    "pack_model",
    "predict_into",
    "predict_work",
    "run_steps",
    "steps_function",
    "update_into",
    "update_work",
]
