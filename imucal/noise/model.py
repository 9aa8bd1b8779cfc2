"""Noise terms from an Allan variance curve: joint weighted fit, Gauss-Markov, tangents.

Allan variance model (τ in s), IEEE Std 952-1997 annex C, plus a first-order
Gauss-Markov (exponentially correlated) bias::

    AVAR(τ) = 3Q²/τ²            quantization        Q  unit·s
            + N²/τ              white noise          N  unit/√Hz
            + (2 ln2/π) B²      bias instability     B  unit
            + K²τ/3             random walk          K  unit/s/√Hz
            + R²τ²/2            ramp                 R  unit/s
            + GM(τ; σ, τc)      Gauss-Markov         σ  unit, τc s

Convention for B: the IEEE-952 flicker coefficient, so that the flat part of the Allan
*deviation* is B·√(2 ln2/π) ≈ 0.664·B (the "min/0.664" reading).

The Gauss-Markov AVAR is the exact one of the sampled AR(1) process
b[k+1] = φ b[k] + w, φ = exp(−τ0/τc), stationary variance σ² (Zhang 2008, Metrologia
45:549), whose limit for τ ≫ τ0 is the continuous form
(2σ²τc/τ)[1 − (τc/2τ)(3 − 4e^(−τ/τc) + e^(−2τ/τc))] (peak ADEV 0.6174σ at 1.8926τc).

The fit is weighted in relative (logarithmic) error: each Allan variance estimate is
χ²-distributed with ν = EDF degrees of freedom, so log AVAR̂ has mean
log AVAR + ψ(ν/2) − log(ν/2) and variance ψ′(ν/2); residuals are the bias-corrected
log misfit divided by that standard deviation. Given τc the model is linear in the
squared coefficients, so the start comes from non-negative least squares over a τc grid;
:func:`scipy.optimize.least_squares` refines all log-parameters jointly.

Terms are chosen stepwise (:func:`_select`): from the best single term, add the term
that lowers χ² most, while it lowers it by more than a 3σ likelihood-ratio threshold,
reaches ``MIN_SHARE`` of the curve somewhere and (Gauss-Markov) keeps its hump inside
the measured taus; then drop any term the others made redundant. A ramp is tried only on
top of a random walk and quantization on top of white noise. Each term left out is
reported as absent with the reason. Uncertainties come from the Jacobian, scaled by the
misfit when χ²/dof > 1 and by ``CORRELATION_FACTOR`` (neighbouring overlapping
estimates are correlated).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt
from scipy.optimize import least_squares, nnls
from scipy.special import digamma, polygamma

from imucal.errors import NoiseError

FloatArray = npt.NDArray[np.float64]

#: Flicker (bias instability) AVAR factor 2 ln 2 / π; ADEV floor = √ of it · B ≈ 0.664 B.
FLICKER_FACTOR = 2.0 * math.log(2.0) / math.pi
#: Gauss-Markov ADEV peak: 0.6174 σ at τ = 1.8926 τc (continuous form).
GM_PEAK_RATIO = 0.6174
GM_PEAK_TAU_RATIO = 1.8926
#: Likelihood-ratio thresholds (Δχ²) for keeping a one- and a two-parameter term (3σ).
KEEP_DCHI2 = {1: 9.0, 2: 11.83}
#: Variance inflation for octave-spaced overlapping estimates: neighbouring points share
#: data, so their errors are correlated and χ² overstates the information. Calibrated by
#: Monte-Carlo on 24-h simulated records (the validation tests check the reported
#: uncertainties against the spread of many runs); denser tau grids multiply it by the
#: points per octave. Δχ² is divided by it and the covariance multiplied by it.
CORRELATION_FACTOR = 3.0
#: A term whose share of the model AVAR stays below this at every tau is dropped.
MIN_SHARE = 0.05

#: A term tried only once another is in the model: a ramp shows beyond a random walk,
#: quantization below white noise (otherwise a ramp would stand in for a random walk on
#: the few long-tau points where they compete).
PREREQUISITE = {"rate_ramp": "random_walk", "quantization": "white_noise_density"}

IEEE_TERMS = (
    "quantization",
    "white_noise_density",
    "bias_instability",
    "random_walk",
    "rate_ramp",
)
ALL_TERMS = (*IEEE_TERMS, "gauss_markov")


# ---------------------------------------------------------------- analytic Allan variances


def ieee_shape(name: str, tau_s: FloatArray) -> FloatArray:
    """AVAR of an IEEE-952 term per unit squared coefficient, shape of ``tau_s``."""
    tau = np.asarray(tau_s, dtype=np.float64)
    if name == "quantization":
        return 3.0 / tau**2
    if name == "white_noise_density":
        return 1.0 / tau
    if name == "bias_instability":
        return np.full_like(tau, FLICKER_FACTOR)
    if name == "random_walk":
        return tau / 3.0
    if name == "rate_ramp":
        return tau**2 / 2.0
    raise ValueError(f"unknown term {name!r}")


def gauss_markov_avar_continuous(tau_s: FloatArray, sigma: float, tau_c: float) -> FloatArray:
    """Continuous-time AVAR of a Gauss-Markov process, shape of ``tau_s``, unit²."""
    x = np.asarray(tau_s, dtype=np.float64) / tau_c
    # 3 − 4e^−x + e^−2x written with expm1 for small x
    e1, e2 = np.expm1(-x), np.expm1(-2.0 * x)
    bracket = 1.0 - (3.0 - 4.0 * (1.0 + e1) + (1.0 + e2)) / (2.0 * x)
    small = x < 1e-3
    bracket = np.where(small, x**2 / 3.0 - x**3 / 4.0, bracket)
    return 2.0 * sigma**2 / x * bracket


def gauss_markov_avar_discrete(
    tau_s: FloatArray, sigma: float, tau_c: float, dt_s: float
) -> FloatArray:
    """Exact AVAR of the sampled AR(1) bias (Zhang 2008), shape of ``tau_s``, unit².

    With φ = exp(−τ0/τc), m = τ/τ0 and a = 1 − φ::

        AVAR(m) = σ²/m² · [m + 2φ(m a − (1 − φ^m))/a² − φ(1 − φ^m)²/a²]
    """
    m = np.asarray(tau_s, dtype=np.float64) / dt_s
    a = -math.expm1(-dt_s / tau_c)
    phi = 1.0 - a
    one_minus_phim = -np.expm1(-m * dt_s / tau_c)
    inner = m + (2.0 * phi * (m * a - one_minus_phim) - phi * one_minus_phim**2) / a**2
    return sigma**2 * inner / m**2


# ---------------------------------------------------------------------------- results


@dataclass(frozen=True)
class TermEstimate:
    """One IEEE-952 coefficient.

    Attributes
    ----------
    name
        Term name (see ``IEEE_TERMS``).
    value
        Coefficient (units in the module docstring), or ``None`` when absent.
    sigma
        Its 1σ uncertainty, or ``None``.
    reason
        Why the term is absent (``None`` when present).
    """

    name: str
    value: float | None
    sigma: float | None = None
    reason: str | None = None


@dataclass(frozen=True)
class GaussMarkovEstimate:
    """Gauss-Markov bias fitted jointly with the other terms.

    Attributes
    ----------
    sigma, sigma_sigma
        Stationary σ and its 1σ uncertainty, unit (``None`` when absent).
    tau_c, tau_c_sigma
        Correlation time and its 1σ uncertainty, s.
    reason
        Why it is absent (``None`` when present).
    """

    sigma: float | None
    sigma_sigma: float | None = None
    tau_c: float | None = None
    tau_c_sigma: float | None = None
    reason: str | None = None

    @property
    def beta(self) -> float | None:
        """1/τc, 1/s."""
        return None if self.tau_c is None else 1.0 / self.tau_c


@dataclass(frozen=True)
class TangentReadings:
    """Classic graphical readings of the Allan deviation curve (diagnostics only).

    Attributes
    ----------
    white_noise_density
        N: the slope −½ line tangent to the curve from below, read at τ = 1 s.
    white_noise_tau_s
        τ where that line touches the curve, s.
    bias_instability
        B = minimum deviation / 0.664.
    bias_instability_tau_s
        τ of the minimum, s.
    random_walk
        K: the slope +½ line tangent to the curve from below, read at τ = 3 s.
    random_walk_tau_s
        τ where it touches, s.
    gauss_markov_sigma, gauss_markov_tau_c
        The shortcut σ = min/0.6174, τc = τmin/1.8926 (biased when white noise and
        random walk shape the minimum; reported for comparison only).
    """

    white_noise_density: float
    white_noise_tau_s: float
    bias_instability: float
    bias_instability_tau_s: float
    random_walk: float
    random_walk_tau_s: float
    gauss_markov_sigma: float
    gauss_markov_tau_c: float


@dataclass(frozen=True)
class NoiseFit:
    """Noise terms of one axis.

    Attributes
    ----------
    terms
        IEEE term name -> estimate.
    gauss_markov
        The Gauss-Markov estimate.
    tangent
        Graphical readings (diagnostics).
    dt_s
        Sampling interval τ0 used by the discrete Gauss-Markov AVAR, s.
    chi2, dof
        Misfit of the final model and its degrees of freedom.
    notes
        Human-readable remarks (e.g. why a term was dropped).
    """

    terms: dict[str, TermEstimate]
    gauss_markov: GaussMarkovEstimate
    tangent: TangentReadings
    dt_s: float
    chi2: float
    dof: int
    notes: tuple[str, ...] = field(default=())

    def term_avar(self, tau_s: FloatArray) -> dict[str, FloatArray]:
        """AVAR of each present term at ``tau_s``, unit² (same shape)."""
        tau = np.asarray(tau_s, dtype=np.float64)
        out: dict[str, FloatArray] = {}
        for name, term in self.terms.items():
            if term.value is not None:
                out[name] = term.value**2 * ieee_shape(name, tau)
        gm = self.gauss_markov
        if gm.sigma is not None and gm.tau_c is not None:
            out["gauss_markov"] = gauss_markov_avar_discrete(tau, gm.sigma, gm.tau_c, self.dt_s)
        return out

    def model_avar(self, tau_s: FloatArray) -> FloatArray:
        """AVAR of the whole fitted model at ``tau_s``, unit²."""
        tau = np.asarray(tau_s, dtype=np.float64)
        total = np.zeros_like(tau)
        for values in self.term_avar(tau).values():
            total = total + values
        return total


# ------------------------------------------------------------------------------ fitting


def tangent_readings(tau_s: FloatArray, adev: FloatArray) -> TangentReadings:
    """Graphical readings of one axis' Allan deviation (shapes (T,)), see the class."""
    white = adev * np.sqrt(tau_s)  # slope −½ line through each point, value at τ = 1
    walk = adev * np.sqrt(3.0 / tau_s)  # slope +½ line, value at τ = 3
    i_n, i_k, i_b = int(np.argmin(white)), int(np.argmin(walk)), int(np.argmin(adev))
    return TangentReadings(
        white_noise_density=float(white[i_n]),
        white_noise_tau_s=float(tau_s[i_n]),
        bias_instability=float(adev[i_b] / math.sqrt(FLICKER_FACTOR)),
        bias_instability_tau_s=float(tau_s[i_b]),
        random_walk=float(walk[i_k]),
        random_walk_tau_s=float(tau_s[i_k]),
        gauss_markov_sigma=float(adev[i_b] / GM_PEAK_RATIO),
        gauss_markov_tau_c=float(tau_s[i_b] / GM_PEAK_TAU_RATIO),
    )


