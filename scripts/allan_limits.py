"""What one record allows the noise fit (docs/allan.md, "Real-shaped data").

    python scripts/allan_limits.py [--seeds 20] [--train 100]

1. **K on 24 hours.** Gyro records of the issue's case (LY510-class white noise,
   Gauss-Markov σ 0.01 °/s, τc 200 s, K = 1.2e-6 rad/s^1.5; 1 Hz, 24 h, three axes per
   seed): K from ``fit_noise``, and from an oracle that knows N, σ and τc and fits K
   alone — once with the fit's per-tau weights (bias-corrected log misfit, ψ′(ν/2)), once
   with the full covariance between the octave taus (estimated from ``--train`` further
   seeds' residuals about the truth, i.e. the generalised least squares the Allan
   variance's overlapping estimates ask for). Prints how many are within 30 %.
2. **The 10 %/90 % target on 3 hours.** The ADIS16405-like stand-in of
   ``tests/test_noise_model_adequacy.py`` (seeds 0-3, gyro and accelerometer): the
   fraction of the taus where the truth itself, and the fit, are within 10 % of the
   curve, and per tau how often the truth is.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np
from scipy.optimize import minimize_scalar
from scipy.special import digamma, polygamma

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / "tests")]

from test_noise_model_adequacy import (  # noqa: E402
    ACCEL_24H,
    ADIS_ACCEL,
    ADIS_GYRO,
    DEG,
    GYRO_24H,
    K_TRUE,
    RATE_HZ,
    _true_avar,
    composite,
)

from imucal.noise.adev import allan_deviation  # noqa: E402
from imucal.noise.model import fit_noise, gauss_markov_avar_discrete  # noqa: E402
from imucal.simulate.static import StaticUnit, simulate_static  # noqa: E402


def _curves(seeds: range) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    out = []
    for seed in seeds:
        sim = simulate_static(
            StaticUnit("g", ACCEL_24H, GYRO_24H), duration_s=86_400.0, rate_hz=1.0, seed=seed
        )
        assert sim.gyro is not None
        allan = allan_deviation(sim.gyro, 1.0, "octave")
        out += [(allan.tau_s, allan.avar[:, c], allan.edf[:, c]) for c in range(3)]
    return out


def _target(avar: np.ndarray, edf: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    half = edf / 2.0
    return np.log(avar) - (digamma(half) - np.log(half)), np.sqrt(polygamma(1, half))


def k_on_24_hours(seeds: int, train: int) -> None:
    test = _curves(range(seeds))
    tau = test[0][0]
    known = (0.017 * DEG) ** 2 / tau + gauss_markov_avar_discrete(tau, 0.01 * DEG, 200.0, 1.0)
    true = known + K_TRUE**2 * tau / 3.0
    residuals = np.array(
        [_target(v, e)[0] - np.log(true) for _, v, e in _curves(range(1000, 1000 + train))]
    )
    inverse = np.linalg.inv(np.cov(residuals.T))
    found: dict[str, list[float]] = {"fit": [], "oracle, per-tau weights": [], "oracle, GLS": []}
    for t, v, e in test:
        k = fit_noise(t, v, e, dt_s=1.0).terms["random_walk"].value
        found["fit"].append(math.nan if k is None else k / K_TRUE)
        target, scale = _target(v, e)
        for kind in ("oracle, per-tau weights", "oracle, GLS"):

            def misfit(
                log_k: float,
                kind: str = kind,
                target: np.ndarray = target,
                scale: np.ndarray = scale,
            ) -> float:
                r = np.log(known + math.exp(2.0 * log_k) * tau / 3.0) - target
                return (
                    float(np.sum((r / scale) ** 2)) if "weights" in kind else float(r @ inverse @ r)
                )

            best = minimize_scalar(
                misfit, bounds=(math.log(1e-8), math.log(1e-4)), method="bounded"
            )
            found[kind].append(math.exp(float(best.x)) / K_TRUE)
    print(f"K on {len(test)} 24-h records (seeds 0-{seeds - 1} x 3 axes), K = {K_TRUE:g}:")
    for kind, ratios in found.items():
        r = np.array(ratios)
        ok = int(np.sum(np.abs(r - 1.0) <= 0.3))
        print(
            f"  {kind:26s} found {int(np.sum(np.isfinite(r)))}, within 30 % {ok}, "
            f"spread {np.nanstd(r):.3f} (1 sigma)"
        )


def ten_percent_on_3_hours() -> None:
    truth_scores, fit_scores, per_tau = [], [], []
    for seed in range(4):
        for terms in (ADIS_GYRO, ADIS_ACCEL):
            allan = allan_deviation(composite(seed, terms)[:, None], RATE_HZ, "octave")
            tau, avar, edf = allan.tau_s, allan.avar[:, 0], allan.edf[:, 0]
            truth = np.abs(np.sqrt(_true_avar(tau, terms) / avar) - 1.0) <= 0.1
            fit = fit_noise(tau, avar, edf, dt_s=1.0 / RATE_HZ)
            truth_scores.append(float(np.mean(truth)))
            fit_scores.append(
                float(np.mean(np.abs(np.sqrt(fit.model_avar(tau) / avar) - 1) <= 0.1))
            )
            per_tau.append(truth)
    print("ADIS16405-like stand-in, 3 h at 100 Hz, seeds 0-3 x (gyro, accel):")
    print(
        f"  within 10 % of the curve: truth {min(truth_scores):.2f}-{max(truth_scores):.2f} "
        f"(mean {np.mean(truth_scores):.2f}), fit {min(fit_scores):.2f}-{max(fit_scores):.2f} "
        f"(mean {np.mean(fit_scores):.2f}) of the taus"
    )
    print(f"  per tau, how often the truth is: {np.round(np.mean(per_tau, axis=0), 2)}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", type=int, default=20)
    parser.add_argument("--train", type=int, default=100)
    args = parser.parse_args()
    k_on_24_hours(args.seeds, args.train)
    ten_percent_on_3_hours()


if __name__ == "__main__":
    main()
