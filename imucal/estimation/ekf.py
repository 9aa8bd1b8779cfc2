"""One EKF constraint update: adaptive Q_u, Cholesky solves, Joseph-form covariance.

The update at step k, with innovations ν = 0 − h(x̂⁻) and U = H P⁻:

1. ``S = U Hᵀ + R`` with R from :mod:`observations` (diagonal + gyro-noise term).
2. **Adaptive Q_u** (paper §3.3 after Choukroun et al. 2006): per body i with u
   consistency rows, the innovation covariance of those rows is modelled as
   ``S_i(μ) = L_i + μ N_i`` where ``L_i`` is the part without Q_u and ``N_i = H_u Iᵀ H_uᵀ``
   (Q_u = μ I on the body's u states). The Frobenius fit of ``ν_i ν_iᵀ`` gives
   ``μ_i = tr((ν_i ν_iᵀ − L_i) N_i) / tr(N_i N_i)``, clipped at 0 (eq. 40), and
   ``P⁻ += μ_i I`` on those states (eq. 46). The paper's eq. 39 prints the roles of
   N₁ and L₁ swapped; this is the least-squares solution of eq. 36 as derived in
   Choukroun et al. (2006).
3. Cholesky of S (LAPACK ``potrf``), one triangular solve for both the gain and the
   innovation: ``Kᵀ = S⁻¹ U`` and ``s = S⁻¹ ν``; NIS = νᵀ s.
4. ``δx = K ν = Uᵀ s``, injected into the nominal state.
5. Covariance in Joseph form ``P = (I − KH) P (I − KH)ᵀ + K R Kᵀ``, evaluated in its
   expanded (algebraically identical, for any K) form
   ``P − K U − (K U)ᵀ + K S Kᵀ``, then symmetrised. Like the product form it is
   stationary in K at the optimal gain, so round-off in K enters only to second order,
   and it costs 2 m n² + m² n instead of 2 n³.

No matrix is inverted.
"""

from __future__ import annotations

import contextlib
import ctypes
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt
from scipy.linalg import lapack

from imucal.estimation.observations import ObservationModel, evaluate
from imucal.estimation.state import NominalState, inject

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class UpdateResult:
    """Outcome of one update.

    Attributes
    ----------
    covariance
        Shape (n, n), posterior P.
    nis
        Normalised innovation squared νᵀ S⁻¹ ν (``nan`` if S was not positive definite).
    mu
        Shape (len(model.adapt_bodies),), the adapted Q_u factors μ_i (m²).
    innovation
        Shape (m,), ν.
    innovation_cov
        Shape (m, m), S (including the adapted Q_u and R).
    measurement_var
        Shape (m,), the diagonal of the nominal R.
    """

    covariance: FloatArray
    nis: float
    mu: FloatArray
    innovation: FloatArray
    innovation_cov: FloatArray
    measurement_var: FloatArray | None = None


def measurement_noise(model: ObservationModel, hmat: FloatArray) -> FloatArray:
    """R = diag(row deviations²) + H_bω Σ_ω H_bωᵀ, shape (m, m)."""
    hbg = hmat[:, model.bg_cols]
    r: FloatArray = (hbg * model.gyro_var) @ hbg.T
    r.flat[:: model.rows + 1] += model.row_var
    return r


def adaptive_factors(model: ObservationModel, nu: FloatArray, s: FloatArray) -> FloatArray:
    """μ_i = max(0, tr((ν_i ν_iᵀ − L_i) N_i) / tr(N_i N_i)) per adapted body (m²).

    Parameters
    ----------
    model
        Observation structure (consistency rows, N_i).
    nu
        Shape (m,), innovations.
    s
        Shape (m, m), innovation covariance without Q_u (its consistency block is L).
    """
    rows = model.consistency_rows
    nu_c = nu[rows]
    quad = model.adapt_indicator @ (nu_c * (model.adapt_n @ nu_c))
    lin = model.adapt_indicator @ np.sum(s[rows, rows] * model.adapt_n, axis=1)
    mu: FloatArray = np.maximum((quad - lin) / model.adapt_trnn, 0.0)
    return mu


