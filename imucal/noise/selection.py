"""Choice of the noise model's terms: forward by likelihood ratio, backward, adequacy repair
(:func:`_select`; the criterion is stated in :mod:`imucal.noise.model`)."""

from __future__ import annotations

import math
from collections.abc import Sequence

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
