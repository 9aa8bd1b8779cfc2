"""How well a fitted noise model describes the measured curve: exact χ²_ν tails of each
estimate, adequacy statistics, expected agreement, and upper bounds of absent terms."""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt
from scipy.special import chdtr, chdtrc, chdtri, digamma, polygamma

from imucal.noise.results import Adequacy
from imucal.noise.terms import IEEE_TERMS, ieee_shape

FloatArray = npt.NDArray[np.float64]

#: Adequacy: a tau fails when the model lies outside the curve's 3σ interval there
#: (the estimate's exact χ²_ν tail probability given the model below 0.135 %, one-sided);
#: the model is adequate when at most ADEQUACY_FAIL_FRACTION of the taus fail.
ADEQUACY_FAIL_FRACTION = 0.1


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