@dataclass
class _Problem:
    tau: FloatArray
    target: FloatArray  # bias-corrected log AVAR
    scale: FloatArray  # standard deviation of log AVAR
    dt_s: float
    tau_c_bounds: tuple[float, float]

    def columns(self, names: Sequence[str], tau_c: float | None) -> FloatArray:
        cols = []
        for name in names:
            if name == "gauss_markov":
                assert tau_c is not None
                cols.append(gauss_markov_avar_discrete(self.tau, 1.0, tau_c, self.dt_s))
            else:
                cols.append(ieee_shape(name, self.tau))
        return np.column_stack(cols) if cols else np.zeros((self.tau.size, 0))

    def model(self, names: Sequence[str], theta: FloatArray) -> FloatArray:
        coef = np.exp(theta[: len(names)])
        tau_c = math.exp(theta[len(names)]) if "gauss_markov" in names else None
        return np.asarray(self.columns(names, tau_c) @ coef)

    def residual(self, names: Sequence[str], theta: FloatArray) -> FloatArray:
        model = np.maximum(self.model(names, theta), 1e-300)
        return np.asarray((np.log(model) - self.target) / self.scale)


def _linear_start(
    problem: _Problem, names: Sequence[str], tau_c: float | None
) -> tuple[FloatArray, float]:
    """NNLS in relative error for fixed τc: coefficients (squared) and its χ²."""
    a = problem.columns(names, tau_c)
    level = np.exp(problem.target)
    weight = 1.0 / (problem.scale * level)
    design = a * weight[:, None]
    # The columns span many decades (quantization ~1/τ² against ramp ~τ²): scaled to
    # unit norm (the same NNLS solution, coefficients rescaled) scipy's active-set
    # solver converges instead of running out of iterations.
    norms = np.linalg.norm(design, axis=0)
    norms[norms == 0.0] = 1.0
    scaled, _ = nnls(design / norms, weight * level, maxiter=50 * max(1, design.shape[1]))
    coef = scaled / norms
    model = a @ coef
    chi2 = float(
        np.sum(((np.log(np.maximum(model, 1e-300)) - problem.target) / problem.scale) ** 2)
    )
    return coef, chi2


