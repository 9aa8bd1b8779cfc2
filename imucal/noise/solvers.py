"""The noise fit's own solvers: Lawson-Hanson NNLS (one problem, or a stack of them) and a
bounded Levenberg-Marquardt; tested against :mod:`scipy.optimize`
(``tests/test_noise_model_solver.py``)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]


def _nnls(a: FloatArray, b: FloatArray, max_iter: int) -> FloatArray:
    """Non-negative least squares, min ‖a x − b‖ with x ≥ 0 (Lawson & Hanson 1974,
    the active-set algorithm of :func:`scipy.optimize.nnls`), for the few columns of a
    noise model. Shapes: a (T, n), b (T,); returns x (n,)."""
    n = a.shape[1]
    x = np.zeros(n)
    passive = np.zeros(n, dtype=bool)
    tol = 10.0 * np.finfo(np.float64).eps * float(np.abs(a).sum(axis=0).max()) * max(a.shape)
    # the subproblems by their normal equations (a few columns of unit norm: cheap, and
    # accurate enough for a start that the nonlinear fit refines)
    ata, atb = a.T @ a, a.T @ b
    w = atb.copy()
    iterations = 0
    while not passive.all() and float(np.max(np.where(passive, -np.inf, w))) > tol:
        passive[int(np.argmax(np.where(passive, -np.inf, w)))] = True
        while True:
            s = np.zeros(n)
            sub = ata[np.ix_(passive, passive)]
            try:
                s[passive] = np.linalg.solve(sub, atb[passive])
            except np.linalg.LinAlgError:
                s[passive] = np.linalg.lstsq(a[:, passive], b, rcond=None)[0]
            iterations += 1
            if bool(np.all(s[passive] > 0.0)) or iterations >= max_iter:
                break
            shrink = passive & (s <= 0.0)
            alpha = float(np.min(x[shrink] / (x[shrink] - s[shrink])))
            x = x + alpha * (s - x)
            passive &= x > tol
            x[~passive] = 0.0
        x = np.where(passive, np.maximum(s, 0.0), 0.0)
        if iterations >= max_iter:
            break
        w = atb - ata @ x
    return x


def _nnls_stack(a: FloatArray, b: FloatArray, max_iter: int) -> FloatArray:
    """:func:`_nnls` of G problems at once: a (G, T, n), b (T,) -> x (G, n). The same
    steps per problem, with the subproblems' normal equations solved as one stack (the
    columns outside a problem's passive set replaced by identity rows)."""
    g_count, _, n = a.shape
    ata = np.einsum("gti,gtj->gij", a, a)
    atb = np.einsum("gti,t->gi", a, b)
    tol = 10.0 * np.finfo(np.float64).eps * np.abs(a).sum(axis=1).max(axis=1) * max(a.shape[1:])
    x = np.zeros((g_count, n))
    passive = np.zeros((g_count, n), dtype=bool)
    w = atb.copy()
    iterations = np.zeros(g_count, dtype=np.int64)
    running = np.ones(g_count, dtype=bool)
    eye = np.eye(n, dtype=bool)
    rows = np.arange(g_count)
    while True:
        candidate = np.where(passive, -np.inf, w)
        best = np.argmax(candidate, axis=1)
        running &= ~passive.all(axis=1) & (candidate[rows, best] > tol)
        running &= iterations < max_iter
        if not running.any():
            break
        passive[running, best[running]] = True
        inner = running.copy()
        s = np.zeros((g_count, n))
        while inner.any():
            both = passive[:, :, None] & passive[:, None, :]
            m = np.where(both, ata, 0.0) + np.where(~passive[:, :, None] & eye, 1.0, 0.0)
            rhs = np.where(passive, atb, 0.0)[:, :, None]
            s = np.where(passive, np.linalg.solve(m, rhs)[:, :, 0], 0.0)
            iterations[inner] += 1
            ok = np.all(~passive | (s > 0.0), axis=1)
            step = inner & ~ok & (iterations < max_iter)
            finished = inner & ~step
            x[finished] = np.where(passive[finished], np.maximum(s[finished], 0.0), 0.0)
            if step.any():
                shrink = step[:, None] & passive & (s <= 0.0)
                ratio = np.where(shrink, x / np.where(shrink, x - s, 1.0), np.inf)
                alpha = ratio.min(axis=1)
                x[step] = x[step] + alpha[step, None] * (s[step] - x[step])
                passive[step] &= x[step] > tol[step, None]
                x[step] = np.where(passive[step], x[step], 0.0)
            inner = step
        w = atb - np.einsum("gij,gj->gi", ata, x)
    return x


@dataclass(frozen=True)
class _Solution:
    x: FloatArray  # the parameters
    fun: FloatArray  # residuals there
    jac: FloatArray  # Jacobian there


def _box_least_squares(
    fun: Callable[[FloatArray], FloatArray],
    jac: Callable[[FloatArray], FloatArray],
    x0: FloatArray,
    lower: FloatArray,
    upper: FloatArray,
    *,
    max_nfev: int = 400,
    tol: float = 1e-8,
) -> _Solution:
    """min ½‖fun(x)‖² for lower ≤ x ≤ upper: Levenberg-Marquardt with Marquardt's
    diagonal scaling, each step projected onto the box and variables held at a bound
    while the gradient pushes them out of it. Stops as :func:`scipy.optimize.least_squares`
    does with ``ftol = xtol = gtol = tol``: the cost falls by less than ``tol`` of itself,
    the step is below ``tol`` of the parameters, or the projected gradient vanishes.
    Dozens of times cheaper than scipy's general trust-region code for the 2-9 parameters
    and ~20 residuals of a noise model (the fit's time is that code's overhead)."""
    x = np.clip(np.asarray(x0, dtype=np.float64), lower, upper)
    r = fun(x)
    cost = float(r @ r)
    j = jac(x)
    lam = -1.0
    nfev = 1
    while nfev < max_nfev:
        g = j.T @ r
        held = ((x <= lower) & (g > 0.0)) | ((x >= upper) & (g < 0.0))
        free = ~held
        if not free.any() or float(np.max(np.abs(g[free]))) <= tol * max(cost, 1e-300):
            break
        jf = j[:, free]
        h = jf.T @ jf
        d = np.maximum(np.diag(h), 1e-12 * max(float(np.max(np.diag(h))), 1e-300))
        if lam < 0.0:
            lam = 1e-3
        accepted = False
        while nfev < max_nfev:
            step = np.zeros_like(x)
            try:
                step[free] = np.linalg.solve(h + lam * np.diag(d), -g[free])
            except np.linalg.LinAlgError:
                lam *= 10.0
                continue
            x_new = np.clip(x + step, lower, upper)
            r_new = fun(x_new)
            nfev += 1
            cost_new = float(r_new @ r_new)
            if cost_new < cost:
                accepted = True
                break
            lam *= 10.0
            if lam > 1e16:
                break
        if not accepted:
            break
        moved = float(np.linalg.norm(x_new - x))
        fell = cost - cost_new
        x, r = x_new, r_new
        cost = cost_new
        j = jac(x)
        lam = max(lam / 10.0, 1e-12)
        if fell < tol * cost or moved < tol * (tol + float(np.linalg.norm(x))):
            break
    return _Solution(x, r, j)
