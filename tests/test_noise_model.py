"""Noise model: analytic Allan variances, exact recovery from model curves, absent terms."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from imucal.noise.model import (
    FLICKER_FACTOR,
    fit_noise,
    gauss_markov_avar_continuous,
    gauss_markov_avar_discrete,
    ieee_shape,
    tangent_readings,
)


def _avar_from_autocovariance(m: int, sigma: float, phi: float) -> float:
    """AVAR of sample means of an AR(1) sequence by brute force from R(j) = s^2 phi^|j|."""
    i = np.arange(3 * m)
    r = sigma**2 * phi ** np.abs(i[:, None] - i[None, :])
    w = np.zeros(3 * m)
    w[:m], w[m : 2 * m] = -1.0 / m, 1.0 / m  # y2 - y1
    return float(w @ r @ w) / 2.0


@pytest.mark.parametrize("m", [1, 2, 5, 17, 60])
@pytest.mark.parametrize("tau_c", [0.5, 3.0, 40.0])
def test_discrete_gauss_markov_is_exact(m: int, tau_c: float) -> None:
    dt = 0.1
    expected = _avar_from_autocovariance(m, 2.0, math.exp(-dt / tau_c))
    got = gauss_markov_avar_discrete(np.array([m * dt]), 2.0, tau_c, dt)[0]
    assert got == pytest.approx(expected, rel=1e-9)


def test_continuous_limit_and_peak() -> None:
    tau_c = 100.0
    tau = np.geomspace(1.0, 1e5, 400)
    cont = gauss_markov_avar_continuous(tau, 1.0, tau_c)
    disc = gauss_markov_avar_discrete(tau, 1.0, tau_c, 0.001)
    np.testing.assert_allclose(disc, cont, rtol=1e-4)
    k = int(np.argmax(cont))
    assert math.sqrt(cont[k]) == pytest.approx(0.6174, abs=2e-4)
    assert tau[k] / tau_c == pytest.approx(1.8926, rel=0.02)
    # limits: random-walk-like 2 s^2 tau / (3 tau_c) for tau << tau_c, white-like after
    small = gauss_markov_avar_continuous(np.array([1e-3]), 1.0, tau_c)[0]
    assert small == pytest.approx(2 * 1e-3 / (3 * tau_c), rel=1e-3)
    large = gauss_markov_avar_continuous(np.array([1e7]), 1.0, tau_c)[0]
    assert large == pytest.approx(2 * tau_c / 1e7, rel=1e-4)
    # where the two forms differ: near one sample the discrete mean is not the integral
    near = gauss_markov_avar_discrete(np.array([1.0]), 1.0, 1.0, 1.0)[0]
    assert abs(near / gauss_markov_avar_continuous(np.array([1.0]), 1.0, 1.0)[0] - 1) > 0.1


def test_ieee_shapes() -> None:
    tau = np.array([1.0, 3.0])
    assert ieee_shape("white_noise_density", tau) == pytest.approx([1.0, 1 / 3])
    assert ieee_shape("random_walk", tau)[1] == pytest.approx(1.0)  # K read at tau = 3 s
    assert math.sqrt(FLICKER_FACTOR) == pytest.approx(0.664, abs=5e-4)


def _curve(tau: np.ndarray, dt: float, **p: float) -> np.ndarray:
    avar = np.zeros_like(tau)
    for name in (
        "quantization",
        "white_noise_density",
        "bias_instability",
        "random_walk",
        "rate_ramp",
    ):
        if name in p:
            avar += p[name] ** 2 * ieee_shape(name, tau)
    if "sigma" in p:
        avar += gauss_markov_avar_discrete(tau, p["sigma"], p["tau_c"], dt)
    return avar


@settings(max_examples=20, deadline=None)
@given(
    n=st.floats(1e-5, 1e-2),
    k_ratio=st.floats(0.3, 3.0),
    gm_ratio=st.floats(2.0, 10.0),
    tau_c=st.floats(30.0, 3000.0),
)
# once ran scipy's NNLS out of iterations (badly scaled columns)
@example(n=0.0078125, k_ratio=0.75, gm_ratio=5.0, tau_c=2446.0)
def test_exact_curve_recovered(n: float, k_ratio: float, gm_ratio: float, tau_c: float) -> None:
    """A noise-free model curve gives back its parameters (edf large)."""
    dt = 0.01
    tau = dt * 2.0 ** np.arange(0, 24)
    # scale K and GM so that each dominates somewhere on the curve
    sigma = gm_ratio * n / math.sqrt(tau_c)
    k = k_ratio * sigma / (tau_c * 30.0) ** 0.5
    avar = _curve(tau, dt, white_noise_density=n, random_walk=k, sigma=sigma, tau_c=tau_c)
    fit = fit_noise(tau, avar, np.full(tau.size, 1e6), dt_s=dt)
    assert fit.terms["white_noise_density"].value == pytest.approx(n, rel=1e-3)
    gm = fit.gauss_markov
    assert gm.sigma == pytest.approx(sigma, rel=2e-2)
    assert gm.tau_c == pytest.approx(tau_c, rel=2e-2)
    assert fit.terms["random_walk"].value == pytest.approx(k, rel=5e-2)
    assert fit.terms["bias_instability"].value is None
    assert fit.terms["quantization"].value is None


def test_ieee_terms_recovered_and_absent_reasons() -> None:
    dt = 0.01
    tau = dt * 2.0 ** np.arange(0, 24)
    p = {
        "quantization": 1e-4,
        "white_noise_density": 1e-3,
        "bias_instability": 3e-4,
        "random_walk": 1e-6,
    }
    avar = _curve(tau, dt, **p)
    fit = fit_noise(tau, avar, np.full(tau.size, 1e5), dt_s=dt)
    for name, value in p.items():
        assert fit.terms[name].value == pytest.approx(value, rel=0.02), name
        sigma = fit.terms[name].sigma
        assert sigma is not None and 0 < sigma < value
    assert fit.terms["rate_ramp"].value is None
    assert fit.terms["rate_ramp"].reason
    assert fit.gauss_markov.sigma is None and "no Gauss-Markov signature" in str(
        fit.gauss_markov.reason
    )
    # pure white noise: nothing else is invented
    white = fit_noise(
        tau, _curve(tau, dt, white_noise_density=1e-3), np.full(tau.size, 50.0), dt_s=dt
    )
    assert [n for n, t in white.terms.items() if t.value is not None] == ["white_noise_density"]
    assert white.gauss_markov.sigma is None


def test_tangent_readings() -> None:
    tau = 2.0 ** np.arange(-4, 14)
    n, b, k = 1e-3, 1e-4, 1e-6
    adev = np.sqrt(_curve(tau, 0.01, white_noise_density=n, bias_instability=b, random_walk=k))
    t = tangent_readings(tau, adev)
    assert t.white_noise_density == pytest.approx(n, rel=0.05)  # from above: other terms add
    assert t.white_noise_density >= n
    assert t.random_walk >= k
    assert t.bias_instability >= b


def test_bad_input() -> None:
    from imucal.errors import NoiseError

    with pytest.raises(NoiseError, match="at least 4"):
        fit_noise(np.array([1.0, 2.0]), np.array([1.0, 0.5]), np.array([9.0, 9.0]), dt_s=1.0)
    with pytest.raises(NoiseError, match="positive"):
        fit_noise(np.arange(1.0, 6.0), np.array([1.0, 0.5, 0.0, 1, 1]), np.ones(5), dt_s=1.0)
