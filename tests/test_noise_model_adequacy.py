"""Noise model on real-shaped data: a composite log of ADIS16405 magnitude, several
Gauss-Markov processes, adequacy stated, absent only when ruled out, rate random walk
found on a 24-hour record.

We do not have the ADIS16405 3-hour static log here; the stand-in is a composite log
with known terms of that sensor's datasheet magnitude (gyro ARW 2 deg/sqrt(h), bias
stability 0.007 deg/s; accelerometer VRW 0.2 m/s/sqrt(h), bias stability 0.2 mg; 100 Hz,
3 h): white noise, flicker (bias instability, made by 1/sqrt(f) shaping of white noise
in the frequency domain), a rate random walk and two Gauss-Markov processes (a fast one,
as a sensor's internal filtering and thermal loops give, and a slow one).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.signal import lfilter

from imucal.noise.adev import allan_deviation
from imucal.noise.model import (
    FLICKER_FACTOR,
    fit_noise,
    gauss_markov_avar_discrete,
    ieee_shape,
)
from imucal.simulate.sensors import SensorErrorModel
from imucal.simulate.static import StaticUnit, simulate_static

DEG = math.pi / 180.0
RATE_HZ = 100.0
HOURS = 3.0

#: ADIS16405-magnitude composite terms (rad/s and m/s² based).
ADIS_GYRO = {"N": 2.0 / 60.0 * DEG, "B": 0.007 * DEG / 0.664, "K": 2e-6,
             "gm": [(0.02 * DEG, 3.0), (0.01 * DEG, 400.0)]}  # fmt: skip
ADIS_ACCEL = {"N": 0.2 / 60.0, "B": 0.2e-3 * 9.80665 / 0.664, "K": 2e-5,
              "gm": [(2e-3, 2.0), (1e-3, 600.0)]}  # fmt: skip


def _gauss_markov(rng: np.random.Generator, n: int, sigma: float, tau_c: float) -> np.ndarray:
    phi = math.exp(-1.0 / (RATE_HZ * tau_c))
    drive = rng.standard_normal(n) * sigma * math.sqrt(1.0 - phi**2)
    return np.asarray(lfilter([1.0], [1.0, -phi], drive))


def _flicker(rng: np.random.Generator, n: int, b: float) -> np.ndarray:
    """Flicker (1/f) rate noise whose flat Allan deviation is 0.664 b."""
    spectrum = np.fft.rfft(rng.standard_normal(n))
    f = np.fft.rfftfreq(n)
    spectrum[1:] /= np.sqrt(f[1:] / f[1])
    spectrum[0] = 0.0
    x = np.fft.irfft(spectrum, n)
    level = allan_deviation(x[:, None], RATE_HZ, [1.0, 10.0, 100.0]).avar[:, 0]
    return x * b * math.sqrt(FLICKER_FACTOR) / math.sqrt(float(np.mean(level)))


def composite(seed: int, terms: dict) -> np.ndarray:  # type: ignore[type-arg]
    """One channel of the stand-in log, shape (N,)."""
    rng = np.random.default_rng(seed)
    n = round(HOURS * 3600 * RATE_HZ)
    x = terms["N"] * math.sqrt(RATE_HZ) * rng.standard_normal(n)
    x += _flicker(rng, n, terms["B"])
    x += np.cumsum(terms["K"] / math.sqrt(RATE_HZ) * rng.standard_normal(n))
    for sigma, tau_c in terms["gm"]:
        x += _gauss_markov(rng, n, sigma, tau_c)
    return x


@pytest.fixture(scope="module")
def standin() -> dict[str, tuple]:  # type: ignore[type-arg]
    out = {}
    for seed in (0, 1):
        for name, terms in (("gyro", ADIS_GYRO), ("accel", ADIS_ACCEL)):
            x = composite(seed, terms)
            allan = allan_deviation(x[:, None], RATE_HZ, "octave")
            fit = fit_noise(allan.tau_s, allan.avar[:, 0], allan.edf[:, 0], dt_s=1 / RATE_HZ)
            out[f"{name}{seed}"] = (allan, fit)
    return out


def test_white_noise_agrees_with_the_curve_on_its_slope(standin) -> None:  # type: ignore[no-untyped-def]
    """N within 6 % of sigma(tau) sqrt(tau) wherever the local slope is -1/2 +- 0.05."""
    for key, (allan, fit) in standin.items():
        adev, tau = allan.adev[:, 0], allan.tau_s
        slope = np.gradient(np.log(adev), np.log(tau))
        on = np.abs(slope + 0.5) <= 0.05
        assert on.sum() >= 4, key
        n = fit.terms["white_noise_density"].value
        assert n is not None
        err = np.abs(n / (adev[on] * np.sqrt(tau[on])) - 1.0)
        assert err.max() < 0.06, (key, err)


def test_model_follows_the_curve_and_says_how_well(standin) -> None:  # type: ignore[no-untyped-def]
    """Within 10 % of the curve wherever the curve itself is known to better than 10 %
    (1-sigma interval), at >= 90 % of all taus on average; adequacy stated."""
    overall = []
    for key, (allan, fit) in standin.items():
        a = fit.adequacy
        assert a is not None and a.adequate, (key, a)
        model = np.sqrt(fit.model_avar(allan.tau_s))
        ratio = model / allan.adev[:, 0]
        precise = (allan.ci_high[:, 0] / allan.adev[:, 0] - 1.0) < 0.1
        assert np.mean(np.abs(ratio[precise] - 1.0) <= 0.1) >= 0.9, (key, ratio)
        assert a.within_10_percent == pytest.approx(np.mean(np.abs(ratio - 1.0) <= 0.1))
        overall.append(a.within_10_percent)
    # over every tau (the last octaves scatter by 15-40 % themselves): measured 0.79-0.89
    assert np.mean(overall) >= 0.8


def _true_avar(tau: np.ndarray, terms: dict) -> np.ndarray:  # type: ignore[type-arg]
    """The stand-in's own model (the terms it was made of), unit²."""
    avar = terms["N"] ** 2 / tau + FLICKER_FACTOR * terms["B"] ** 2 + terms["K"] ** 2 * tau / 3
    for sigma, tau_c in terms["gm"]:
        avar = avar + gauss_markov_avar_discrete(tau, sigma, tau_c, 1.0 / RATE_HZ)
    return np.asarray(avar)


