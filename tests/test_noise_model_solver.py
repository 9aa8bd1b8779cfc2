"""The noise fit's own solvers against scipy's (the independent implementation).

``imucal.noise.model`` fits with its own Lawson-Hanson NNLS (one problem and a stack of
them) and a bounded Levenberg-Marquardt, because scipy's general trust-region code cost
most of the fit's time and ``scipy.optimize`` ~0.15-0.4 s to import. They must find what
``scipy.optimize.nnls`` and ``scipy.optimize.least_squares`` find; the analytic Jacobian
must equal finite differences; the fitted models must be optima that scipy's solver,
started there, cannot improve.
"""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import least_squares, nnls

from imucal.noise.model import (
    ALL_TERMS,
    _box_least_squares,
    _fit,
    _nnls,
    _nnls_stack,
    _Problem,
    fit_noise,
    gauss_markov_avar_discrete,
    ieee_shape,
)


@settings(max_examples=60, deadline=None)
@given(
    st.integers(min_value=0, max_value=2**32 - 1),
    st.integers(min_value=1, max_value=7),
    st.integers(min_value=8, max_value=30),
)
def test_nnls_equals_scipy(seed: int, n: int, rows: int) -> None:
    rng = np.random.default_rng(seed)
    a = rng.standard_normal((4, rows, n))
    b = rng.standard_normal(rows)
    stacked = _nnls_stack(a, b, 50 * n)
    for g in range(4):
        ref, _ = nnls(a[g], b)
        one = _nnls(a[g], b, 50 * n)
        assert np.allclose(one, ref, rtol=1e-8, atol=1e-10)
        assert np.allclose(stacked[g], ref, rtol=1e-8, atol=1e-10)


def _curve_problem(seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A noisy composite Allan variance: white + GM + random walk, octave taus."""
    rng = np.random.default_rng(seed)
    dt = 0.01
    tau = dt * 2.0 ** np.arange(0, 22)
    edf = np.maximum(3e6 / 2.0 ** np.arange(0, 22), 3.0)
    avar = (
        1e-4 / tau
        + gauss_markov_avar_discrete(tau, 2e-3, 30.0, dt)
        + (1e-6) ** 2 * ieee_shape("random_walk", tau)
    )
    avar = avar * rng.chisquare(edf) / edf
    return tau, avar, edf


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_box_least_squares_equals_scipy(seed: int) -> None:
    """Random bounded problems (a sum of exponentials), some with bounds active."""
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, 4.0, 25)
    y = 2.0 * np.exp(-1.3 * t) + 0.5 * np.exp(-0.2 * t) + 0.01 * rng.standard_normal(25)

    def fun(p: np.ndarray) -> np.ndarray:
        return np.asarray(p[0] * np.exp(-p[1] * t) + p[2] * np.exp(-p[3] * t) - y)

    def jac(p: np.ndarray) -> np.ndarray:
        e1, e2 = np.exp(-p[1] * t), np.exp(-p[3] * t)
        return np.column_stack([e1, -p[0] * t * e1, e2, -p[2] * t * e2])

    upper_rate = 1.0 if seed % 2 else 5.0  # an odd seed holds the fast rate at its bound
    lower = np.array([0.0, 0.5, 0.0, 0.01])
    upper = np.array([10.0, upper_rate, 10.0, 0.4])
    x0 = np.array([1.0, 0.9, 1.0, 0.1])
    ours = _box_least_squares(fun, jac, x0, lower, upper)
    ref = least_squares(fun, x0, jac=jac, bounds=(lower, upper), method="trf")
    assert float(ours.fun @ ours.fun) == pytest.approx(float(ref.fun @ ref.fun), rel=1e-6)
    assert np.allclose(ours.x, ref.x, rtol=1e-4, atol=1e-6)
    if seed % 2:
        assert ours.x[1] == pytest.approx(upper_rate)


def _problem(tau: np.ndarray, avar: np.ndarray, edf: np.ndarray, dt: float) -> _Problem:
    from scipy.special import digamma, polygamma

    half = edf / 2.0
    return _Problem(
        tau=tau,
        target=np.log(avar) - (digamma(half) - np.log(half)),
        scale=np.sqrt(polygamma(1, half)),
        dt_s=dt,
        tau_c_bounds=(float(tau[2]) / 1.8926, float(tau[-2]) / 1.8926),
        avar=avar,
        edf=edf,
    )


@pytest.mark.parametrize("seed", [0, 1])
def test_analytic_jacobian_equals_finite_differences(seed: int) -> None:
    tau, avar, edf = _curve_problem(seed)
    problem = _problem(tau, avar, edf, 0.01)
    names = ["white_noise_density", "random_walk", "gauss_markov"]
    theta = np.array([np.log(1e-4), np.log(1e-12), np.log(4e-6), np.log(30.0)])
    jac = problem.jacobian(names, theta)
    numeric = np.empty_like(jac)
    for k in range(theta.size):  # central differences, step 1e-6 in each log-parameter
        step = np.zeros_like(theta)
        step[k] = 1e-6
        up, down = problem.residual(names, theta + step), problem.residual(names, theta - step)
        numeric[:, k] = (up - down) / 2e-6
    err = np.abs(jac - numeric) / np.maximum(np.abs(numeric).max(axis=0), 1e-300)
    assert err.max() < 1e-6, err.max(axis=0)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_fitted_model_is_an_optimum_scipy_cannot_improve(seed: int) -> None:
    """The chosen model's parameters, refined further by scipy's trust-region solver
    from there: the misfit falls by less than 1e-6 of itself and no parameter that
    matters moves by more than 1e-3."""
    tau, avar, edf = _curve_problem(seed)
    fit = fit_noise(tau, avar, edf, dt_s=0.01)
    names = [n for n in ALL_TERMS if n in fit.terms and fit.terms[n].value is not None]
    names += ["gauss_markov"] if fit.gauss_markov.sigma is not None else []
    problem = _problem(tau, avar, edf, 0.01)
    theta, chi2, _ = _fit(problem, names)
    assert chi2 == pytest.approx(fit.chi2, rel=1e-9)
    ref = least_squares(
        lambda th: problem.residual(names, th),
        theta,
        bounds=(theta - 5.0, theta + 5.0),
        method="trf",
        xtol=1e-12,
        ftol=1e-12,
    )
    assert float(ref.fun @ ref.fun) >= chi2 * (1.0 - 1e-6)
    assert np.allclose(ref.x, theta, atol=1e-3)


def test_the_fit_does_not_import_scipy_optimize() -> None:
    """scipy.optimize costs 0.15-0.4 s to import, as much as the whole fit now takes."""
    code = (
        "import sys, numpy as np\n"
        "from imucal.noise.model import fit_noise\n"
        "tau = 0.01 * 2.0 ** np.arange(12)\n"
        "fit_noise(tau, 1e-4 / tau, np.full(12, 1e4), dt_s=0.01)\n"
        "print('scipy.optimize' in sys.modules)\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "False"
