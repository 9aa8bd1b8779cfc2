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
Jacobian refines all log-parameters jointly. Both are imucal's own
(:mod:`imucal.noise.solvers`: :func:`_nnls_stack`, :func:`_box_least_squares`, tested
against :func:`scipy.optimize.nnls` and :func:`scipy.optimize.least_squares`): scipy's general
code cost most of the fit's time, and importing :mod:`scipy.optimize` as much again.

Terms are chosen by a stated criterion (:func:`imucal.noise.selection._select`): forward
from the best single term, adding the term that lowers χ² most while it lowers it by more
than a likelihood-ratio threshold (2.5σ for one parameter, 3σ for a Gauss-Markov pair), reaches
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
and by ``CORRELATION_FACTOR`` (neighbouring overlapping estimates are correlated).

Layout: :mod:`~imucal.noise.terms` (the terms, their analytic AVARs),
:mod:`~imucal.noise.problem` (the weighted misfit, the fit of one set of terms),
:mod:`~imucal.noise.solvers`, :mod:`~imucal.noise.selection`,
:mod:`~imucal.noise.adequacy`, :mod:`~imucal.noise.results` (the dataclasses); this module
holds :func:`fit_noise`, which joins them, and re-exports every name of those modules
that it held before the split."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np
import numpy.typing as npt
from scipy.special import digamma, polygamma

from imucal.errors import NoiseError
from imucal.noise.adequacy import (
    ADEQUACY_FAIL_FRACTION,
    TAIL_1SIGMA,
    TAIL_3SIGMA,
    _tail,
    adequacy,
    expected_within,
    upper_bounds,
)
from imucal.noise.problem import (
    _fit,
    _linear_start,
    _linear_starts,
    _n_gm,
    _Problem,
    _start_without,
    _tau_c_grid,
    _theta_dict,
)
from imucal.noise.results import (
    Adequacy,
    GaussMarkovEstimate,
    NoiseFit,
    TangentReadings,
    TermEstimate,
    tangent_readings,
)
from imucal.noise.selection import (
    KEEP_DCHI2,
    KEEP_SIGMA,
    MIN_SHARE,
    PREREQUISITE,
    _edge_reason,
    _failing,
    _gm_at_edge,
    _ordered,
    _select,
    _shares,
)
from imucal.noise.solvers import (
    _box_least_squares,
    _nnls,
    _nnls_stack,
    _Solution,
)
from imucal.noise.terms import (
    ALL_TERMS,
    FLICKER_FACTOR,
    GM_PEAK_RATIO,
    GM_PEAK_TAU_RATIO,
    GM_TERMS,
    IEEE_TERMS,
    gauss_markov_avar_continuous,
    gauss_markov_avar_discrete,
    ieee_shape,
)

FloatArray = npt.NDArray[np.float64]

__all__ = [
    "ADEQUACY_FAIL_FRACTION",
    "ALL_TERMS",
    "CORRELATION_FACTOR",
    "FLICKER_FACTOR",
    "GM_PEAK_RATIO",
    "GM_PEAK_TAU_RATIO",
    "GM_TERMS",
    "IEEE_TERMS",
    "KEEP_DCHI2",
    "KEEP_SIGMA",
    "MIN_SHARE",
    "PREREQUISITE",
    "SELECTION_CORRELATION",
    "TAIL_1SIGMA",
    "TAIL_3SIGMA",
    "Adequacy",
    "FloatArray",
    "GaussMarkovEstimate",
    "NoiseFit",
    "TangentReadings",
    "TermEstimate",
    "_Problem",
    "_Solution",
    "_box_least_squares",
    "_edge_reason",
    "_failing",
    "_fit",
    "_gm_at_edge",
    "_linear_start",
    "_linear_starts",
    "_n_gm",
    "_nnls",
    "_nnls_stack",
    "_ordered",
    "_select",
    "_shares",
    "_start_without",
    "_tail",
    "_tau_c_grid",
    "_theta_dict",
    "adequacy",
    "expected_within",
    "fit_noise",
    "gauss_markov_avar_continuous",
    "gauss_markov_avar_discrete",
    "ieee_shape",
    "tangent_readings",
    "upper_bounds",
]

#: Variance inflation for octave-spaced overlapping estimates: neighbouring points share
#: data, so their errors are correlated and χ² overstates the information. Calibrated by
#: Monte-Carlo on 24-h simulated records (the validation tests check the reported
#: uncertainties against the spread of many runs); denser tau grids multiply it by the
#: points per octave. Δχ² is divided by it and the covariance multiplied by it.
CORRELATION_FACTOR = 3.0
SELECTION_CORRELATION = 1.0


