"""Noise terms from an Allan variance curve: joint weighted fit, Gauss-Markov, tangents.

Allan variance model (τ in s), IEEE Std 952-1997 annex C, plus a first-order
Gauss-Markov (exponentially correlated) bias::

    AVAR(τ) = 3Q²/τ²            quantization        Q  unit·s
            + N²/τ              white noise          N  unit/√Hz
            + (2 ln2/π) B²      bias instability     B  unit
            + K²τ/3             random walk          K  unit/s/√Hz
            + R²τ²/2            ramp                 R  unit/s
            + Σ GM(τ; σ, τc)    Gauss-Markov (1-2)   σ  unit, τc s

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
squared coefficients, so the start comes from non-negative least squares over a τc grid
(all grid points solved as one stack); a bounded Levenberg-Marquardt with the analytic
Jacobian refines all log-parameters jointly. Both are this module's own
(:func:`_nnls_stack`, :func:`_box_least_squares`, tested against
:func:`scipy.optimize.nnls` and :func:`scipy.optimize.least_squares`): scipy's general
code cost most of the fit's time, and importing :mod:`scipy.optimize` as much again.

Terms are chosen by a stated criterion (:func:`_select`): forward from the best single
term, adding the term that lowers χ² most while it lowers it by more than a likelihood-
ratio threshold (2.5σ for one parameter, 3σ for a Gauss-Markov pair), reaches
``MIN_SHARE`` of the curve somewhere and (Gauss-Markov) keeps its hump inside the
measured taus; backward, dropping any term the others made redundant; then, while the
model lies outside the curve's 3σ interval at some tau, adding the term that removes
most of those failures. A ramp is tried only on top of a random walk, quantization on
top of white noise, a second Gauss-Markov process (longer τc) on top of the first and
only when no simpler term pays. The fit's adequacy (:class:`Adequacy`: χ²/dof, fractions
of taus inside the 1σ and 3σ intervals by the exact χ²_ν tail of each estimate, failing
taus) is reported; a term left out is "ruled out" (with the largest value the curve
allows, :func:`upper_bounds`) only when the model is adequate, "not identified"
otherwise. Uncertainties come from the Jacobian, scaled by the misfit when χ²/dof > 1
and by ``CORRELATION_FACTOR`` (neighbouring overlapping estimates are correlated)."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt
from scipy.special import chdtr, chdtrc, chdtri, digamma, polygamma

from imucal.errors import NoiseError

FloatArray = npt.NDArray[np.float64]

#: Flicker (bias instability) AVAR factor 2 ln 2 / π; ADEV floor = √ of it · B ≈ 0.664 B.
FLICKER_FACTOR = 2.0 * math.log(2.0) / math.pi
#: Gauss-Markov ADEV peak: 0.6174 σ at τ = 1.8926 τc (continuous form).
GM_PEAK_RATIO = 0.6174
GM_PEAK_TAU_RATIO = 1.8926
#: Likelihood-ratio thresholds (Δχ²) for keeping a one-parameter term (2.5σ, p 1.2 %) and
#: a Gauss-Markov pair (3σ). 2.5σ rather than 3σ for one parameter: on 60 simulated 24-h
#: records with a rate random walk K it finds K on 55 (47 at 3σ) and within 30 % on 42,
#: as often as an oracle fitting K alone with the other terms known (36 at 3σ), while it
#: invents K on 1 of 60 records without one (tests/test_noise_model_adequacy.py).
KEEP_DCHI2 = {1: 6.25, 2: 11.83}
#: The thresholds' significance, for the reasons written with absent terms.
KEEP_SIGMA = {1: "2.5 sigma", 2: "3 sigma"}
#: Variance inflation for octave-spaced overlapping estimates: neighbouring points share
#: data, so their errors are correlated and χ² overstates the information. Calibrated by
#: Monte-Carlo on 24-h simulated records (the validation tests check the reported
#: uncertainties against the spread of many runs); denser tau grids multiply it by the
#: points per octave. Δχ² is divided by it and the covariance multiplied by it.
CORRELATION_FACTOR = 3.0
SELECTION_CORRELATION = 1.0
#: A term whose share of the model AVAR stays below this at every tau is dropped.
MIN_SHARE = 0.05

#: A term tried only once another is in the model: a ramp shows beyond a random walk,
#: quantization below white noise (otherwise a ramp would stand in for a random walk on
#: the few long-tau points where they compete).
PREREQUISITE = {
    "rate_ramp": "random_walk",
    "quantization": "white_noise_density",
    "gauss_markov_2": "gauss_markov",
}

IEEE_TERMS = (
    "quantization",
    "white_noise_density",
    "bias_instability",
    "random_walk",
    "rate_ramp",
)
#: Gauss-Markov processes, in order of increasing correlation time (a second one enters
#: only on top of the first, with a longer τc).
GM_TERMS = ("gauss_markov", "gauss_markov_2")
ALL_TERMS = (*IEEE_TERMS, *GM_TERMS)
#: Adequacy: a tau fails when the model lies outside the curve's 3σ interval there
#: (the estimate's exact χ²_ν tail probability given the model below 0.135 %, one-sided);
#: the model is adequate when at most ADEQUACY_FAIL_FRACTION of the taus fail.
ADEQUACY_FAIL_FRACTION = 0.1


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
class Adequacy:
    """How well the fitted model describes the measured curve.

    Attributes
    ----------
    chi2_per_dof
        χ²/dof of the bias-corrected log misfit (1 for a model that explains the curve
        to its scatter; neighbouring octave points are correlated, so values up to a few
        are still consistent).
    inside_1sigma, inside_3sigma
        Fractions of the taus where the model lies inside the curve's 68.3 % and 99.73 %
        intervals (about 0.68 and 1.0 for an exact model).
    within_10_percent
        Fraction of the taus where the model's deviation is within 10 % of the curve.
    failing_tau_s
        Taus where the model lies outside the 3σ interval, s.
    adequate
        At most ``ADEQUACY_FAIL_FRACTION`` of the taus fail.
    within_10_percent_expected
        The fraction of the taus where an exactly right model would be within 10 % of
        the curve, on average, given the estimates' degrees of freedom (each AVAR̂·ν/AVAR
        is χ²_ν): what ``within_10_percent`` can be compared with. On a 3-hour record
        with octave taus it is about 0.85: the last octaves scatter by more than 10 %.
    """

    chi2_per_dof: float
    inside_1sigma: float
    inside_3sigma: float
    within_10_percent: float
    failing_tau_s: tuple[float, ...]
    adequate: bool
    within_10_percent_expected: float = float("nan")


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
    adequacy
        How well the model describes the curve (:class:`Adequacy`).
    more_gauss_markov
        Further Gauss-Markov processes (longer τc) beyond ``gauss_markov``.
    bounds
        Absent IEEE term -> the largest coefficient the curve allows: the value at which
        the term alone would exceed the curve's 3σ upper bound at some tau.
    """

    terms: dict[str, TermEstimate]
    gauss_markov: GaussMarkovEstimate
    tangent: TangentReadings
    dt_s: float
    chi2: float
    dof: int
    notes: tuple[str, ...] = field(default=())
    adequacy: Adequacy | None = None
    more_gauss_markov: tuple[GaussMarkovEstimate, ...] = field(default=())
    bounds: dict[str, float] = field(default_factory=dict)

    @property
    def all_gauss_markov(self) -> tuple[GaussMarkovEstimate, ...]:
        """Every Gauss-Markov process present (the main one first)."""
        main = () if self.gauss_markov.sigma is None else (self.gauss_markov,)
        return main + tuple(g for g in self.more_gauss_markov if g.sigma is not None)

    def term_avar(self, tau_s: FloatArray) -> dict[str, FloatArray]:
        """AVAR of each present term at ``tau_s``, unit² (same shape)."""
        tau = np.asarray(tau_s, dtype=np.float64)
        out: dict[str, FloatArray] = {}
        for name, term in self.terms.items():
            if term.value is not None:
                out[name] = term.value**2 * ieee_shape(name, tau)
        total = np.zeros_like(tau)
        for gm in self.all_gauss_markov:
            if gm.sigma is not None and gm.tau_c is not None:
                total = total + gauss_markov_avar_discrete(tau, gm.sigma, gm.tau_c, self.dt_s)
        if self.all_gauss_markov:
            out["gauss_markov"] = total  # all Gauss-Markov processes together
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


