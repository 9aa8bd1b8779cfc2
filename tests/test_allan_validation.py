"""Validation of ``imucal allan`` on simulated 24-hour static logs with known noise.

Truth: the simulator (:mod:`imucal.simulate.static`) with the error models below. Each
axis mixes white noise N with a random walk K and/or a first-order Gauss-Markov bias
(σ, τc) so that every estimator is exercised: N + K, N + GM, N + GM + K.

What a 24-hour record allows
----------------------------
N is read from the short taus, where the Allan variance rests on ~10⁵ degrees of freedom:
it is fixed to a fraction of a percent, so the 2 % bound is tight enough to catch a
wrong white-noise term or a continuous/discrete mix-up (a factor √rate).

The Gauss-Markov σ and τc are fixed by the ~T/τc correlation times the record holds.
Their spread is derived here by Monte-Carlo (``mc`` fixture): ``MC_SEEDS`` independent
24-hour records of the same unit, each fitted like a real log, give the sample spread of
σ̂/σ and τ̂c/τc. The records are simulated at 1 Hz: for τ ≥ 1 s the Allan variance of the
10-Hz data has the same distribution (white noise averaged over 1 s is 1-Hz white noise
of the same density; the bias processes evolve identically), and the taus below 1 s
carry no information on σ or τc. As a check of that spread against theory, it cannot
beat the Cramér-Rao bound of observing the Gauss-Markov process itself without noise,
sd(τ̂c)/τc ≈ √(2τc/T) (the Ornstein-Uhlenbeck maximum-likelihood result), and it stays
within a small factor of it. The 10-Hz validation logs must then lie within three such
spreads of the truth, and the uncertainties imucal reports must match the spread.

The seed-averaged curve: averaging the Allan *variance* of ``CURVE_SEEDS`` independent
records (it is unbiased; the deviation is not) and taking the root must reproduce the
analytic deviation within 10 % at every plotted tau. The last octave (τ = T/4) has
EDF ≈ 3.4 per record, so the averaged deviation there has a relative sd of about
½·√(2/(3.4·200)) ≈ 2.7 %: 10 % is a 3.7σ bound that a wrong model (or estimator)
misses.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from imucal.io.logs import ImuLog
from imucal.noise.adev import allan_deviation
from imucal.noise.analysis import analyse_log
from imucal.noise.files import AXES
from imucal.noise.model import fit_noise, gauss_markov_avar_discrete
from imucal.simulate.sensors import SensorErrorModel
from imucal.simulate.static import StaticUnit, simulate_static

DAY_S = 86_400.0
INF = math.inf

GYRO = SensorErrorModel(  # rad/s
    white_noise_density=[3e-4, 3e-4, 3e-4],
    random_walk=[3e-5, 3e-6, 0.0],
    gm_sigma=[0.0, 2e-4, 2e-4],
    gm_tau_c=[INF, 100.0, 100.0],
)
ACCEL = SensorErrorModel(  # m/s^2
    white_noise_density=[1.5e-3, 1.5e-3, 3e-3],
    random_walk=[0.0, 2e-4, 1e-4],
    gm_sigma=[0.02, 0.0, 5e-3],
    gm_tau_c=[300.0, INF, 200.0],
)
UNIT = StaticUnit("v", ACCEL, GYRO)
MODELS = {"gyroscope": GYRO, "accelerometer": ACCEL}
GM_AXES = [("gyroscope", 1), ("gyroscope", 2), ("accelerometer", 0), ("accelerometer", 2)]

MC_SEEDS = 40
CURVE_SEEDS = 200
VALIDATION_SEEDS = (100, 101, 102)


def analytic_avar(model: SensorErrorModel, axis: int, tau_s: np.ndarray, dt_s: float) -> np.ndarray:
    """Exact AVAR of the simulated discrete processes at tau = m·dt.

    White: N²/τ. Random walk with increments of variance q² = K²·dt: q²(2m² + 1)/(6m)
    (K²τ/3 for m ≫ 1). Gauss-Markov: the exact AR(1) form.
    """
    m = tau_s / dt_s
    avar = model.white_noise_density[axis] ** 2 / tau_s
    q2 = model.random_walk[axis] ** 2 * dt_s
    avar = avar + q2 * (2 * m**2 + 1) / (6 * m)
    if model.gm_sigma[axis] > 0:
        avar = avar + gauss_markov_avar_discrete(
            tau_s, model.gm_sigma[axis], model.gm_tau_c[axis], dt_s
        )
    return np.asarray(avar)


def _sensor_data(sim, name: str) -> np.ndarray:  # type: ignore[no-untyped-def]
    return sim.gyro if name == "gyroscope" else sim.accel


@pytest.fixture(scope="module")
def mc() -> dict[tuple[str, int], np.ndarray]:
    """Per Gauss-Markov axis, rows (σ̂/σ, τ̂c/τc, reported sd σ, reported sd τc) / truth."""
    out: dict[tuple[str, int], list[tuple[float, float, float, float]]] = {k: [] for k in GM_AXES}
    for seed in range(MC_SEEDS):
        sim = simulate_static(UNIT, duration_s=DAY_S, rate_hz=1.0, seed=seed)
        for name in ("gyroscope", "accelerometer"):
            result = allan_deviation(_sensor_data(sim, name), 1.0)
            for key in GM_AXES:
                if key[0] != name:
                    continue
                c = key[1]
                fit = fit_noise(result.tau_s, result.avar[:, c], result.edf[:, c], dt_s=1.0)
                gm = fit.gauss_markov
                assert gm.sigma is not None and gm.tau_c is not None, (seed, key, gm.reason)
                assert gm.sigma_sigma is not None and gm.tau_c_sigma is not None
                s, t = MODELS[name].gm_sigma[c], MODELS[name].gm_tau_c[c]
                out[key].append(
                    (gm.sigma / s, gm.tau_c / t, gm.sigma_sigma / s, gm.tau_c_sigma / t)
                )
    return {k: np.array(v) for k, v in out.items()}


def test_gauss_markov_spread_of_one_day(mc: dict[tuple[str, int], np.ndarray]) -> None:
    for key, rows in mc.items():
        tau_c = MODELS[key[0]].gm_tau_c[key[1]]
        crb = math.sqrt(2 * tau_c / DAY_S)
        for col, what in ((0, "sigma"), (1, "tau_c")):
            values = rows[:, col]
            spread = float(np.std(values, ddof=1))
            # unbiased within three standard errors of the Monte-Carlo mean
            assert abs(values.mean() - 1.0) < 3 * spread / math.sqrt(values.size), (key, what)
            # reported 1-sigma uncertainties agree with the actual spread
            reported = float(np.median(rows[:, col + 2]))
            assert 0.6 < reported / spread < 1.7, (key, what, reported, spread)
        spread_tau = float(np.std(rows[:, 1], ddof=1))
        # cannot beat observing the process itself; stays within a few times that bound
        assert 0.8 * crb < spread_tau < 4.0 * crb, (key, spread_tau, crb)


def test_24h_logs_at_10hz(mc: dict[tuple[str, int], np.ndarray]) -> None:
    rate = 10.0
    for seed in VALIDATION_SEEDS:
        sim = simulate_static(UNIT, duration_s=DAY_S, rate_hz=rate, seed=seed)
        log = ImuLog("v", sim.t_ns, sim.accel, sim.gyro)
        analysis = analyse_log(log)  # the whole per-unit path, checks included
        for name, sensor in analysis.sensors.items():
            model = MODELS[name]
            tau_max = float(sensor.allan.tau_s[-1])
            for c, axis in enumerate(AXES):
                fit = sensor.fits[axis]
                where = (seed, name, axis)
                n = fit.terms["white_noise_density"].value
                assert n is not None and abs(n / model.white_noise_density[c] - 1) < 0.02, where
                k_true = model.random_walk[c]
                k = fit.terms["random_walk"].value
                if k_true > 0:
                    assert k is not None and abs(k / k_true - 1) < 0.30, (where, k, k_true)
                else:
                    # absent, or too small to matter at the longest tau
                    truth_max = analytic_avar(model, c, np.array([tau_max]), 1 / rate)[0]
                    assert k is None or k**2 * tau_max / 3 < 0.25 * truth_max, (where, k)
                assert fit.terms["bias_instability"].value is None, where
                gm = fit.gauss_markov
                if model.gm_sigma[c] == 0:
                    assert gm.sigma is None, (where, gm)
                    continue
                assert gm.sigma is not None and gm.tau_c is not None, (where, gm.reason)
                rows = mc[(name, c)]
                for value, truth, col in (
                    (gm.sigma, model.gm_sigma[c], 0),
                    (gm.tau_c, model.gm_tau_c[c], 1),
                ):
                    spread = float(np.std(rows[:, col], ddof=1))
                    assert abs(value / truth - 1) < 3 * spread, (where, col, value / truth, spread)
                # what the file says matches the fit
                noise_axis = (
                    analysis.noise.gyroscope
                    if name == "gyroscope"
                    else analysis.noise.accelerometer
                )
                assert noise_axis is not None
                written = noise_axis[axis].gauss_markov
                assert written is not None and written.tau_c == pytest.approx(gm.tau_c, rel=1e-5)


def test_seed_averaged_curve_matches_analytic() -> None:
    sums: dict[str, np.ndarray] = {}
    tau = np.array([])
    batch = 20
    for start in range(0, CURVE_SEEDS, batch):
        blocks = {"gyroscope": [], "accelerometer": []}  # type: dict[str, list[np.ndarray]]
        for seed in range(start, start + batch):
            sim = simulate_static(UNIT, duration_s=DAY_S, rate_hz=1.0, seed=10_000 + seed)
            blocks["gyroscope"].append(sim.gyro)  # type: ignore[arg-type]
            blocks["accelerometer"].append(sim.accel)
        for name, parts in blocks.items():
            result = allan_deviation(np.hstack(parts), 1.0)  # (T, 3*batch), axis = column % 3
            tau = result.tau_s
            per_axis = result.avar.reshape(tau.size, batch, 3).sum(axis=1)
            sums[name] = per_axis if name not in sums else sums[name] + per_axis
    for name, total in sums.items():
        mean_dev = np.sqrt(total / CURVE_SEEDS)
        for c in range(3):
            expected = np.sqrt(analytic_avar(MODELS[name], c, tau, 1.0))
            ratio = mean_dev[:, c] / expected
            assert np.all(np.abs(ratio - 1) < 0.10), (name, c, np.round(ratio, 3))
