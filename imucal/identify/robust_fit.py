"""The robust least squares of :mod:`imucal.identify.joint`: a soft-L1 Levenberg-Marquardt
on the normal equations, the residual statistics that turn its information into a 1σ
(robust RMS, integrated autocorrelation time), and the subsampling of the motion windows.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

#: Robust loss of the fit (outliers): soft L1 with this scale, in whitened units.
ROBUST_SCALE = 3.0


def _subsample(windows: list[tuple[int, int]], n_max: int) -> tuple[IntArray, IntArray]:
    total = sum(e - s for s, e in windows)
    step = max(int(np.ceil(total / n_max)), 1)
    idx: list[IntArray] = []
    win: list[IntArray] = []
    for w, (s, e) in enumerate(windows):
        k = np.arange(s, e, step, dtype=np.int64)
        idx.append(k)
        win.append(np.full(k.size, w, dtype=np.int64))
    return np.concatenate(idx), np.concatenate(win)


def _robust_rms(r: FloatArray) -> float:
    return float(1.4826 * np.median(np.abs(r - np.median(r)))) if r.size else 0.0


def _correlation_factor(r: FloatArray, n_channels: int, max_lag: int = 200) -> float:
    """Integrated autocorrelation time of a residual series (channels stacked)."""
    if r.size < 20:
        return 1.0
    per = r.reshape(n_channels, -1)
    total = 1.0
    rhos = []
    for ch in per:
        ch = ch - ch.mean()
        var = float(ch @ ch)
        if var <= 0.0:
            continue
        tau = 1.0
        for lag in range(1, min(max_lag, ch.size // 4)):
            rho = float(ch[:-lag] @ ch[lag:]) / var
            if rho < 0.05:
                break
            tau += 2.0 * rho
        rhos.append(tau)
    if rhos:
        total = float(np.mean(rhos))
    return max(total, 1.0)


def _soft_l1_cost(r: FloatArray) -> float:
    z = (r / ROBUST_SCALE) ** 2
    return float(np.sum(2.0 * ROBUST_SCALE**2 * (np.sqrt(1.0 + z) - 1.0)))


def _weighted_normal(r: FloatArray, jac: FloatArray) -> tuple[FloatArray, FloatArray]:
    """JᵀWJ and JᵀWr with the soft-L1 weights w = (1 + (r/c)²)^(-1/2) (IRLS)."""
    w = 1.0 / np.sqrt(1.0 + (r / ROBUST_SCALE) ** 2)
    wj = jac * w[:, None]
    return jac.T @ wj, wj.T @ r


def levenberg_marquardt(
    fun: Callable[[FloatArray], FloatArray],
    jac: Callable[[FloatArray], FloatArray],
    x0: FloatArray,
    max_iter: int = 100,
    tol: float = 1e-9,
) -> tuple[FloatArray, FloatArray]:
    """Robust (soft-L1, scale :data:`ROBUST_SCALE`) Levenberg-Marquardt on the normal
    equations. Returns the solution and the final JᵀWJ (the Gauss-Newton information)."""
    x = x0.astype(np.float64).copy()
    r = fun(x)
    cost = _soft_l1_cost(r)
    lam = 1e-3
    info = np.eye(x.size)
    for _ in range(max_iter):
        j = jac(x)
        info, grad = _weighted_normal(r, j)
        improved = False
        for _ in range(20):
            damp = info + lam * np.diag(np.maximum(np.diag(info), 1e-12))
            try:
                step = -np.linalg.solve(damp, grad)
            except np.linalg.LinAlgError:
                lam *= 10.0
                continue
            x_new = x + step
            r_new = fun(x_new)
            cost_new = _soft_l1_cost(r_new)
            if np.isfinite(cost_new) and cost_new <= cost:
                improved = True
                break
            lam *= 4.0
        if not improved:
            break
        done = cost - cost_new <= tol * max(cost, 1e-300) or np.linalg.norm(step) <= tol * (
            1.0 + np.linalg.norm(x)
        )
        x, r, cost = x_new, r_new, cost_new
        lam = max(lam / 3.0, 1e-12)
        if done:
            break
    info, _ = _weighted_normal(r, jac(x))
    return x, info