def test_ten_percent_at_ninety_percent_of_taus_is_beyond_a_3h_record(standin) -> None:  # type: ignore[no-untyped-def]
    """The issue's target (model within 10 % of the curve at >= 90 % of the taus) judged
    with the truth itself: the stand-in's own terms are within 10 % of its curve at only
    74-89 % of the 19 octave taus (seeds 0 and 1 here; over seeds 0-3 and both sensors
    mean 0.82, never 0.9): at the last five octaves (EDF ~80 down to 2-4) a curve scatters by
    8-45 % around its truth. A model that met the target here would be fitting that
    scatter; the fit is as close to the curve as the truth is (mean 0.87 against 0.82)."""
    truth_scores, fit_scores = [], []
    for key, (allan, fit) in standin.items():
        terms = ADIS_GYRO if key.startswith("gyro") else ADIS_ACCEL
        truth = np.sqrt(_true_avar(allan.tau_s, terms) / allan.avar[:, 0])
        within = np.abs(truth - 1.0) <= 0.1
        truth_scores.append(float(np.mean(within)))
        fit_scores.append(fit.adequacy.within_10_percent)
        # the truth is within 10 % wherever 10 % is more than twice the curve's own
        # 1-sigma half-width (the first 14 taus), and not at the last five
        precise = (allan.ci_high[:, 0] / allan.adev[:, 0] - 1.0) < 0.05
        assert within[precise].all() and precise.sum() >= 13, key
        assert np.mean(within[-5:]) <= 0.6, key
        assert truth_scores[-1] < 0.9, key
        # the fit says what an exactly right model would score: 0.85 here (seen: 0.82)
        expected = fit.adequacy.within_10_percent_expected
        assert 0.78 <= expected <= 0.86, key
        rng = np.random.default_rng(7)  # the closed form against chi-square draws
        nu = allan.edf[:, 0]
        ratio = np.sqrt(nu[:, None] / rng.chisquare(nu[:, None], (nu.size, 20_000)))
        assert expected == pytest.approx(np.mean(np.abs(ratio - 1.0) <= 0.1), abs=0.005)
    assert np.mean(fit_scores) >= np.mean(truth_scores) - 0.02
    assert np.mean(truth_scores) == pytest.approx(0.82, abs=0.06)