def _fit(
    problem: _Problem, names: Sequence[str], start: dict[str, float] | None = None
) -> tuple[FloatArray, float, FloatArray]:
    """Fit the active ``names``; returns θ (log coef², then log τc), χ², Jacobian."""
    names = list(names)
    has_gm = "gauss_markov" in names
    floor = float(np.exp(problem.target).min()) * 1e-6
    if start is None:
        grid = np.geomspace(*problem.tau_c_bounds, 25) if has_gm else np.array([float("nan")])
        best: tuple[float, FloatArray, float] | None = None
        for tau_c in grid:
            coef, chi2 = _linear_start(problem, names, None if not has_gm else float(tau_c))
            if best is None or chi2 < best[0]:
                best = (chi2, coef, float(tau_c))
        assert best is not None
        _, coef, tau_c0 = best
        start = {}
        for name, c in zip(names, coef, strict=True):
            shape_max = float(problem.columns([name], tau_c0 if has_gm else None).max())
            start[name] = max(float(c), floor / shape_max)
        if has_gm:
            start["tau_c"] = tau_c0
    # each squared coefficient between "1e-12 of the smallest variance" and "1e3 times the
    # largest one" wherever the term peaks: keeps exp() finite without constraining fits
    v_min, v_max = float(np.exp(problem.target).min()), float(np.exp(problem.target).max())
    tau_c_ref = start.get("tau_c", math.sqrt(problem.tau_c_bounds[0] * problem.tau_c_bounds[1]))
    lower, upper, theta0 = [], [], []
    for name in names:
        col = problem.columns([name], tau_c_ref if name == "gauss_markov" else None)[:, 0]
        lo_t = math.log(v_min * 1e-12 / float(col.max()))
        hi_t = math.log(v_max * 1e3 / float(col.max()))
        lower.append(lo_t)
        upper.append(hi_t)
        value = start[name]
        guess = math.log(value) if value > 0 and math.isfinite(value) else lo_t + 1.0
        theta0.append(min(max(guess, lo_t + 1e-6), hi_t - 1e-6))
    if has_gm:
        lo, hi = problem.tau_c_bounds
        theta0.append(math.log(min(max(start["tau_c"], lo * 1.0001), hi * 0.9999)))
        lower.append(math.log(lo))
        upper.append(math.log(hi))
    lower_a, upper_a = np.array(lower), np.array(upper)
    solution = least_squares(
        lambda th: problem.residual(names, th),
        np.array(theta0),
        bounds=(lower_a, upper_a),
        method="trf",
        x_scale=1.0,
        max_nfev=400,
    )
    chi2 = float(np.sum(solution.fun**2))
    return np.asarray(solution.x), chi2, np.asarray(solution.jac)


