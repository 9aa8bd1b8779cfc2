"""The covariance matching of the constraints' R (ekf.match_noise) against known truths.

Innovations are drawn with a known variance ``(H P Hᵀ)_ii + R_true,ii``: where the
nominal R is right the χ² tests rarely reject and R stays nominal; where the rig's R is
larger the matched variance converges to ``R_true − R``; a burst is absorbed at once and
decays back to the nominal R.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from imucal.estimation.ekf import NoiseMatching, match_noise
from imucal.estimation.run import noise_threshold


@pytest.mark.parametrize("alpha", [0.05, 0.2])
def test_threshold_is_the_false_alarm_level_of_the_average(alpha: float) -> None:
    """Monte Carlo: an exponential average of χ²₁ samples exceeds the level at about the
    given probability (Satterthwaite's χ²_ν/ν with ν = (2 − α)/α)."""
    rng = np.random.default_rng(1)
    q = rng.standard_normal(400_000) ** 2
    avg = np.empty_like(q)
    acc = 1.0
    for k, x in enumerate(q):
        acc = (1 - alpha) * acc + alpha * x
        avg[k] = acc
    for p in (0.01, 0.001):
        frac = float(np.mean(avg[1000:] > noise_threshold(alpha, p)))
        assert p / 3 < frac < 3 * p, (p, frac)


def _matching(rows: int, groups: int, alpha: float, alpha_fast: float) -> NoiseMatching:
    r = np.full(rows, 1e-6)
    return NoiseMatching(
        extra=np.zeros(rows),
        match=np.stack([r, r, np.ones(rows), np.ones(rows), 0 * r]),
        alpha=alpha,
        cap=np.full(rows, 1.0),
        alpha_fast=alpha_fast,
        threshold=np.array(
            [[noise_threshold(alpha, 1e-3)] * groups, [noise_threshold(alpha_fast, 1e-3)] * groups]
        ),
    )


def _drive(r_true: np.ndarray, steps: int, seed: int = 0) -> tuple[NoiseMatching, np.ndarray]:
    """Feed ``steps`` innovations of variance H P Hᵀ + r_true[k]; record ε of group 0."""
    rows, groups = 6, 2
    model = SimpleNamespace(row_group=np.array([0, 0, 0, 1, 1, 1]), group_names=["a", "b"])
    m = _matching(rows, groups, alpha=0.01, alpha_fast=0.1)
    rng = np.random.default_rng(seed)
    r_nominal = np.full(rows, 1e-6)
    hph = np.full(rows, 2e-6)
    eps = np.empty(steps)
    for k in range(steps):
        nu = rng.standard_normal(rows) * np.sqrt(hph + r_true[k])
        match_noise(model, nu, hph, r_nominal, m)  # type: ignore[arg-type]
        eps[k] = m.extra[0]
    return m, eps


def test_right_noise_stays_nominal() -> None:
    steps = 20_000
    _, eps = _drive(np.full((steps, 6), 1e-6), steps)
    assert np.mean(eps > 0) < 0.05
    assert np.mean(eps) < 0.05 * 1e-6


def test_larger_noise_is_matched() -> None:
    """R_true = 5 R nominal in group 0 only: ε → 4e-6 there, 0 in group 1."""
    steps = 5000
    r_true = np.full((steps, 6), 1e-6)
    r_true[:, :3] = 5e-6
    m, eps = _drive(r_true, steps)
    assert np.mean(eps[1000:]) == pytest.approx(4e-6, rel=0.25)
    assert np.all(eps[1000:] > 0)
    assert m.extra[3] == 0.0


def test_burst_absorbed_at_once_and_decays_to_nominal() -> None:
    """A 0.2-step burst of 400× R: ε rises within a few steps and is gone after it."""
    steps = 3000
    r_true = np.full((steps, 6), 1e-6)
    r_true[1000:1020, :3] = 4e-4
    _, eps = _drive(r_true, steps)
    assert np.all(eps[:1000] < 1e-6)
    assert np.max(eps[1000:1005]) > 1e-4
    # decays with the slow time constant (100 steps) to a negligible part, then dropped
    assert np.all(eps[2800:] == 0.0)


@pytest.mark.parametrize("value", [0.0, 1.0, 2.0])
def test_false_alarm_outside_a_probability_is_refused(value: float) -> None:
    from pathlib import Path

    from imucal.errors import EstimationError
    from imucal.estimation.inputs import load_inputs
    from imucal.estimation.run import FilterSettings, run_filter
    from imucal.kinematics.mechanism import load_mechanism

    mechanism = load_mechanism(Path(__file__).parent / "data" / "tcma" / "pend4" / "mechanism.yaml")
    inputs = load_inputs(mechanism)
    with pytest.raises(EstimationError, match="noise_false_alarm"):
        run_filter(mechanism, inputs.units, inputs.t_ns, FilterSettings(noise_false_alarm=value))