def test_inadequate_model_is_said_with_its_taus(standin) -> None:  # type: ignore[no-untyped-def]
    allan, _ = standin["gyro0"]
    fit = fit_noise(
        allan.tau_s,
        allan.avar[:, 0],
        allan.edf[:, 0],
        dt_s=1 / RATE_HZ,
        terms=("white_noise_density", "random_walk"),
    )
    a = fit.adequacy
    assert a is not None and not a.adequate and len(a.failing_tau_s) >= 3
    assert "does not describe the curve" in fit.notes[0]
    reason = fit.terms["bias_instability"].reason or ""
    assert reason.startswith("not identified") and "do not rule this term out" in reason


def test_absent_means_ruled_out_above_a_bound() -> None:
    """White noise alone: K is absent and bounded; a K at twice that bound is found."""
    dt = 0.01
    tau = dt * 2.0 ** np.arange(0, 20)
    edf = np.maximum(1e6 / 2.0 ** np.arange(0, 20), 4.0)
    white = 1e-3**2 * ieee_shape("white_noise_density", tau)
    fit = fit_noise(tau, white, edf, dt_s=dt)
    assert fit.terms["random_walk"].value is None
    assert (fit.terms["random_walk"].reason or "").startswith("ruled out")
    bound = fit.bounds["random_walk"]
    walked = white + (2.0 * bound) ** 2 * ieee_shape("random_walk", tau)
    again = fit_noise(tau, walked, edf, dt_s=dt)
    assert again.terms["random_walk"].value == pytest.approx(2.0 * bound, rel=0.1)


def test_two_gauss_markov_processes_recovered() -> None:
    dt = 0.01
    tau = dt * 2.0 ** np.arange(0, 24)
    avar = (
        1e-3**2 / tau
        + gauss_markov_avar_discrete(tau, 2e-3, 2.0, dt)
        + gauss_markov_avar_discrete(tau, 1e-3, 600.0, dt)
    )
    fit = fit_noise(tau, avar, np.full(tau.size, 1e6), dt_s=dt)
    found = sorted((g.tau_c, g.sigma) for g in fit.all_gauss_markov)
    assert len(found) == 2
    assert found[0][0] == pytest.approx(2.0, rel=0.02) and found[0][1] == pytest.approx(
        2e-3, rel=0.02
    )
    assert found[1][0] == pytest.approx(600.0, rel=0.02) and found[1][1] == pytest.approx(
        1e-3, rel=0.02
    )
    assert fit.gauss_markov.sigma == pytest.approx(2e-3, rel=0.02)  # the largest is the main one
    assert fit.adequacy is not None and fit.adequacy.adequate


#: The issue's 24-h case: gyro with K = 1.2e-6 rad/s^1.5 beside white noise and a
#: Gauss-Markov bias (LY510 class), simulated at 1 Hz (for tau >= 1 s the Allan variance
#: of a faster log has the same distribution; see tests/test_allan_validation.py).
K_TRUE = 1.2e-6
GYRO_24H = SensorErrorModel(
    white_noise_density=[0.017 * DEG] * 3,
    random_walk=[K_TRUE] * 3,
    gm_sigma=[0.01 * DEG] * 3,
    gm_tau_c=[200.0] * 3,
)
ACCEL_24H = SensorErrorModel(
    white_noise_density=[1.5e-3] * 3,
    random_walk=[0.0] * 3,
    gm_sigma=[0.0] * 3,
    gm_tau_c=[math.inf] * 3,
)