def update(
    model: ObservationModel,
    state: NominalState,
    covariance: FloatArray,
    gyro: FloatArray,
    *,
    adaptive: bool,
    gyro_jacobian: FloatArray | None = None,
    matching: NoiseMatching | None = None,
) -> UpdateResult:
    """Apply all constraints at one step (state modified in place).

    Parameters
    ----------
    model
        Observation structure.
    state
        Nominal (prior) state; corrected in place.
    covariance
        Shape (n, n), prior P⁻ (not modified).
    gyro
        Shape (nb, 3), measured rates of the bodies' gyroscopes at this step, rad/s.
    adaptive
        Adapt Q_u (only where the model has consistency rows).
    gyro_jacobian
        Shape (nb, 3), the rate for the velocity rows' u-Jacobian (see
        :func:`observations.evaluate`); default ``gyro``.
    matching
        Covariance matching of R (:func:`match_noise`, applied first); its ε is added to
        R's diagonal. Default: the nominal R.
    """
    h, hmat = evaluate(model, state, gyro, gyro_jacobian)
    nu = -h
    p = covariance
    u = hmat @ p
    s = u @ hmat.T
    rmat = measurement_noise(model, hmat)
    r_diag = np.diag(rmat).copy()
    if matching is not None:
        if matching.alpha > 0.0:
            match_noise(model, nu, np.diag(s).copy(), r_diag, matching)
        rmat.flat[:: model.rows + 1] += matching.extra
    s += rmat
    mu = np.zeros(len(model.adapt_bodies))
    if adaptive and model.adapt_bodies:
        mu = adaptive_factors(model, nu, s)
        if np.any(mu > 0.0):
            p = p.copy()
            for i, cols in enumerate(model.adapt_cols):
                if mu[i] <= 0.0:
                    continue
                p[cols, cols] += mu[i]
                hu = hmat[:, cols]
                u[:, cols] += mu[i] * hu
                s += mu[i] * (hu @ hu.T)
    chol, info = lapack.dpotrf(s, lower=0, clean=0)
    if info != 0:
        return UpdateResult(
            covariance=p,
            nis=float("nan"),
            mu=mu,
            innovation=nu,
            innovation_cov=s,
            measurement_var=r_diag,
        )
    n = p.shape[0]
    rhs = np.empty((u.shape[0], n + 1), order="F")
    rhs[:, :n] = u
    rhs[:, n] = nu
    z, info = lapack.dpotrs(chol, rhs, lower=0, overwrite_b=1)
    kt = z[:, :n]
    sol = z[:, n]
    nis = float(nu @ sol)
    dx = u.T @ sol
    inject(state, model.layout, dx)
    ku = kt.T @ u
    ksk = (kt.T @ s) @ kt
    p_new = p - ku
    p_new -= ku.T
    p_new += ksk
    p_new += p_new.T
    p_new *= 0.5
    return UpdateResult(
        covariance=p_new,
        nis=nis,
        mu=mu,
        innovation=nu,
        innovation_cov=s,
        measurement_var=r_diag,
    )


#: A held burst variance below this fraction of its group's nominal R is dropped.
HELD_NEGLIGIBLE = 0.01