def _gm_at_edge(problem: _Problem, names: Sequence[str], theta: FloatArray) -> str | None:
    """The first Gauss-Markov term whose τc sits at the edge of what the taus show (or
    whose τc is not above the previous one's), else ``None``."""
    lo, hi = problem.tau_c_bounds
    gm_names = [n for n in names if n in GM_TERMS]
    previous = 0.0
    for name, t in zip(gm_names, theta[len(names) :], strict=True):
        tau_c = math.exp(t)
        if tau_c <= lo * 1.001 or tau_c >= hi * 0.999 or tau_c <= previous * 1.5:
            return name
        previous = tau_c
    return None


def _shares(problem: _Problem, names: Sequence[str], theta: FloatArray) -> dict[str, float]:
    """Largest share of the model AVAR each term reaches over the taus."""
    current = _theta_dict(names, theta)
    model = np.maximum(problem.model(names, theta), 1e-300)
    tcs = [current[f"tau_c:{n}"] for n in names if n in GM_TERMS]
    cols = problem.columns(names, tcs)
    return {name: float(np.max(current[name] * cols[:, i] / model)) for i, name in enumerate(names)}


def _tail(model_avar: FloatArray, avar: FloatArray, edf: FloatArray) -> FloatArray:
    """Smaller tail probability of each estimate given the model: AVAR̂·ν/AVAR is χ²_ν,
    so P(χ²_ν ≥ x) or P(χ²_ν ≤ x), x = ν·AVAR̂/model (exact, not the log-normal
    approximation, whose tails are far too light at the few degrees of freedom of the
    longest taus)."""
    nu = np.maximum(np.asarray(edf, dtype=np.float64), 1.0)
    x = nu * avar / np.maximum(model_avar, 1e-300)
    out: FloatArray = np.minimum(chdtrc(nu, x), chdtr(nu, x))
    return out


