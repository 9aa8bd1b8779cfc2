"""The weighted log-misfit problem of one axis' Allan variance and the fit of one set of
terms: linear starts over a τc grid, then a bounded Levenberg-Marquardt."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from imucal.noise.solvers import _box_least_squares, _nnls, _nnls_stack
from imucal.noise.terms import GM_TERMS, gauss_markov_avar_discrete, ieee_shape

FloatArray = npt.NDArray[np.float64]


@dataclass
class _Problem:
    tau: FloatArray
    target: FloatArray  # bias-corrected log AVAR
    scale: FloatArray  # standard deviation of log AVAR
    dt_s: float
    tau_c_bounds: tuple[float, float]
    avar: FloatArray  # the estimates themselves, unit²
    edf: FloatArray  # their degrees of freedom
    #: IEEE-term columns (they do not depend on θ), computed once; Gauss-Markov columns
    #: of the start grid's correlation times (the same for every model), likewise
    _shapes: dict[str, FloatArray] = field(default_factory=dict)
    _gm_grid: dict[float, FloatArray] = field(default_factory=dict)
    #: fits already made from the default start: names -> (θ, χ², Jacobian); the
    #: selection asks for the same model several times (forward, backward, repair)
    _fits: dict[tuple[str, ...], tuple[FloatArray, float, FloatArray]] = field(default_factory=dict)

    def shape(self, name: str) -> FloatArray:
        """AVAR per unit squared coefficient of an IEEE term, shape (T,)."""
        column = self._shapes.get(name)
        if column is None:
            column = self._shapes[name] = ieee_shape(name, self.tau)
        return column

    def gm_column(self, tau_c: float, *, keep: bool = False) -> FloatArray:
        """AVAR of a unit-σ Gauss-Markov process of correlation time ``tau_c``, shape
        (T,); ``keep``: remember it (the start grid's values recur in every model)."""
        column = self._gm_grid.get(tau_c)
        if column is None:
            column = gauss_markov_avar_discrete(self.tau, 1.0, tau_c, self.dt_s)
            if keep:
                self._gm_grid[tau_c] = column
        return column

    def columns(
        self, names: Sequence[str], tau_c: float | Sequence[float] | None, *, keep: bool = False
    ) -> FloatArray:
        """AVAR per unit squared coefficient of each term, shape (T, len(names)); the
        Gauss-Markov terms take the correlation times ``tau_c`` in order."""
        if tau_c is None:
            tcs: list[float] = []
        elif isinstance(tau_c, (int, float)):
            tcs = [float(tau_c)]
        else:
            tcs = [float(t) for t in tau_c]
        cols = []
        k = 0
        for name in names:
            if name in GM_TERMS:
                cols.append(self.gm_column(tcs[k], keep=keep))
                k += 1
            else:
                cols.append(self.shape(name))
        return np.column_stack(cols) if cols else np.zeros((self.tau.size, 0))

    def model(self, names: Sequence[str], theta: FloatArray) -> FloatArray:
        coef = np.exp(theta[: len(names)])
        tau_cs = [float(v) for v in np.exp(theta[len(names) :])]
        return np.asarray(self.columns(names, tau_cs) @ coef)

    def residual(self, names: Sequence[str], theta: FloatArray) -> FloatArray:
        model = np.maximum(self.model(names, theta), 1e-300)
        return np.asarray((np.log(model) - self.target) / self.scale)

    def jacobian(self, names: Sequence[str], theta: FloatArray) -> FloatArray:
        """d residual / d θ, shape (T, len(θ)): analytic in the log coefficients
        (coef·column / model), a central difference of the Gauss-Markov column in
        log τc (step 1e-6: truncation ~1e-12, rounding ~1e-10 relative)."""
        n = len(names)
        coef = np.exp(theta[:n])
        tau_cs = [float(v) for v in np.exp(theta[n:])]
        cols = self.columns(names, tau_cs)
        model = np.maximum(cols @ coef, 1e-300)
        weight = 1.0 / (model * self.scale)
        jac = np.empty((self.tau.size, len(theta)))
        jac[:, :n] = cols * coef * weight[:, None]
        gm_index = [i for i, name in enumerate(names) if name in GM_TERMS]
        step = 1e-6
        for k, i in enumerate(gm_index):
            up = gauss_markov_avar_discrete(self.tau, 1.0, tau_cs[k] * math.exp(step), self.dt_s)
            down = gauss_markov_avar_discrete(self.tau, 1.0, tau_cs[k] * math.exp(-step), self.dt_s)
            jac[:, n + k] = coef[i] * (up - down) / (2.0 * step) * weight
        return jac


def _n_gm(names: Sequence[str]) -> int:
    return sum(1 for n in names if n in GM_TERMS)


def _linear_start(
    problem: _Problem, names: Sequence[str], tau_c: Sequence[float] | None
) -> tuple[FloatArray, float]:
    """NNLS in relative error for fixed τc: coefficients (squared) and its χ²."""
    a = problem.columns(names, tau_c, keep=True)
    level = np.exp(problem.target)
    weight = 1.0 / (problem.scale * level)
    design = a * weight[:, None]
    # The columns span many decades (quantization ~1/τ² against ramp ~τ²): scaled to
    # unit norm (the same NNLS solution, coefficients rescaled) the active-set
    # solver converges instead of running out of iterations.
    norms = np.linalg.norm(design, axis=0)
    norms[norms == 0.0] = 1.0
    scaled = _nnls(design / norms, weight * level, 50 * max(1, design.shape[1]))
    coef = scaled / norms
    model = a @ coef
    chi2 = float(
        np.sum(((np.log(np.maximum(model, 1e-300)) - problem.target) / problem.scale) ** 2)
    )
    return coef, chi2


def _linear_starts(
    problem: _Problem, names: Sequence[str], grid: Sequence[tuple[float, ...]]
) -> tuple[FloatArray, FloatArray]:
    """:func:`_linear_start` at every correlation time(s) of ``grid`` at once:
    coefficients (G, n) and χ² (G,)."""
    a = np.stack([problem.columns(names, tau_cs, keep=True) for tau_cs in grid])
    level = np.exp(problem.target)
    weight = 1.0 / (problem.scale * level)
    design = a * weight[None, :, None]
    norms = np.linalg.norm(design, axis=1)
    norms[norms == 0.0] = 1.0
    try:
        scaled = _nnls_stack(design / norms[:, None, :], weight * level, 50 * max(1, a.shape[2]))
    except np.linalg.LinAlgError:  # a singular subproblem: one at a time, by least squares
        pairs = [_linear_start(problem, names, tau_cs) for tau_cs in grid]
        return np.array([p[0] for p in pairs]), np.array([p[1] for p in pairs])
    coef = scaled / norms
    model = np.einsum("gtn,gn->gt", a, coef)
    chi2 = np.sum(((np.log(np.maximum(model, 1e-300)) - problem.target) / problem.scale) ** 2, 1)
    return coef, chi2


def _tau_c_grid(problem: _Problem, n_gm: int) -> list[tuple[float, ...]]:
    """Start values of the correlation times: a log grid, increasing for several."""
    if n_gm == 0:
        return [()]
    if n_gm == 1:
        return [(float(t),) for t in np.geomspace(*problem.tau_c_bounds, 25)]
    grid = np.geomspace(*problem.tau_c_bounds, 12)
    return [(float(a), float(b)) for i, a in enumerate(grid) for b in grid[i + 2 :]]


def _fit(
    problem: _Problem, names: Sequence[str], start: dict[str, float] | None = None
) -> tuple[FloatArray, float, FloatArray]:
    """Fit the active ``names``; returns θ (log coef², then log τc of each Gauss-Markov
    term in order), χ², Jacobian."""
    names = list(names)
    key = tuple(names)
    if start is None and key in problem._fits:
        return problem._fits[key]
    cache = start is None
    gm_names = [n for n in names if n in GM_TERMS]
    floor = float(np.exp(problem.target).min()) * 1e-6
    if start is None:
        grid = _tau_c_grid(problem, len(gm_names))
        coefs, chi2s = _linear_starts(problem, names, grid)
        i_best = int(np.argmin(chi2s))  # the first of equal minima, as a loop would
        coef, tau_c0 = coefs[i_best], grid[i_best]
        start = {}
        for name, c, col in zip(names, coef, problem.columns(names, tau_c0).T, strict=True):
            start[name] = max(float(c), floor / float(col.max()))
        for name, tc in zip(gm_names, tau_c0, strict=True):
            start[f"tau_c:{name}"] = tc
    # each squared coefficient between "1e-12 of the smallest variance" and "1e3 times the
    # largest one" wherever the term peaks: keeps exp() finite without constraining fits
    v_min, v_max = float(np.exp(problem.target).min()), float(np.exp(problem.target).max())
    mid = math.sqrt(problem.tau_c_bounds[0] * problem.tau_c_bounds[1])
    ref_tcs = [start.get(f"tau_c:{n}", mid) for n in gm_names]
    lower, upper, theta0 = [], [], []
    for name, col in zip(names, problem.columns(names, ref_tcs).T, strict=True):
        lo_t = math.log(v_min * 1e-12 / float(col.max()))
        hi_t = math.log(v_max * 1e3 / float(col.max()))
        lower.append(lo_t)
        upper.append(hi_t)
        value = start[name]
        guess = math.log(value) if value > 0 and math.isfinite(value) else lo_t + 1.0
        theta0.append(min(max(guess, lo_t + 1e-6), hi_t - 1e-6))
    lo, hi = problem.tau_c_bounds
    for tc in ref_tcs:
        theta0.append(math.log(min(max(tc, lo * 1.0001), hi * 0.9999)))
        lower.append(math.log(lo))
        upper.append(math.log(hi))
    lower_a, upper_a = np.array(lower), np.array(upper)
    solution = _box_least_squares(
        lambda th: problem.residual(names, th),
        lambda th: problem.jacobian(names, th),
        np.array(theta0),
        lower_a,
        upper_a,
    )
    chi2 = float(np.sum(solution.fun**2))
    result = (np.asarray(solution.x), chi2, np.asarray(solution.jac))
    if cache:
        problem._fits[key] = result
    return result


def _theta_dict(names: Sequence[str], theta: FloatArray) -> dict[str, float]:
    out = {n: math.exp(t) for n, t in zip(names, theta[: len(names)], strict=True)}
    gm_names = [n for n in names if n in GM_TERMS]
    for name, t in zip(gm_names, theta[len(names) :], strict=True):
        out[f"tau_c:{name}"] = math.exp(t)
    return out


def _start_without(current: dict[str, float], rest: Sequence[str]) -> dict[str, float]:
    start = {n: current[n] for n in rest}
    for name in rest:
        if name in GM_TERMS:
            start[f"tau_c:{name}"] = current[f"tau_c:{name}"]
    return start