@dataclass
class NoiseMatching:
    """State of the covariance matching of the constraints' R (see :func:`match_noise`).

    Attributes
    ----------
    extra
        Shape (m,), ε_i, the variance added to row i's R (its group's ε_g).
    match
        Shape (5, m), the running state per row: the slow and the fast average of
        ``ν_i² − (H P⁻ Hᵀ)_ii`` (units of R_ii), the slow and the fast average of
        ``ν_i² / (H P⁻ Hᵀ + R)_ii`` (1 for a consistent filter), and the variance held
        since the last significant burst of the row's group (units of R_ii).
    alpha
        Forgetting factor of the slow average per step (Δt / time constant); 0: R held.
    cap
        Shape (m,), the largest ε of each row (units of R_ii).
    alpha_fast
        Forgetting factor of the fast average (bursts); 0: no burst detection.
    threshold
        Shape (2, groups): the level of the slow and of the fast group average of the
        normalised squared innovations above which R is significantly too small.
    """

    extra: FloatArray
    match: FloatArray
    alpha: float
    cap: FloatArray
    alpha_fast: float
    threshold: FloatArray


def match_noise(
    model: ObservationModel,
    innovation: FloatArray,
    predicted: FloatArray,
    r_diag: FloatArray,
    matching: NoiseMatching,
) -> None:
    """Covariance matching of the constraints' R at one update, before it is used (in place).

    The innovation of row i has variance ``(H P⁻ Hᵀ)_ii + R_ii`` for a consistent filter
    (Mehra 1970; Mohamed & Schwarz 1999), so ``q_i = ν_i² / (H P⁻ Hᵀ + R)_ii`` averages
    1 and ``sample_i = ν_i² − (H P⁻ Hᵀ)_ii`` estimates the row's measurement variance.
    Both are averaged exponentially on two time scales, slow (α) and fast (α_fast, the
    bursts of a rig: a swing, an impact); the fast ratio is taken against the slow level
    of the variance (``max(R_ii, slow average of sample_i)``), so that it detects a
    departure from it, not a steady excess. R is enlarged only where the data reject the
    nominal R: when a constraint group's mean of the averaged q exceeds its threshold
    (a one-sided χ² test of the hypothesis that R is right, see
    :func:`run.noise_threshold`). A significant slow average adds its estimate
    ``mean_g(sample_i − R_ii)`` while it stays significant; a significant fast average
    sets a held variance (the largest of the held value, the fast average's estimate
    ``mean_g(sample_i − R_ii)`` and the present sample's, since a burst starts faster
    than any average follows), which decays with the slow forgetting factor and is
    dropped below ``HELD_NEGLIGIBLE`` of the group's nominal R. Per group g the variance
    ``ε_g = clip(max(slow, held), 0, min_g cap_i)`` is added to each of its rows' R: an
    isotropic looseness of the joint, also along directions the nominal R hardly covers.
    Where R is right (simulation) the tests rarely reject and R stays nominal. The cap
    is what a constraint of that kind can physically be off by; beyond it the NIS grows
    and the divergence check stops the run (a unit that came loose is not absorbed).

    Parameters
    ----------
    model
        Observation structure (``row_group``).
    innovation
        Shape (m,), ν.
    predicted
        Shape (m,), the diagonal of H P⁻ Hᵀ.
    r_diag
        Shape (m,), the diagonal of the nominal R.
    matching
        The running state; ``match`` and ``extra`` are updated.
    """
    alpha, alpha_fast = matching.alpha, matching.alpha_fast
    match = matching.match
    nu2 = innovation * innovation
    sample = nu2 - predicted
    if alpha > 0.0:
        match[0] = (1.0 - alpha) * match[0] + alpha * sample
        match[2] = (1.0 - alpha) * match[2] + alpha * nu2 / (predicted + r_diag)
    if alpha_fast > 0.0:
        # a burst: above the slow level of the measurement variance (at least the nominal)
        ratio = nu2 / (predicted + np.maximum(r_diag, match[0]))
        match[1] = (1.0 - alpha_fast) * match[1] + alpha_fast * sample
        match[3] = (1.0 - alpha_fast) * match[3] + alpha_fast * ratio
    groups = len(model.group_names)
    g = model.row_group
    cnt = np.zeros(groups)
    np.add.at(cnt, g, 1.0)

    def group_mean(x: FloatArray) -> FloatArray:
        out = np.zeros(groups)
        np.add.at(out, g, x)
        return out / cnt

    hi = np.full(groups, np.inf)
    np.minimum.at(hi, g, matching.cap)
    slow = np.where(
        group_mean(match[2]) > matching.threshold[0],
        np.maximum(group_mean(match[0] - r_diag), 0.0),
        0.0,
    )
    held = group_mean(match[4]) * (1.0 - alpha)
    if alpha_fast > 0.0:
        burst = np.maximum(group_mean(match[1] - r_diag), group_mean(sample - r_diag))
        held = np.where(group_mean(match[3]) > matching.threshold[1], np.maximum(held, burst), held)
    held = np.minimum(held, hi)
    # decayed to a negligible part of the nominal R: gone (R back to nominal)
    held[held < HELD_NEGLIGIBLE * group_mean(r_diag)] = 0.0
    match[4] = held[g]
    matching.extra[:] = np.minimum(np.maximum(np.maximum(slow, held), 0.0), hi)[g]