#: One-sided tail probabilities of 1σ and 3σ.
TAIL_1SIGMA = 0.158655
TAIL_3SIGMA = 0.0013499


def _failing(problem: _Problem, names: Sequence[str], theta: FloatArray) -> int:
    """Number of taus where the model lies outside the curve's 3σ interval."""
    tail = _tail(problem.model(names, theta), problem.avar, problem.edf)
    return int(np.count_nonzero(tail < TAIL_3SIGMA))


def _ordered(names: Sequence[str]) -> list[str]:
    return [n for n in ALL_TERMS if n in names]


def _edge_reason(problem: _Problem, names: Sequence[str], theta: FloatArray, name: str) -> str:
    shown = ", ".join(f"{math.exp(t):.3g} s" for t in theta[len(names) :])
    return (
        f"no further Gauss-Markov hump inside the curve: the best correlation time(s) "
        f"({shown}) run to the edge of what the taus show or coincide"
        if name == "gauss_markov_2"
        else f"no Gauss-Markov hump inside the curve: the best correlation time ({shown}) "
        "runs to the edge of what the taus show"
    )


def _select(
    problem: _Problem, candidates: Sequence[str], tau: FloatArray, correlation: float
) -> tuple[list[str], FloatArray, float, FloatArray, dict[str, str]]:
    """Model selection: add terms while they pay, drop any that do not, then repair.

    1. Forward: from the best single term, add the term that lowers χ² most while it
       lowers it by more than ``KEEP_DCHI2`` (likelihood ratio, χ² divided by the
       correlation of neighbouring points and scaled by the misfit when χ²/dof > 1),
       reaches ``MIN_SHARE`` of the curve somewhere and, for a Gauss-Markov term, puts
       its hump inside the curve. Forward selection prefers the plain explanation (a
       random walk) over an equivalent pair (a long Gauss-Markov plus a ramp).
    2. Backward: drop any term the others made redundant by the same threshold.
    3. Adequacy repair: while the model lies outside the curve's 3σ interval at some
       tau, add the term that removes most of those failures, if one does: the
       correlated-points threshold must not leave the model contradicting the data
       (e.g. a random walk seen only at the last few taus).
    """
    span = f"between tau {tau[0]:.3g} s and {tau[-1]:.3g} s"
    reasons: dict[str, str] = {}
    best: tuple[float, list[str], FloatArray, FloatArray] | None = None
    for name in candidates:
        if name in PREREQUISITE and PREREQUISITE[name] in candidates:
            continue
        th, c2, jc = _fit(problem, [name])
        if name in GM_TERMS and _gm_at_edge(problem, [name], th) is not None:
            continue
        if best is None or c2 < best[0]:
            best = (c2, [name], th, jc)
    if best is None:
        raise NoiseError("no single noise term can describe the curve")
    chi2, active, theta, jac = best
    # misfit scale from the most flexible model: a poor intermediate model must not
    # make every improvement look small
    flexible = [c for c in candidates if c != "gauss_markov_2"]
    _, chi2_full, _ = _fit(problem, flexible)
    n_full = len(flexible) + _n_gm(flexible)
    inflation = max(1.0, chi2_full / max(1, tau.size - n_full))

    def trial(name: str) -> tuple[list[str], FloatArray, float, FloatArray, str | None]:
        names = _ordered([*active, name])
        th, c2, jc = _fit(problem, names)
        if name in GM_TERMS and _gm_at_edge(problem, names, th) is not None:
            return names, th, c2, jc, _edge_reason(problem, names, th, name)
        share = _shares(problem, names, th)[name]
        if share < MIN_SHARE:
            return (
                names,
                th,
                c2,
                jc,
                f"never more than {100 * share:.1f} % of the Allan variance {span}",
            )
        return names, th, c2, jc, None

    def blocked(name: str) -> str | None:
        needs = PREREQUISITE.get(name)
        if needs is not None and needs in candidates and needs not in active:
            return f"not tried: it enters only on top of {needs}"
        return None

    while True:
        trials: list[tuple[float, str, list[str], FloatArray, float, FloatArray]] = []
        # a second Gauss-Markov process only when no simpler term pays (it would stand
        # in for a random walk or a ramp): it is tried last, and only then
        for name in sorted(candidates, key=lambda n: n == "gauss_markov_2"):
            if name in active:
                continue
            if name == "gauss_markov_2" and trials:
                reasons[name] = "not tried: a simpler term explains the curve better"
                continue
            why = blocked(name)
            if why is not None:
                reasons[name] = why
                continue
            names, th, c2, jc, why = trial(name)
            n_par = 2 if name in GM_TERMS else 1
            delta = (chi2 - c2) / inflation / correlation
            if why is not None:
                reasons[name] = why
            elif delta < KEEP_DCHI2[n_par]:
                reasons[name] = (
                    "not needed: adding it "
                    + (
                        f"lowers the misfit by only {delta:.1f}"
                        if delta >= 0.05
                        else "does not lower the misfit"
                    )
                    + f" (threshold {KEEP_DCHI2[n_par]:.3g}, {KEEP_SIGMA[n_par]})"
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
            if any(PREREQUISITE.get(n) == name for n in rest):
                continue
            th, c2, jc = _fit(problem, rest, _start_without(current, rest))
            n_par = 2 if name in GM_TERMS else 1
            delta = (c2 - chi2) / inflation / correlation
            if delta < KEEP_DCHI2[n_par]:
                reasons[name] = (
                    "not needed: the other terms explain it (dropping it "
                    + (
                        f"raises the misfit by only {delta:.1f}"
                        if delta >= 0.05
                        else "does not raise the misfit"
                    )
                    + f", threshold {KEEP_DCHI2[n_par]:.3g}, {KEEP_SIGMA[n_par]})"
                )
                active, theta, chi2, jac = rest, th, c2, jc
                changed = True
                break
    edge = _gm_at_edge(problem, active, theta)
    if edge is not None:
        # a hump slid out of the curve while other terms were fitted: select again
        # without that Gauss-Markov term (and those after it)
        cut = GM_TERMS.index(edge)
        rest = [n for n in candidates if n not in GM_TERMS[cut:]]
        reason = _edge_reason(problem, active, theta, edge)
        active, theta, chi2, jac, reasons = _select(problem, rest, tau, correlation)
        for name in GM_TERMS[cut:]:
            reasons[name] = reason
    # adequacy repair: any tau outside the 3-sigma interval asks for a term that removes it
    failing = _failing(problem, active, theta)
    while failing > 0:
        options = []
        for name in candidates:
            if name in active or blocked(name) is not None:
                continue
            names, th, c2, jc, why = trial(name)
            if why is not None:
                continue
            options.append((_failing(problem, names, th), c2, name, names, th, jc))
        if not options:
            break
        fails, c2, name, names, th, jc = min(
            options, key=lambda o: (o[0], o[2] == "gauss_markov_2", o[1])
        )
        if fails >= failing:
            break
        active, theta, chi2, jac, failing = names, th, c2, jc, fails
        reasons.pop(name, None)
    for name in candidates:
        if name not in active and name not in reasons:
            reasons[name] = "not needed by the curve"
    return active, theta, chi2, jac, reasons


def adequacy(
    problem_tau: FloatArray,
    model_avar: FloatArray,
    avar: FloatArray,
    edf: FloatArray,
    *,
    n_parameters: int,
) -> Adequacy:
    """How well ``model_avar`` describes the curve ``avar`` (all shape (T,), unit²) whose
    estimates have ``edf`` degrees of freedom (see :class:`Adequacy`)."""
    half = np.maximum(np.asarray(edf, dtype=np.float64), 1.0) / 2.0
    target = np.log(avar) - (digamma(half) - np.log(half))
    z = (np.log(np.maximum(model_avar, 1e-300)) - target) / np.sqrt(polygamma(1, half))
    dof = max(1, avar.size - n_parameters)
    tail = _tail(model_avar, avar, edf)
    failing = tail < TAIL_3SIGMA
    ratio = np.sqrt(np.maximum(model_avar, 0.0) / avar)
    return Adequacy(
        chi2_per_dof=float(np.sum(z**2)) / dof,
        inside_1sigma=float(np.mean(tail >= TAIL_1SIGMA)),
        inside_3sigma=float(np.mean(~failing)),
        within_10_percent=float(np.mean(np.abs(ratio - 1.0) <= 0.1)),
        failing_tau_s=tuple(float(t) for t in problem_tau[failing]),
        adequate=int(np.count_nonzero(failing)) <= math.floor(ADEQUACY_FAIL_FRACTION * avar.size),
        within_10_percent_expected=expected_within(edf, 0.1),
    )


def expected_within(edf: FloatArray, fraction: float) -> float:
    """The mean, over taus with ``edf`` degrees of freedom (shape (T,)), of the
    probability that an exactly right model's deviation lies within ``fraction`` of the
    measured one: |√(AVAR/AVAR̂) − 1| ≤ fraction with AVAR̂·ν/AVAR ~ χ²_ν, i.e.
    P(ν/(1+f)² ≤ χ²_ν ≤ ν/(1−f)²)."""
    nu = np.maximum(np.asarray(edf, dtype=np.float64), 1.0)
    low, high = nu / (1.0 + fraction) ** 2, nu / (1.0 - fraction) ** 2
    return float(np.mean(chdtr(nu, high) - chdtr(nu, low)))


def upper_bounds(tau_s: FloatArray, avar: FloatArray, edf: FloatArray) -> dict[str, float]:
    """The largest coefficient of each IEEE term the curve allows: the value at which
    the term alone would exceed the curve's 3σ (99.87 % one-sided) upper bound at some
    tau, ``AVAR̂·ν/χ²_ν(0.00135)`` (units of the coefficients, see the module)."""
    nu = np.maximum(np.asarray(edf, dtype=np.float64), 1.0)
    upper = avar * nu / chdtri(nu, 1.0 - 0.00135)
    return {
        name: float(math.sqrt(float(np.min(upper / ieee_shape(name, tau_s)))))
        for name in IEEE_TERMS
    }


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
        avar=var,
        edf=nu,
    )
    if points_per_octave is None:
        span = math.log2(tau[-1] / tau[0]) if tau[-1] > tau[0] else 1.0
        points_per_octave = max(1.0, (tau.size - 1) / max(span, 1e-9))
    candidates = [t for t in ALL_TERMS if t in terms]
    if not candidates:
        raise NoiseError("no noise terms to fit")
    correlation = CORRELATION_FACTOR * points_per_octave
    active, theta, chi2, jac, absent = _select(
        problem, candidates, tau, SELECTION_CORRELATION * points_per_octave
    )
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
    model = problem.model(active, theta)
    fit_adequacy = adequacy(tau, model, var, nu, n_parameters=len(theta))
    bounds = upper_bounds(tau, var, nu)
    if fit_adequacy.adequate:

        def why(name: str, reason: str) -> str:
            bound = f"; the curve rules out {bounds[name]:.3g} or more" if name in bounds else ""
            return f"ruled out as a separate term: {reason}{bound}"
    else:
        failing = ", ".join(f"{t:.3g}" for t in fit_adequacy.failing_tau_s)

        def why(name: str, reason: str) -> str:
            bound = f" (at most {bounds[name]:.3g})" if name in bounds else ""
            return (
                f"not identified{bound}: the model does not describe the curve (outside "
                f"its 3-sigma interval at tau {failing} s), so the data do not rule this "
                f"term out ({reason})"
            )

    out_terms: dict[str, TermEstimate] = {}
    for name in IEEE_TERMS:
        if name in active:
            i = active.index(name)
            coef = math.sqrt(values[name])
            out_terms[name] = TermEstimate(name, coef, coef * float(sd[i]) / 2.0)
        else:
            out_terms[name] = TermEstimate(name, None, None, why(name, absent[name]))
    gms: list[GaussMarkovEstimate] = []
    gm_active = [n for n in active if n in GM_TERMS]
    for k, name in enumerate(gm_active):
        i = active.index(name)
        sigma = math.sqrt(values[name])
        tau_c = values[f"tau_c:{name}"]
        gms.append(
            GaussMarkovEstimate(
                sigma=sigma,
                sigma_sigma=sigma * float(sd[i]) / 2.0,
                tau_c=tau_c,
                tau_c_sigma=tau_c * float(sd[len(active) + k]),
            )
        )
    if gms:
        # the main process is the largest one (the SPEC's single gauss_markov key)
        gms.sort(key=lambda g: -(g.sigma or 0.0))
        gm = gms[0]
    else:
        gm = GaussMarkovEstimate(
            None,
            reason=f"no Gauss-Markov signature: {why('gauss_markov', absent['gauss_markov'])}",
        )
    notes = [f"{k}: {v}" for k, v in absent.items()]
    if not fit_adequacy.adequate:
        notes.insert(
            0,
            f"the noise model does not describe the curve: outside its 3-sigma interval at "
            f"tau {', '.join(f'{t:.3g}' for t in fit_adequacy.failing_tau_s)} s "
            f"(chi2/dof {fit_adequacy.chi2_per_dof:.3g})",
        )
    return NoiseFit(
        terms=out_terms,
        gauss_markov=gm,
        tangent=tangent_readings(tau, np.sqrt(var)),
        dt_s=dt_s,
        chi2=chi2,
        dof=dof,
        notes=tuple(notes),
        adequacy=fit_adequacy,
        more_gauss_markov=tuple(gms[1:]),
        bounds={n: b for n, b in bounds.items() if n not in active},
    )
