"""KF1 holds the u that the recording's motion cannot locate (imucal.estimation.vector_location).

Truths: the closed form of the information of u for a body turning at a constant rate;
a direction the motion never moves; noise that must not read as motion; and, on the
runs, the independent verdicts of ``imucal identify`` (a batch fit) on the real trials:
the pendulum's u located, the KUKA arm's not, except q5 (docs/identify.md).
"""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from commands.main import cli
from imucal.errors import EstimationError
from imucal.estimation.run import FilterSettings, run_filter
from imucal.estimation.vector_location import (
    RATE_SMOOTHING_HALF_WIDTH_S,
    motion_sigma,
)
from imucal.simulate.pendulum import PendulumConfig, simulate_pendulum
from imucal.simulate.pendulum_inputs import filter_inputs
from tests.test_estimate_real import DATA, run, trial

PERP = np.array([[1.0, 0.0], [0.0, 1.0], [0.0, 0.0]])  # ⊥ a z axis


def test_constant_rate_closed_form() -> None:
    """A constant rate ω about z: M δu = −ω² δu ⊥ z, so I = (T/τ) ω⁴ / σ_f² and
    σ = σ_f / (ω² √(T/τ)), T the time left after the smoothing's ends."""
    dt, k, omega = 0.01, 6000, 0.7
    rate = np.tile([0.0, 0.0, omega], (k, 1))
    half = round(RATE_SMOOTHING_HALF_WIDTH_S / dt)
    used = (k - 4 * half) * dt
    expected = 0.1 / (omega**2 * math.sqrt(used / 2.0))
    assert motion_sigma(rate, PERP, dt, 0.1, 2.0) == pytest.approx(expected, rel=1e-9)


def test_a_direction_the_motion_never_moves_is_not_located() -> None:
    """Turning about z only: u along z (a spherical joint estimates it) is never seen."""
    rate = np.tile([0.0, 0.0, 2.0], (2000, 1))
    assert motion_sigma(rate, np.eye(3), 0.01, 0.1, 1.0) == math.inf
    assert math.isfinite(motion_sigma(rate, PERP, 0.01, 0.1, 1.0))
    assert motion_sigma(np.zeros((2000, 3)), PERP, 0.01, 0.1, 1.0) == math.inf
    assert motion_sigma(rate[:10], PERP, 0.01, 0.1, 1.0) == math.inf  # too short


def test_gyro_noise_does_not_read_as_motion() -> None:
    """A still unit with a consumer gyroscope's noise (0.3 deg/s per sample at 100 Hz)
    for 10 minutes: nothing located (0.37 m). The smoothed rate's difference still
    carries the noise, so its information grows with the length: a still hour reads as
    about 0.15 m, and a still day would read as located (its u are then estimated, as
    without the test)."""
    rng = np.random.default_rng(0)
    rate = rng.normal(0.0, math.radians(0.3), (60_000, 3))
    assert motion_sigma(rate, PERP, 0.01, 0.1, 1.0) > 0.2


def _sim() -> tuple[Any, ...]:
    case = filter_inputs(simulate_pendulum(PendulumConfig(duration_s=30.0, seed=1)))
    return case.mechanism, case.units, case.t_ns


def test_a_swinging_pendulum_holds_nothing_and_runs_as_before() -> None:
    mech, units, t_ns = _sim()
    held = run_filter(mech, units, t_ns, FilterSettings())
    location = held.start["vector_location"]
    assert location["held"] == []
    assert max(max(v.values()) for v in location["sigma_m"].values()) < 0.05
    plain = run_filter(mech, units, t_ns, FilterSettings(hold_unlocated_vectors=False))
    for joint, per_unit in held.vectors_m.items():
        for unit, series in per_unit.items():
            np.testing.assert_array_equal(series, plain.vectors_m[joint][unit])
    np.testing.assert_array_equal(held.nis, plain.nis)


def test_the_real_pendulum_is_located() -> None:
    """pend4 (3 s slice): every u located (identify: 0.4-2.8 mm), nothing held."""
    outcome = run("pend4")
    location = outcome.summary["start"]["vector_location"]
    assert location["held"] == []
    assert max(max(v.values()) for v in location["sigma_m"].values()) < 0.05