def _theta_dict(names: Sequence[str], theta: FloatArray) -> dict[str, float]:
    out = {n: math.exp(t) for n, t in zip(names, theta[: len(names)], strict=True)}
    if "gauss_markov" in names:
        out["tau_c"] = math.exp(theta[len(names)])
    return out


def _start_without(current: dict[str, float], rest: Sequence[str]) -> dict[str, float]:
    start = {n: current[n] for n in rest}
    if "gauss_markov" in rest:
        start["tau_c"] = current["tau_c"]
    return start


def _gm_at_edge(problem: _Problem, tau_c: float) -> bool:
    lo, hi = problem.tau_c_bounds
    return tau_c <= lo * 1.001 or tau_c >= hi * 0.999


def _shares(problem: _Problem, names: Sequence[str], theta: FloatArray) -> dict[str, float]:
    """Largest share of the model AVAR each term reaches over the taus."""
    current = _theta_dict(names, theta)
    model = np.maximum(problem.model(names, theta), 1e-300)
    out = {}
    for name in names:
        tc = current.get("tau_c") if name == "gauss_markov" else None
        column = problem.columns([name], tc)[:, 0]
        out[name] = float(np.max(current[name] * column / model))
    return out


def _select(
    problem: _Problem, candidates: Sequence[str], tau: FloatArray, correlation: float
) -> tuple[list[str], FloatArray, float, FloatArray, dict[str, str]]:
    """Stepwise model selection: add terms while they pay, then drop any that do not.

    A term is added when it lowers χ² by more than ``KEEP_DCHI2`` (3σ likelihood ratio,
    χ² scaled by the misfit when χ²/dof > 1), reaches ``MIN_SHARE`` of the curve
    somewhere and, for the Gauss-Markov term, puts its hump inside the curve. Forward
    selection prefers the plain explanation (a random walk) over an equivalent pair
    (a long Gauss-Markov plus a ramp).
    """
    span = f"between tau {tau[0]:.3g} s and {tau[-1]:.3g} s"
    reasons: dict[str, str] = {}
    best: tuple[float, list[str], FloatArray, FloatArray] | None = None
    for name in candidates:
        th, c2, jc = _fit(problem, [name])
        if name == "gauss_markov" and _gm_at_edge(problem, math.exp(th[1])):
            continue
        if best is None or c2 < best[0]:
            best = (c2, [name], th, jc)
    if best is None:
        raise NoiseError("no single noise term can describe the curve")
    chi2, active, theta, jac = best
    # misfit scale from the most flexible model: a poor intermediate model must not
    # make every improvement look small
    _, chi2_full, _ = _fit(problem, list(candidates))
    inflation = max(1.0, chi2_full / max(1, tau.size - len(candidates) - 1))
    while True:
        trials = []
        for name in candidates:
            if name in active:
                continue
            needs = PREREQUISITE.get(name)
            if needs is not None and needs in candidates and needs not in active:
                reasons[name] = f"not tried: it enters only on top of {needs}"
                continue
            names = [n for n in ALL_TERMS if n in active or n == name]
            th, c2, jc = _fit(problem, names)
            delta = (chi2 - c2) / inflation / correlation
            n_par = 2 if name == "gauss_markov" else 1
            share = _shares(problem, names, th)[name]
            if name == "gauss_markov" and _gm_at_edge(problem, math.exp(th[-1])):
                reasons[name] = (
                    f"no Gauss-Markov hump inside the curve: the best correlation time "
                    f"({math.exp(th[-1]):.3g} s) runs to the edge of what the taus show"
                )
            elif share < MIN_SHARE:
                reasons[name] = f"never more than {100 * share:.1f} % of the Allan variance {span}"
            elif delta < KEEP_DCHI2[n_par]:
                reasons[name] = (
                    "not supported by the curve: adding it "
                    + (
                        f"lowers the misfit by only {delta:.1f}"
                        if delta >= 0.05
                        else "does not lower the misfit"
                    )
                    + f" (threshold {KEEP_DCHI2[n_par]:.1f}, 3 sigma)"
                )
            else:
                trials.append((delta, name, names, th, c2, jc))
        if not trials:
            break
        _, name, active, theta, chi2, jac = max(trials, key=lambda t: t[0])
        reasons.pop(name, None)
    # backward check: a term made redundant by later ones goes again
    changed = True
    while changed and len(active) > 1:
        changed = False
        current = _theta_dict(active, theta)
        for name in list(active):
            rest = [n for n in active if n != name]
            th, c2, jc = _fit(problem, rest, _start_without(current, rest))
            n_par = 2 if name == "gauss_markov" else 1
            delta = (c2 - chi2) / inflation / correlation
            if delta < KEEP_DCHI2[n_par]:
                reasons[name] = (
                    "made redundant by the other terms: dropping it "
                    + (
                        f"raises the misfit by only {delta:.1f}"
                        if delta >= 0.05
                        else "does not raise the misfit"
                    )
                    + f" (threshold {KEEP_DCHI2[n_par]:.1f}, 3 sigma)"
                )
                active, theta, chi2, jac = rest, th, c2, jc
                changed = True
                break
    if "gauss_markov" in active and _gm_at_edge(problem, math.exp(theta[-1])):
        # the hump slid out of the curve while other terms were fitted: select again
        # without it
        rest = [n for n in candidates if n != "gauss_markov"]
        edge = math.exp(theta[-1])
        active, theta, chi2, jac, reasons = _select(problem, rest, tau, correlation)
        reasons["gauss_markov"] = (
            f"no Gauss-Markov hump inside the curve: the best correlation time "
            f"({edge:.3g} s) runs to the edge of what the taus show"
        )
    for name in candidates:
        if name not in active and name not in reasons:
            reasons[name] = "not supported by the curve"
    return active, theta, chi2, jac, reasons