def _checked_curve(
    tau_s: FloatArray, avar: FloatArray, edf: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """The curve as float arrays (τ s, AVAR unit², EDF; each shape (T,)), or
    :class:`NoiseError` when the shapes differ, T < 4 or a variance is not positive."""
    tau = np.asarray(tau_s, dtype=np.float64)
    var = np.asarray(avar, dtype=np.float64)
    nu = np.asarray(edf, dtype=np.float64)
    if tau.ndim != 1 or var.shape != tau.shape or nu.shape != tau.shape:
        raise NoiseError("tau, avar and edf must be 1-D arrays of one length")
    if tau.size < 4:
        raise NoiseError(f"need at least 4 Allan variance points to fit, got {tau.size}")
    if np.any(~np.isfinite(var)) or np.any(var <= 0):
        raise NoiseError("Allan variance must be positive and finite at every tau")
    return tau, var, nu


def _make_problem(tau: FloatArray, var: FloatArray, nu: FloatArray, dt_s: float) -> _Problem:
    """The weighted log-misfit problem of a curve (τ s, AVAR unit², EDF; shape (T,)),
    sampled every ``dt_s`` s: bias-corrected log AVAR, its standard deviation, and the
    range of τc whose Gauss-Markov hump lies inside the curve."""
    half = np.maximum(nu, 1.0) / 2.0
    return _Problem(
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


def _points_per_octave(tau: FloatArray) -> float:
    """Tau density of ``tau`` (shape (T,), s), points per octave, at least 1."""
    span = math.log2(tau[-1] / tau[0]) if tau[-1] > tau[0] else 1.0
    return max(1.0, (tau.size - 1) / max(span, 1e-9))


def _parameter_sd(jac: FloatArray, scale2: float) -> FloatArray:
    """1σ of each θ (shape (P,)) from the Jacobian (shape (T, P)), the covariance
    multiplied by ``scale2`` (misfit and correlation); NaN when it cannot be inverted."""
    try:
        cov = np.linalg.pinv(jac.T @ jac) * scale2
        sd: FloatArray = np.sqrt(np.maximum(np.diag(cov), 0.0))
    except np.linalg.LinAlgError:
        sd = np.full(jac.shape[1], np.nan)
    return sd


def _why_absent(name: str, reason: str, fit_adequacy: Adequacy, bounds: dict[str, float]) -> str:
    """Full reason for an absent term: "ruled out" (with the bound the curve sets) when
    the model is adequate, "not identified" (and where it fails) otherwise."""
    if fit_adequacy.adequate:
        bound = f"; the curve rules out {bounds[name]:.3g} or more" if name in bounds else ""
        return f"ruled out as a separate term: {reason}{bound}"
    failing = ", ".join(f"{t:.3g}" for t in fit_adequacy.failing_tau_s)
    bound = f" (at most {bounds[name]:.3g})" if name in bounds else ""
    return (
        f"not identified{bound}: the model does not describe the curve (outside "
        f"its 3-sigma interval at tau {failing} s), so the data do not rule this "
        f"term out ({reason})"
    )


def _ieee_estimates(
    active: Sequence[str],
    values: dict[str, float],
    sd: FloatArray,
    why: Callable[[str, str], str],
    absent: dict[str, str],
) -> dict[str, TermEstimate]:
    """Each IEEE term's coefficient (√ of the squared one in ``values``) and 1σ (from the
    θ's ``sd``, shape (P,)), or its absence with ``why(name, absent[name])``."""
    out_terms: dict[str, TermEstimate] = {}
    for name in IEEE_TERMS:
        if name in active:
            i = active.index(name)
            coef = math.sqrt(values[name])
            out_terms[name] = TermEstimate(name, coef, coef * float(sd[i]) / 2.0)
        else:
            out_terms[name] = TermEstimate(name, None, None, why(name, absent[name]))
    return out_terms


def _gauss_markov_estimates(
    active: Sequence[str], values: dict[str, float], sd: FloatArray
) -> list[GaussMarkovEstimate]:
    """The fitted Gauss-Markov processes (σ unit, τc s, with 1σ from ``sd``, shape (P,)),
    largest σ first (the main one, the SPEC's single ``gauss_markov`` key)."""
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
    gms.sort(key=lambda g: -(g.sigma or 0.0))
    return gms


def _fit_notes(absent: dict[str, str], fit_adequacy: Adequacy) -> tuple[str, ...]:
    """ "term: reason" of every absent term, after a first note when the model does not
    describe the curve."""
    notes = [f"{k}: {v}" for k, v in absent.items()]
    if not fit_adequacy.adequate:
        notes.insert(
            0,
            f"the noise model does not describe the curve: outside its 3-sigma interval at "
            f"tau {', '.join(f'{t:.3g}' for t in fit_adequacy.failing_tau_s)} s "
            f"(chi2/dof {fit_adequacy.chi2_per_dof:.3g})",
        )
    return tuple(notes)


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
    tau, var, nu = _checked_curve(tau_s, avar, edf)
    problem = _make_problem(tau, var, nu, dt_s)
    if points_per_octave is None:
        points_per_octave = _points_per_octave(tau)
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
    sd = _parameter_sd(jac, max(1.0, chi2 / dof) * correlation)
    values = _theta_dict(active, theta)
    model = problem.model(active, theta)
    fit_adequacy = adequacy(tau, model, var, nu, n_parameters=len(theta))
    bounds = upper_bounds(tau, var, nu)

    def why(name: str, reason: str) -> str:
        return _why_absent(name, reason, fit_adequacy, bounds)

    gms = _gauss_markov_estimates(active, values, sd)
    if gms:
        gm = gms[0]
    else:
        gm = GaussMarkovEstimate(
            None,
            reason=f"no Gauss-Markov signature: {why('gauss_markov', absent['gauss_markov'])}",
        )
    return NoiseFit(
        terms=_ieee_estimates(active, values, sd, why, absent),
        gauss_markov=gm,
        tangent=tangent_readings(tau, np.sqrt(var)),
        dt_s=dt_s,
        chi2=chi2,
        dof=dof,
        notes=_fit_notes(absent, fit_adequacy),
        adequacy=fit_adequacy,
        more_gauss_markov=tuple(gms[1:]),
        bounds={n: b for n, b in bounds.items() if n not in active},
    )
