"""The update observer of the numpy reference loop, and what the simulated NIS is made of.

The simulated pendulum's mean NIS per degree of freedom is about 0.23 (issue #9). Per
constraint group (``scripts/nis_by_group.py``, docs/estimate.md "What the simulated NIS
is made of") it is three different things: the velocity rows are near consistent (their
R holds the gyroscopes' real noise), the position and orientation rows are cautious
because their nominal deviations (0.1–0.4 mm, 0.1°) are many times what an exact joint
leaves, and the u consistency rows, constraints between constant states, have no
innovation at all. These tests pin that explanation, so that it can fail.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from imucal.estimation.ekf import UpdateResult, group_nis
from imucal.estimation.model import build_model
from imucal.estimation.run import (
    EstimateResult,
    FilterSettings,
    run_filter_reference,
)
from imucal.simulate.pendulum import PendulumConfig, simulate_pendulum
from imucal.simulate.pendulum_inputs import filter_inputs


@dataclass
class Observed:
    result: EstimateResult
    steps: list[int]
    nis: list[float]
    groups: dict[str, float]  # mean group NIS per dof over the motion


def _observed(settings: FilterSettings) -> Observed:
    run = simulate_pendulum(PendulumConfig(duration_s=40.0, seed=3))
    case = filter_inputs(run)
    mech, units, t_ns = case.mechanism, case.units, case.t_ns
    observations = build_model(mech, units, t_ns, settings).observations
    motion = int(np.argmax(np.abs(run.truth.rates_rad_s["rod1"]) > 0.02))
    steps: list[int] = []
    nis: list[float] = []
    per_group: list[list[float]] = []

    def record(k: int, update: UpdateResult) -> None:
        steps.append(k)
        nu, s = update.innovation, update.innovation_cov
        nis.append(float(nu @ np.linalg.solve(s, nu)))
        if k >= motion + 500:
            per_group.append(group_nis(observations, nu, s))

    result = run_filter_reference(mech, units, t_ns, settings, update_observer=record)
    means = np.nanmean(np.array(per_group), axis=0)
    groups = {name: float(v) for name, v in zip(observations.group_names, means, strict=True)}
    return Observed(result, steps, nis, groups)


@pytest.fixture(scope="module")
def nominal() -> Observed:
    return _observed(FilterSettings())


def test_the_observer_sees_every_update_of_the_run(nominal: Observed) -> None:
    """Once per step, in order, with the ν and S whose NIS the run recorded."""
    k_total = nominal.result.nis.size
    assert nominal.steps == list(range(k_total))
    np.testing.assert_allclose(nominal.nis, nominal.result.nis, rtol=1e-9, atol=1e-12)


def test_the_simulated_nis_is_low_for_three_reasons(nominal: Observed) -> None:
    groups = nominal.groups
    velocity = [v for name, v in groups.items() if name.endswith("velocity")]
    position = [v for name, v in groups.items() if name.endswith("position")]
    orientation = [v for name, v in groups.items() if name.endswith("orientation")]
    consistency = [v for name, v in groups.items() if name.startswith("u consistency")]
    assert len(velocity) == len(position) == 4 and len(orientation) == 2
    assert len(consistency) == 3
    # the velocity rows' R holds the gyroscopes' real noise: near consistent
    assert all(0.5 < v < 1.3 for v in velocity), velocity
    # position and orientation rows: the nominal σ is many times an exact joint's misfit
    assert all(v < 0.2 for v in position + orientation), (position, orientation)
    # constraints between constant states: no innovation to speak of
    assert all(v < 1e-3 for v in consistency), consistency


def test_smaller_nominal_deviations_raise_the_position_rows(nominal: Observed) -> None:
    """The position rows are cautious because of R, not of P: with a tenth of the
    nominal deviations their NIS per dof rises several times (and stays below ~1)."""
    small = _observed(FilterSettings(sigma_joint_position_m=1e-5, sigma_placement_m=4e-5))
    for name, value in nominal.groups.items():
        if name.endswith("position"):
            assert small.groups[name] > 3.0 * value, name
            assert small.groups[name] < 1.5, name