def fit_noise(
    tau_s: FloatArray,
    avar: FloatArray,
    edf: FloatArray,
    *,
    dt_s: float,
    terms: Sequence[str] = ALL_TERMS,
    points_per_octave: float | None = None,
) -> NoiseFit:
    """Fit the noise model to one axis' Allan variance.

    Parameters
    ----------
    tau_s
        Averaging times, shape (T,), s.
    avar
        Allan variance estimates, shape (T,), unit².
    edf
        Their equivalent degrees of freedom, shape (T,).
    dt_s
        Sampling interval τ0, s.
    terms
        Candidate terms (default all of ``ALL_TERMS``).
    points_per_octave
        Tau density, used to widen uncertainties for correlated dense points (default:
        from ``tau_s``).

    Returns
    -------
    NoiseFit

    Raises
    ------
    NoiseError
        Fewer than four usable points, or a non-positive variance.
    """
    tau = np.asarray(tau_s, dtype=np.float64)
    var = np.asarray(avar, dtype=np.float64)
    nu = np.asarray(edf, dtype=np.float64)
    if tau.ndim != 1 or var.shape != tau.shape or nu.shape != tau.shape:
        raise NoiseError("tau, avar and edf must be 1-D arrays of one length")
    if tau.size < 4:
        raise NoiseError(f"need at least 4 Allan variance points to fit, got {tau.size}")
    if np.any(~np.isfinite(var)) or np.any(var <= 0):
        raise NoiseError("Allan variance must be positive and finite at every tau")
    half = np.maximum(nu, 1.0) / 2.0
    problem = _Problem(
        tau=tau,
        target=np.log(var) - (digamma(half) - np.log(half)),
        scale=np.sqrt(polygamma(1, half)),
        dt_s=dt_s,
        # the Gauss-Markov hump (peak at 1.8926 tau_c) must lie inside the curve, with
        # points on both sides: otherwise it is a random walk or white noise by another name
        tau_c_bounds=(float(tau[2]) / GM_PEAK_TAU_RATIO, float(tau[-2]) / GM_PEAK_TAU_RATIO),
    )
    if points_per_octave is None:
        span = math.log2(tau[-1] / tau[0]) if tau[-1] > tau[0] else 1.0
        points_per_octave = max(1.0, (tau.size - 1) / max(span, 1e-9))
    candidates = [t for t in ALL_TERMS if t in terms]
    if not candidates:
        raise NoiseError("no noise terms to fit")
    correlation = CORRELATION_FACTOR * points_per_octave
    active, theta, chi2, jac, absent = _select(problem, candidates, tau, correlation)
    for name in ALL_TERMS:
        if name not in active and name not in absent:
            absent[name] = "not fitted (excluded by the caller)"
    dof = max(1, tau.size - len(theta))
    scale2 = max(1.0, chi2 / dof) * correlation
    try:
        cov = np.linalg.pinv(jac.T @ jac) * scale2
        sd = np.sqrt(np.maximum(np.diag(cov), 0.0))
    except np.linalg.LinAlgError:
        sd = np.full(len(theta), np.nan)
    values = _theta_dict(active, theta)
    out_terms: dict[str, TermEstimate] = {}
    for name in IEEE_TERMS:
        if name in active:
            i = active.index(name)
            coef = math.sqrt(values[name])
            out_terms[name] = TermEstimate(name, coef, coef * float(sd[i]) / 2.0)
        else:
            out_terms[name] = TermEstimate(name, None, None, absent[name])
    if "gauss_markov" in active:
        i = active.index("gauss_markov")
        sigma = math.sqrt(values["gauss_markov"])
        tau_c = values["tau_c"]
        gm = GaussMarkovEstimate(
            sigma=sigma,
            sigma_sigma=sigma * float(sd[i]) / 2.0,
            tau_c=tau_c,
            tau_c_sigma=tau_c * float(sd[len(active)]),
        )
    else:
        gm = GaussMarkovEstimate(
            None, reason=f"no Gauss-Markov signature: {absent['gauss_markov']}"
        )
    return NoiseFit(
        terms=out_terms,
        gauss_markov=gm,
        tangent=tangent_readings(tau, np.sqrt(var)),
        dt_s=dt_s,
        chi2=chi2,
        dof=dof,
        notes=tuple(f"{k}: {v}" for k, v in absent.items()),
    )
