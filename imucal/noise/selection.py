"""Choice of the noise model's terms: forward by likelihood ratio, backward, adequacy repair
(:func:`_select`; the criterion is stated in :mod:`imucal.noise.model`)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from imucal.errors import NoiseError
from imucal.noise.adequacy import TAIL_3SIGMA, _tail
from imucal.noise.problem import _fit, _n_gm, _Problem, _start_without, _theta_dict
from imucal.noise.terms import ALL_TERMS, GM_TERMS

FloatArray = npt.NDArray[np.float64]

#: Likelihood-ratio thresholds (Δχ²) for keeping a one-parameter term (2.5σ, p 1.2 %) and
#: a Gauss-Markov pair (3σ). 2.5σ rather than 3σ for one parameter: on 60 simulated 24-h
#: records with a rate random walk K it finds K on 55 (47 at 3σ) and within 30 % on 42,
#: as often as an oracle fitting K alone with the other terms known (36 at 3σ), while it
#: invents K on 1 of 60 records without one (tests/test_noise_model_adequacy.py).
KEEP_DCHI2 = {1: 6.25, 2: 11.83}
#: The thresholds' significance, for the reasons written with absent terms.
KEEP_SIGMA = {1: "2.5 sigma", 2: "3 sigma"}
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


@dataclass(frozen=True)
class _Model:
    """One fitted set of terms.

    Attributes
    ----------
    names
        Active term names, in ``ALL_TERMS`` order.
    theta
        Log squared coefficients, then log τc (s) of each Gauss-Markov term, shape (P,).
    chi2
        Misfit χ² of the fit.
    jac
        Jacobian of the residuals in θ, shape (T, P).
    """

    names: list[str]
    theta: FloatArray
    chi2: float
    jac: FloatArray


@dataclass(frozen=True)
class _Context:
    """What every step of the selection reads.

    Attributes
    ----------
    problem
        The curve's misfit problem.
    candidates
        Terms the caller allows.
    span
        "between tau … s and … s", for the reasons.
    inflation
        Misfit scale (χ²/dof of the most flexible model, at least 1).
    correlation
        Divisor of Δχ² for correlated neighbouring taus.
    """

    problem: _Problem
    candidates: Sequence[str]
    span: str
    inflation: float
    correlation: float


def _n_parameters(name: str) -> int:
    """Parameters a term adds: 2 for a Gauss-Markov pair (σ, τc), else 1."""
    return 2 if name in GM_TERMS else 1


def _best_single(problem: _Problem, candidates: Sequence[str]) -> _Model:
    """The single term (without prerequisite, Gauss-Markov hump inside the curve) of
    smallest χ²; raises :class:`NoiseError` when there is none."""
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
    return _Model(active, theta, chi2, jac)


def _inflation(problem: _Problem, candidates: Sequence[str], tau: FloatArray) -> float:
    """Misfit scale from the most flexible model (all candidates but a second
    Gauss-Markov process): χ²/dof, at least 1. A poor intermediate model must not make
    every improvement look small."""
    flexible = [c for c in candidates if c != "gauss_markov_2"]
    _, chi2_full, _ = _fit(problem, flexible)
    n_full = len(flexible) + _n_gm(flexible)
    return max(1.0, chi2_full / max(1, tau.size - n_full))


def _trial(ctx: _Context, active: Sequence[str], name: str) -> tuple[_Model, str | None]:
    """Fit ``active`` plus ``name``; the reason it cannot enter (a Gauss-Markov hump
    outside the curve, a share below ``MIN_SHARE`` everywhere), or ``None``."""
    names = _ordered([*active, name])
    th, c2, jc = _fit(ctx.problem, names)
    model = _Model(names, th, c2, jc)
    if name in GM_TERMS and _gm_at_edge(ctx.problem, names, th) is not None:
        return model, _edge_reason(ctx.problem, names, th, name)
    share = _shares(ctx.problem, names, th)[name]
    if share < MIN_SHARE:
        return model, f"never more than {100 * share:.1f} % of the Allan variance {ctx.span}"
    return model, None


def _blocked(ctx: _Context, active: Sequence[str], name: str) -> str | None:
    """Why ``name`` is not tried yet (its prerequisite is a candidate not in the model)."""
    needs = PREREQUISITE.get(name)
    if needs is not None and needs in ctx.candidates and needs not in active:
        return f"not tried: it enters only on top of {needs}"
    return None


def _not_needed(delta: float, n_par: int) -> str:
    """Reason for a term that adding lowers the misfit by only ``delta`` (scaled Δχ²)."""
    return (
        "not needed: adding it "
        + (
            f"lowers the misfit by only {delta:.1f}"
            if delta >= 0.05
            else "does not lower the misfit"
        )
        + f" (threshold {KEEP_DCHI2[n_par]:.3g}, {KEEP_SIGMA[n_par]})"
    )


def _redundant(delta: float, n_par: int) -> str:
    """Reason for a term whose removal raises the misfit by only ``delta``."""
    return (
        "not needed: the other terms explain it (dropping it "
        + (
            f"raises the misfit by only {delta:.1f}"
            if delta >= 0.05
            else "does not raise the misfit"
        )
        + f", threshold {KEEP_DCHI2[n_par]:.3g}, {KEEP_SIGMA[n_par]})"
    )


def _forward_trials(
    ctx: _Context, current: _Model, reasons: dict[str, str]
) -> list[tuple[float, str, _Model]]:
    """Every term that would pay on top of ``current``: (scaled Δχ², name, model); the
    others' reasons go into ``reasons``. A second Gauss-Markov process only when no
    simpler term pays (it would stand in for a random walk or a ramp): tried last."""
    trials: list[tuple[float, str, _Model]] = []
    for name in sorted(ctx.candidates, key=lambda n: n == "gauss_markov_2"):
        if name in current.names:
            continue
        if name == "gauss_markov_2" and trials:
            reasons[name] = "not tried: a simpler term explains the curve better"
            continue
        why = _blocked(ctx, current.names, name)
        if why is not None:
            reasons[name] = why
            continue
        model, why = _trial(ctx, current.names, name)
        n_par = _n_parameters(name)
        delta = (current.chi2 - model.chi2) / ctx.inflation / ctx.correlation
        if why is not None:
            reasons[name] = why
        elif delta < KEEP_DCHI2[n_par]:
            reasons[name] = _not_needed(delta, n_par)
        else:
            trials.append((delta, name, model))
    return trials


def _forward(ctx: _Context, current: _Model, reasons: dict[str, str]) -> _Model:
    """Add the term that lowers χ² most while one pays (step 1 of :func:`_select`)."""
    while True:
        trials = _forward_trials(ctx, current, reasons)
        if not trials:
            return current
        _, name, current = max(trials, key=lambda t: t[0])
        reasons.pop(name, None)


def _backward(ctx: _Context, current: _Model, reasons: dict[str, str]) -> _Model:
    """Drop, one at a time, a term made redundant by later ones (step 2)."""
    changed = True
    while changed and len(current.names) > 1:
        changed = False
        values = _theta_dict(current.names, current.theta)
        for name in list(current.names):
            rest = [n for n in current.names if n != name]
            if any(PREREQUISITE.get(n) == name for n in rest):
                continue
            th, c2, jc = _fit(ctx.problem, rest, _start_without(values, rest))
            n_par = _n_parameters(name)
            delta = (c2 - current.chi2) / ctx.inflation / ctx.correlation
            if delta < KEEP_DCHI2[n_par]:
                reasons[name] = _redundant(delta, n_par)
                current = _Model(rest, th, c2, jc)
                changed = True
                break
    return current


def _repair(ctx: _Context, current: _Model, reasons: dict[str, str]) -> _Model:
    """While taus lie outside the 3σ interval, add the term that removes most of those
    failures, if one does (step 3)."""
    failing = _failing(ctx.problem, current.names, current.theta)
    while failing > 0:
        options = []
        for name in ctx.candidates:
            if name in current.names or _blocked(ctx, current.names, name) is not None:
                continue
            model, why = _trial(ctx, current.names, name)
            if why is not None:
                continue
            options.append((_failing(ctx.problem, model.names, model.theta), name, model))
        if not options:
            break
        fails, name, model = min(options, key=lambda o: (o[0], o[1] == "gauss_markov_2", o[2].chi2))
        if fails >= failing:
            break
        current, failing = model, fails
        reasons.pop(name, None)
    return current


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

    Parameters
    ----------
    problem
        The curve's misfit problem (τ, bias-corrected log AVAR, its scale).
    candidates
        Terms allowed, in ``ALL_TERMS`` order.
    tau
        Averaging times, shape (T,), s.
    correlation
        Divisor of Δχ² for correlated neighbouring taus (``SELECTION_CORRELATION`` times
        the points per octave).

    Returns
    -------
    names, theta, chi2, jac, reasons
        The chosen terms, their θ (shape (P,): log squared coefficients, then log τc in
        s), χ², the Jacobian (shape (T, P)) and term -> why it is absent.
    """
    span = f"between tau {tau[0]:.3g} s and {tau[-1]:.3g} s"
    reasons: dict[str, str] = {}
    current = _best_single(problem, candidates)
    ctx = _Context(problem, candidates, span, _inflation(problem, candidates, tau), correlation)
    current = _forward(ctx, current, reasons)
    current = _backward(ctx, current, reasons)
    edge = _gm_at_edge(problem, current.names, current.theta)
    if edge is not None:
        # a hump slid out of the curve while other terms were fitted: select again
        # without that Gauss-Markov term (and those after it)
        cut = GM_TERMS.index(edge)
        rest = [n for n in candidates if n not in GM_TERMS[cut:]]
        reason = _edge_reason(problem, current.names, current.theta, edge)
        names, theta, chi2, jac, reasons = _select(problem, rest, tau, correlation)
        current = _Model(names, theta, chi2, jac)
        for name in GM_TERMS[cut:]:
            reasons[name] = reason
    current = _repair(ctx, current, reasons)
    for name in candidates:
        if name not in current.names and name not in reasons:
            reasons[name] = "not needed by the curve"
    return current.names, current.theta, current.chi2, current.jac, reasons