#: The 24-h test set: seeds 0-19, three axes each (60 records with K, 60 without).
SEEDS_24H = range(20)


def _oracle_k(tau: np.ndarray, avar: np.ndarray, edf: np.ndarray) -> float:
    """K fitted alone with N and the Gauss-Markov process given their true values (the
    same bias-corrected log misfit as the fit): what one record allows at best."""
    from scipy.optimize import minimize_scalar
    from scipy.special import digamma, polygamma

    known = (0.017 * DEG) ** 2 / tau + gauss_markov_avar_discrete(tau, 0.01 * DEG, 200.0, 1.0)
    half = edf / 2.0
    target = np.log(avar) - (digamma(half) - np.log(half))
    scale = np.sqrt(polygamma(1, half))

    def chi2(log_k: float) -> float:
        model = known + math.exp(2.0 * log_k) * tau / 3.0
        return float(np.sum(((np.log(model) - target) / scale) ** 2))

    found = minimize_scalar(chi2, bounds=(math.log(1e-8), math.log(1e-4)), method="bounded")
    return math.exp(float(found.x))


def test_rate_random_walk_found_on_a_24h_log() -> None:
    """60 24-h records with K = 1.2e-6 (seeds 0-19 x three axes) and 60 without.

    One record fixes K only to about +-26 % (1 sigma): even an oracle that knows N, sigma
    and tau_c and fits K alone is within 30 % on only 42 of the 60 (70 %), so "within
    30 %" cannot hold on every record. Measured with the 2.5-sigma selection threshold:
    K found on 55 of 60 and within 30 % on 42 (the oracle's 42; with the former 3-sigma
    threshold found on 47, within 30 % on 36), invented on 1 of the 60 records without
    it; Gauss-Markov sigma within 15 % and tau_c within 40 % on all 60.
    """
    no_walk = SensorErrorModel(
        white_noise_density=GYRO_24H.white_noise_density,
        random_walk=[0.0] * 3,
        gm_sigma=GYRO_24H.gm_sigma,
        gm_tau_c=GYRO_24H.gm_tau_c,
    )
    found = k_ok = oracle_ok = sigma_ok = tau_ok = invented = 0
    for seed in SEEDS_24H:
        for gyro in (GYRO_24H, no_walk):
            sim = simulate_static(
                StaticUnit("g", ACCEL_24H, gyro), duration_s=86_400.0, rate_hz=1.0, seed=seed
            )
            allan = allan_deviation(sim.gyro, 1.0, "octave")  # type: ignore[arg-type]
            for c in range(3):
                tau, avar, edf = allan.tau_s, allan.avar[:, c], allan.edf[:, c]
                fit = fit_noise(tau, avar, edf, dt_s=1.0)
                k = fit.terms["random_walk"].value
                if gyro is no_walk:
                    invented += k is not None
                    continue
                found += k is not None
                k_ok += k is not None and abs(k / K_TRUE - 1.0) <= 0.3
                oracle_ok += abs(_oracle_k(tau, avar, edf) / K_TRUE - 1.0) <= 0.3
                gm = fit.gauss_markov
                assert gm.sigma is not None and gm.tau_c is not None
                sigma_ok += abs(gm.sigma / (0.01 * DEG) - 1.0) <= 0.15
                tau_ok += abs(gm.tau_c / 200.0 - 1.0) <= 0.4
    records = 3 * len(SEEDS_24H)
    assert sigma_ok == records and tau_ok == records
    assert found >= 52 and invented <= 2
    assert 38 <= oracle_ok <= 46  # the limit of one record (measured 42)
    assert k_ok >= oracle_ok - 3  # the fit reaches it (measured 42)