def group_nis(model: ObservationModel, innovation: FloatArray, s: FloatArray) -> list[float]:
    """NIS per degree of freedom of each constraint group (for diagnostics).

    Parameters
    ----------
    model
        Observation structure (``group_names`` / ``row_group``).
    innovation
        Shape (m,), ν.
    s
        Shape (m, m), its covariance.

    Returns
    -------
    One value per ``model.group_names`` entry (``nan`` when its block is singular).
    """
    out: list[float] = []
    for g in range(len(model.group_names)):
        rows = np.nonzero(model.row_group == g)[0]
        if rows.size == 0:
            out.append(float("nan"))
            continue
        block = s[np.ix_(rows, rows)]
        chol, info = lapack.dpotrf(block, lower=0, clean=1)
        if info != 0:
            out.append(float("inf"))
            continue
        sol, _ = lapack.dpotrs(chol, innovation[rows])
        out.append(float(innovation[rows] @ sol) / rows.size)
    return out


def _openblas_handles() -> list[tuple[Callable[[], int], Callable[[int], None]]]:
    """(get, set) thread-count functions of the OpenBLAS libraries loaded by numpy/scipy."""
    handles: list[tuple[Callable[[], int], Callable[[int], None]]] = []
    try:
        with Path("/proc/self/maps").open(encoding="ascii", errors="replace") as maps:
            paths = {line.split()[-1] for line in maps if "openblas" in line.lower()}
    except OSError:
        return handles
    for path in sorted(paths):
        try:
            lib = ctypes.CDLL(path)
        except OSError:
            continue
        for get_name, set_name in (
            ("scipy_openblas_get_num_threads64_", "scipy_openblas_set_num_threads64_"),
            ("scipy_openblas_get_num_threads", "scipy_openblas_set_num_threads"),
            ("openblas_get_num_threads64_", "openblas_set_num_threads64_"),
            ("openblas_get_num_threads", "openblas_set_num_threads"),
        ):
            getter = getattr(lib, get_name, None)
            setter = getattr(lib, set_name, None)
            if getter is not None and setter is not None:
                getter.restype = ctypes.c_int
                setter.argtypes = [ctypes.c_int]
                handles.append((getter, setter))
                break
    return handles


@contextlib.contextmanager
def single_threaded_blas() -> Iterator[None]:
    """Run BLAS single-threaded inside the block (restored afterwards).

    The filter multiplies many small matrices; OpenBLAS threads cost far more than they
    save there (about 10× slower on a loaded 2-core machine). Best effort: a BLAS other
    than OpenBLAS is left alone.
    """
    handles = _openblas_handles()
    before = [get() for get, _ in handles]
    for _, set_threads in handles:
        set_threads(1)
    try:
        yield
    finally:
        for (_, set_threads), count in zip(handles, before, strict=True):
            set_threads(count)
