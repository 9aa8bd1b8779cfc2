"""The noise model's terms and their analytic Allan variances (IEEE Std 952-1997 annex C,
Zhang 2008 for the sampled Gauss-Markov process); see :mod:`imucal.noise.model`."""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]

#: Flicker (bias instability) AVAR factor 2 ln 2 / π; ADEV floor = √ of it · B ≈ 0.664 B.
FLICKER_FACTOR = 2.0 * math.log(2.0) / math.pi
#: Gauss-Markov ADEV peak: 0.6174 σ at τ = 1.8926 τc (continuous form).
GM_PEAK_RATIO = 0.6174
GM_PEAK_TAU_RATIO = 1.8926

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