def test_the_slow_kuka_arm_holds_its_unlocated_u() -> None:
    """The KUKA slice (3 s, 0.1-0.26 rad/s): its u are held at the file's values with
    their prior σ; the option estimates them, and they then move."""
    outcome = run("kuka1")
    mechanism = trial("kuka1")[0]
    location = outcome.summary["start"]["vector_location"]
    held = set(location["held"])
    # identify (the full trial) calls q1-q4 and q6 not identifiable: all held here too
    assert {"q1", "q2", "q3", "q4", "q6"} <= held
    for joint in held:
        assert max(location["sigma_m"][joint].values()) > 0.05
        for unit, series in outcome.result.vectors_m[joint].items():
            np.testing.assert_array_equal(series[-1], mechanism.joints[joint].vectors_m[unit])
            np.testing.assert_allclose(outcome.result.vector_sigma_m[joint][unit], 0.025)
        assert any(f"joint {joint}: the motion locates" in n for n in outcome.result.unobservable)
    sources = outcome.summary["start"]["vector_sigma_source"]
    for joint in held:
        assert all("held: the motion does not locate it" in s for s in sources[joint].values())
    estimated = run("kuka1", hold_unlocated_vectors=False)
    assert estimated.summary["start"]["vector_location"]["held"] == []
    moved = [
        np.linalg.norm(series[-1] - mechanism.joints[joint].vectors_m[unit])
        for joint in held
        for unit, series in estimated.result.vectors_m[joint].items()
    ]
    assert max(moved) > 1e-3


def test_kf2_and_a_bad_level(tmp_path: Path) -> None:
    mechanism, inputs = trial("pend4")
    kf2 = run_filter(mechanism, inputs.units, inputs.t_ns, FilterSettings(estimate_vectors=False))
    assert "vector_location" not in kf2.start
    bad = replace(FilterSettings(), vector_locate_correlation_s=0.0)
    with pytest.raises(EstimationError, match=r"filter\.vector_locate_correlation_s"):
        run_filter(mechanism, inputs.units, inputs.t_ns, bad)


def test_the_option_estimates_them(cli_runner: Any, tmp_path: Path) -> None:
    import yaml

    out = tmp_path / "out"
    args = ["estimate", str(DATA / "kuka1" / "mechanism.yaml"), "-o", str(out)]
    res = cli_runner.invoke(cli, [*args, "--estimate-unlocated-vectors"])
    assert res.exit_code == 0, res.output
    summary = yaml.safe_load((out / "summary.yaml").read_text())
    assert summary["start"]["vector_location"]["held"] == []
    res = cli_runner.invoke(cli, [*args, "--force"])
    assert res.exit_code == 0, res.output
    summary = yaml.safe_load((out / "summary.yaml").read_text())
    assert "q1" in summary["start"]["vector_location"]["held"]
    line = next(x for x in res.output.splitlines() if "the motion does not locate them" in x)
    assert "q1 (" in line and "--estimate-unlocated-vectors" in line


@pytest.mark.parametrize(("seed", "hold"), [(1000, True), (1006, True), (1006, False)])
def test_kuka_on_other_draws_of_its_files_perturbation(
    tmp_path: Path, seed: int, hold: bool
) -> None:
    """The judging trials' files are made as the development trials' (the model's u plus
    N(0, 25 mm) per component, other draws). On the first 20 s of the KUKA trial, with
    the u the motion cannot locate held, no final u leaves 0.10 m of the model's ⊥ the
    axis (issue #9's target), where estimating them does (110 mm for this draw; 115 mm for
    draw 1000; on the whole trial also 8-12 % of the updates above the 99 % bound:
    benchmarks/real_trials.py --redraws)."""
    import yaml

    from imucal.estimation.inputs import load_inputs
    from imucal.kinematics.mechanism import load_mechanism
    from tests.test_estimate_real import evaluated, fraction_above_99

    folder = DATA / "kuka1_20s"
    raw = yaml.safe_load((folder / "mechanism.yaml").read_text())
    model = yaml.safe_load((folder / "model_vectors.yaml").read_text())["vectors"]
    rng = np.random.default_rng(seed)
    for joint, per_unit in model.items():
        for unit, vector in per_unit.items():
            drawn = np.asarray(vector) + rng.normal(0.0, 0.025, 3)
            raw["joints"][joint]["vectors"][unit] = drawn.tolist()
    raw["logs"] = {unit: str(folder / path) for unit, path in raw["logs"].items()}
    raw["reference"] = str(folder / raw["reference"])
    path = tmp_path / "mechanism.yaml"
    path.write_text(yaml.safe_dump(raw))
    mechanism = load_mechanism(path)
    outcome = evaluated(
        mechanism,
        load_inputs(mechanism),
        folder / "model_vectors.yaml",
        hold_unlocated_vectors=hold,
    )
    assert outcome.vector_errors is not None
    worst = 0.0
    for joint, units in outcome.vector_errors.final_m.items():
        for unit, error in units.items():
            axis = outcome.vector_errors.axis_in_unit.get(joint, {}).get(unit)
            perp = error if axis is None else error - axis * float(error @ axis)
            worst = max(worst, float(np.linalg.norm(perp)))
    assert fraction_above_99(outcome) <= 0.05
    if hold:
        assert worst <= 0.10
    else:
        assert worst > 0.10  # the failure the hold removes
