"""A start in the middle of the motion converges: the initial pose search.

The truth is independent of the filter. Simulated: the paper's 2-DoF pendulum swinging
from its zero pose, the logs cut tens of degrees into the swing (the mechanism file still
describes the zero pose, as for a recording that starts late); the true joint angles
come from the simulator. Real: the 3-s slice of the TCMA pendulum trial (``tests/data/
tcma``, see its README) cut 1 s in, against the marker inverse kinematics with the
constant offset removed. Each convergence test has a twin with the search switched off
(``pose_search_below_s=0``) that must fail the same bound, so the tests can fail.
"""

from __future__ import annotations

import math
from dataclasses import replace
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from scipy.stats import chi2
from test_estimation_filter_errors import inputs_of
from test_estimation_start import swinging

from imucal.estimation.evaluation import evaluate_run
from imucal.estimation.inputs import FilterInputs, filter_settings, load_inputs
from imucal.estimation.results import EstimateResult
from imucal.estimation.run import FilterSettings, UnitInput, run_filter, run_filter_reference
from imucal.estimation.start import burn_in_samples
from imucal.estimation.start_pose import pose_outcome_line, search_initial_pose
from imucal.io.reference import read_reference
from imucal.kinematics.mechanism import Mechanism, load_mechanism
from imucal.simulate.pendulum import PendulumConfig, PendulumRun, simulate_pendulum

DATA = Path(__file__).parent / "data" / "tcma"


@lru_cache(maxsize=1)
def big_swing() -> PendulumRun:
    """4 s of free swing from the zero pose: base ±30°, elbow ±47°."""
    return simulate_pendulum(
        PendulumConfig(
            duration_s=4.0, rest_s=0.0, drive=None, initial_rates_rad_s=(3.5, -2.0), seed=7
        )
    )


def cut_units(units: dict[str, UnitInput], k0: int) -> dict[str, UnitInput]:
    """The logs from sample k0 on."""
    return {
        name: replace(
            unit,
            accel_m_s2=unit.accel_m_s2[k0:],
            gyro_rad_s=None if unit.gyro_rad_s is None else unit.gyro_rad_s[k0:],
        )
        for name, unit in units.items()
    }


def fraction_above_99(result: EstimateResult) -> float:
    nis, dof = np.asarray(result.nis), np.asarray(result.nis_dof)
    return float(np.mean(nis > chi2.ppf(0.99, dof)))


def simulated_cut(k0: int, **changes: Any) -> tuple[EstimateResult, dict[str, np.ndarray]]:
    """The filter on the simulated swing cut at k0; the true angles from the zero pose."""
    run = big_swing()
    mech, inputs, t_ns = inputs_of(run)
    result = run_filter(mech, cut_units(inputs, k0), t_ns[k0:], FilterSettings(**changes))
    truth = {joint: angles[k0:] - angles[0] for joint, angles in run.truth.joint_angles_rad.items()}
    return result, truth


def errors_deg(result: EstimateResult, truth: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    return {j: np.degrees(a - truth[j][: a.size]) for j, a in result.joint_angles_rad.items()}


@pytest.mark.parametrize("k0", [75, 140])
def test_simulated_midswing_start_converges(k0: int) -> None:
    result, truth = simulated_cut(k0)
    pose = result.start["pose"]
    assert pose["used"] and result.start["attitude"].startswith("pose search")
    # the cut is tens of degrees from the zero pose; the search finds it within its σ
    assert max(abs(math.degrees(t[0])) for t in truth.values()) >= 25.0
    for joint, true in truth.items():
        error = pose["angle_deg"][joint] - math.degrees(true[0])
        assert abs(error) <= max(3.0 * pose["sigma_deg"][joint], 0.3), joint
        assert abs(error) <= 1.0, joint
    for joint, err in errors_deg(result, truth).items():
        assert float(np.sqrt(np.mean(err[100:] ** 2))) <= 0.5, joint
        assert float(np.max(np.abs(err[100:]))) <= 1.5, joint
    assert fraction_above_99(result) <= 0.05


def test_simulated_midswing_without_search_fails() -> None:
    """The same cut started from the mechanism's frames (no search) does not converge."""
    result, truth = simulated_cut(75, pose_search_below_s=0.0)
    assert "pose" not in result.start
    worst = max(float(np.sqrt(np.mean(e[100:] ** 2))) for e in errors_deg(result, truth).values())
    assert worst > 10.0
    assert fraction_above_99(result) > 0.5


@pytest.mark.parametrize("search", [True, False])
def test_simulated_release_from_a_pose_away_from_the_zero_pose(search: bool) -> None:
    """Released at 34° / −57° while the mechanism's frames are its zero pose (no
    initial_orientation): the joint angles, measured from the zero pose (SPEC §2), start
    at the found pose and converge within 2 s; from the zero pose they do not."""
    run = simulate_pendulum(
        PendulumConfig(duration_s=3.0, rest_s=1.0, initial_angles_rad=(0.6, -0.4), seed=5)
    )
    mech, inputs, t_ns = inputs_of(run)
    result = run_filter(
        mech, inputs, t_ns, FilterSettings(pose_search_below_s=0.1 if search else 0.0)
    )
    errors = {
        j: np.degrees(a - run.truth.joint_angles_rad[j]) for j, a in result.joint_angles_rad.items()
    }
    late = max(float(np.sqrt(np.mean(e[200:] ** 2))) for e in errors.values())
    if not search:
        assert late > 5.0
        return
    pose = result.start["pose"]
    assert pose["used"]
    for joint, err in errors.items():
        assert abs(err[0]) <= max(3.0 * pose["sigma_deg"][joint], 0.3), joint
    assert late <= 0.5
    assert fraction_above_99(result) <= 0.05


def test_search_sigma_from_the_data() -> None:
    """The search's σ follows from its residual: a longer stretch pins the pose better,
    and the covariance of the attitudes is correlated along the chain."""
    run = big_swing()
    mech, inputs, _ = inputs_of(run)
    units = cut_units(inputs, 75)
    gyro_units = ["imu0", "imu2"]
    short = search_initial_pose(mech, units, gyro_units, 100.0, FilterSettings(pose_search_s=0.1))
    long = search_initial_pose(mech, units, gyro_units, 100.0, FilterSettings(pose_search_s=0.4))
    assert short.moved and long.moved
    assert short.samples == 10 and long.samples == 40
    for joint in ("base", "elbow"):
        assert long.sigma_rad[joint] < short.sigma_rad[joint]
    # the attitudes' covariance carries the chain: about the (z) axes, rod1 turns with
    # base and rod2 with base + elbow, so the elbow's variance is that of their difference
    cov = long.theta_covariance
    assert math.isclose(cov[2, 2], long.sigma_rad["base"] ** 2, rel_tol=1e-6)
    relative = cov[5, 5] + cov[2, 2] - 2.0 * cov[2, 5]
    assert math.isclose(relative, long.sigma_rad["elbow"] ** 2, rel_tol=1e-6)
    assert abs(cov[2, 5]) > 1e-3 * cov[2, 2]
    # the directions ⊥ the axes keep the no-window prior
    assert math.isclose(
        math.sqrt(cov[0, 0]), FilterSettings().sigma_tilt_no_window_rad, rel_tol=1e-6
    )


def test_start_at_the_zero_pose_is_unchanged() -> None:
    """A swing that starts at the zero pose (aligned frames, no window): the search finds
    the zero pose consistent and the run is bit-identical to the one without it."""
    mech, inputs, t_ns = inputs_of(swinging(), 300)
    searched = run_filter(mech, inputs, t_ns, FilterSettings())
    plain = run_filter(mech, inputs, t_ns, FilterSettings(pose_search_below_s=0.0))
    pose = searched.start["pose"]
    assert pose["used"] is False and pose["chi2_vs_zero_pose"] <= pose["chi2_bound"]
    assert searched.start["attitude"] == plain.start["attitude"]
    for joint, angles in plain.joint_angles_rad.items():
        np.testing.assert_array_equal(searched.joint_angles_rad[joint], angles)
    np.testing.assert_array_equal(searched.nis, plain.nis)


def test_rest_start_does_not_search() -> None:
    """A rest start neither searches its pose nor burns in: bit-identical to a run with
    the burn-in switched off."""
    run = simulate_pendulum(PendulumConfig(duration_s=2.0, rest_s=1.0, seed=5))
    mech, inputs, t_ns = inputs_of(run)
    result = run_filter(mech, inputs, t_ns, FilterSettings())
    assert result.start["window_samples"] >= 90
    assert "pose" not in result.start and "burn_in" not in result.start
    plain = run_filter(mech, inputs, t_ns, FilterSettings(burn_in_s=0.0))
    for joint, angles in plain.joint_angles_rad.items():
        np.testing.assert_array_equal(result.joint_angles_rad[joint], angles)
    np.testing.assert_array_equal(result.nis, plain.nis)


def test_burn_in_only_at_a_moving_start() -> None:
    """The burn-in's conditions: a searched (moving) start with the matching on; the whole
    log when it is shorter than the burn-in."""
    moving = {"pose": {}, "moving_start": True}
    assert burn_in_samples(moving, FilterSettings(), 100.0, 1000) == 100
    assert burn_in_samples(moving, FilterSettings(burn_in_s=2.5), 100.0, 120) == 120
    assert burn_in_samples(moving, FilterSettings(burn_in_s=0.0), 100.0, 1000) == 0
    off = FilterSettings(adapt_measurement_noise=False)
    assert burn_in_samples(moving, off, 100.0, 1000) == 0
    assert burn_in_samples({"moving_start": True}, FilterSettings(), 100.0, 1000) == 0
    slow = {"pose": {}, "moving_start": False}  # the KUKA trial: 3 mm/s at its first sample
    assert burn_in_samples(slow, FilterSettings(), 100.0, 1000) == 0


@pytest.mark.parametrize("burn_in_s", [1.0, 0.0])
def test_simulated_midswing_first_second(burn_in_s: float) -> None:
    """Cut 25-47° into the simulated swing (exact model, u off by the mechanism's
    perturbation): with the burn-in the first second after the start is within 0.5° RMS;
    without it the transient reaches 1.7° (the gyro biases absorb the constraints' misfit
    while R is still at its nominal deviations)."""
    result, truth = simulated_cut(75, burn_in_s=burn_in_s)
    first = max(float(np.sqrt(np.mean(e[:100] ** 2))) for e in errors_deg(result, truth).values())
    if burn_in_s == 0.0:
        assert "burn_in" not in result.start
        assert first > 1.0
        return
    entry = result.start["burn_in"]
    assert entry["samples"] == 100 and math.isclose(entry["s"], 1.0)
    assert set(entry["added_sigma_at_restart"]) == set(result.noise_added_sigma)
    # the burn-in's filter time is its own, not in the run's runtime_s
    assert 0.0 < entry["runtime_s"] < 10.0 * max(result.runtime_s, 0.01)
    assert first <= 0.5
    assert fraction_above_99(result) <= 0.05


@pytest.mark.parametrize("k0", [160, 192])
def test_real_pendulum_fast_cut_converges_with_burn_in(k0: int) -> None:
    """The real slice cut 1.25 s and 1.5 s in (the lower body at up to 10 rad/s): within
    1.5° worst-joint RMS and 5 % above the 99 % NIS bound with the burn-in; without it
    worse than 1.5° (2.7° and 1.9°)."""
    worst, above, start = real_cut_worst_deg(k0)
    assert start["pose"]["used"] and start["burn_in"]["samples"] == 128
    assert worst <= 1.5
    assert above <= 0.05
    plain, _, plain_start = real_cut_worst_deg(k0, burn_in_s=0.0)
    assert "burn_in" not in plain_start
    assert plain > 1.5


@lru_cache(maxsize=1)
def pendulum_slice() -> tuple[Mechanism, FilterInputs]:
    mechanism = load_mechanism(DATA / "pend4" / "mechanism.yaml")
    return mechanism, load_inputs(mechanism)


def real_cut_worst_deg(k0: int, **changes: Any) -> tuple[float, float, dict[str, Any]]:
    """Worst joint RMS (offset removed), deg, and the fraction above the 99 % NIS bound
    of the real pendulum slice cut at sample k0."""
    mechanism, inputs = pendulum_slice()
    cut = FilterInputs(
        units=cut_units(inputs.units, k0),
        t_ns=inputs.t_ns[k0:],
        notes=inputs.notes,
        defaulted=inputs.defaulted,
    )
    settings = replace(filter_settings(mechanism.filter, {}), **changes)
    result = run_filter(mechanism, cut.units, cut.t_ns, settings)
    assert mechanism.reference is not None
    outcome = evaluate_run(
        mechanism,
        result,
        cut,
        label="KF1",
        settings=settings,
        reference=read_reference(mechanism.reference),
    )
    assert outcome.comparison is not None
    worst = max(e.angle_rms_offset_removed_deg for e in outcome.comparison.joints.values())
    return worst, fraction_above_99(result), result.start


def test_real_pendulum_cut_at_one_second_converges() -> None:
    """Cut 1 s in, the bodies 8–45° from the zero pose and swinging at up to 5 rad/s."""
    worst, above, start = real_cut_worst_deg(128)
    assert start["window"] == "none" and start["pose"]["used"]
    assert max(abs(a) for a in start["pose"]["angle_deg"].values()) > 30.0
    assert worst <= 1.5
    assert above <= 0.05


def test_real_pendulum_cut_without_search_fails() -> None:
    worst, above, _ = real_cut_worst_deg(128, pose_search_below_s=0.0)
    assert worst > 5.0
    assert above > 0.5


def test_command_reports_the_pose_search_on_stderr(cli_runner: Any, tmp_path: Path) -> None:
    """``imucal estimate`` on the real slice cut 1 s in (mechanism file unchanged, so its
    frames are the zero pose) says on stderr what the pose search found and that the run
    starts there; the uncut slice (a 0.27 s rest) searches nothing and says nothing."""
    from test_estimate_real import _cut_trial

    from commands.main import cli

    mechanism_file = _cut_trial(DATA / "pend4", tmp_path / "cut", 1.0)
    res = cli_runner.invoke(cli, ["estimate", str(mechanism_file), "-o", str(tmp_path / "out")])
    assert res.exit_code == 0, res.stderr
    lines = [line for line in res.stderr.splitlines() if "pose search" in line]
    assert len(lines) == 1, res.stderr
    assert "KF1 start: pose search over" in lines[0]
    assert "used: the run starts at the found pose" in lines[0]
    assert "burn-in over the first 1.00 s" in lines[0]
    for joint in ("j1", "j2", "j3"):
        assert f"{joint} " in lines[0]
    assert "found pose" not in res.stdout
    uncut = cli_runner.invoke(
        cli,
        ["estimate", str(DATA / "pend4" / "mechanism.yaml"), "-o", str(tmp_path / "uncut")],
    )
    assert uncut.exit_code == 0, uncut.stderr
    assert "pose search" not in uncut.stderr


def test_pose_outcome_line_kept_zero_pose() -> None:
    """The line of a search whose found pose is consistent with the zero pose says that
    the zero pose is kept; no ``pose`` entry, no line."""
    pose = {
        "samples": 30,
        "angle_deg": {"base": 1.25, "elbow": -0.5},
        "sigma_deg": {"base": 0.8, "elbow": 1.5},
        "chi2_vs_zero_pose": 3.2,
        "chi2_bound": 13.8,
        "residual_rms_m_s2": 0.31,
        "residual_at_zero_pose_rms_m_s2": 0.33,
        "used": False,
    }
    line = pose_outcome_line({"pose": pose})
    assert line is not None
    assert "base +1.2±0.8°" in line and "elbow -0.5±1.5°" in line
    assert "chi2 vs the zero pose 3.2, bound 13.8" in line
    assert line.endswith("consistent with the zero pose, which is kept")
    assert "burn-in" not in line
    assert pose_outcome_line({"window": "detected"}) is None


def test_burn_in_same_in_both_loops() -> None:
    """The numpy reference loop hands the matching's state over as the compiled one does:
    the burned-in runs agree to round-off (and differ from a run without the burn-in)."""
    run = big_swing()
    mech, inputs, t_ns = inputs_of(run)
    units = cut_units(inputs, 75)
    t = t_ns[75:235]
    short = {
        name: replace(
            unit,
            accel_m_s2=unit.accel_m_s2[:160],
            gyro_rad_s=None if unit.gyro_rad_s is None else unit.gyro_rad_s[:160],
        )
        for name, unit in units.items()
    }
    settings = FilterSettings(burn_in_s=0.5)
    compiled = run_filter(mech, short, t, settings)
    reference = run_filter_reference(mech, short, t, settings)
    plain = run_filter(mech, short, t, FilterSettings(burn_in_s=0.0))
    ours, theirs = compiled.start["burn_in"], reference.start["burn_in"]
    assert ours["samples"] == theirs["samples"] == 50
    for group, added in ours["added_sigma_at_restart"].items():
        assert math.isclose(added, theirs["added_sigma_at_restart"][group], abs_tol=1e-9)
    assert max(ours["added_sigma_at_restart"].values()) > 0.0
    for joint, angles in compiled.joint_angles_rad.items():
        np.testing.assert_allclose(reference.joint_angles_rad[joint], angles, atol=1e-9)
    assert float(np.max(np.abs(compiled.nis - plain.nis))) > 1e-3


def test_burn_in_that_diverges_keeps_the_nominal_start() -> None:
    """A burn-in whose loop stops (here: a divergence bound no filter meets) hands back
    the nominal matching state, unchanged, and says why in ``start.burn_in.how``."""
    from imucal.estimation.matching import _initial_matching
    from imucal.estimation.model import build_model
    from imucal.estimation.run import _burn_in

    run = big_swing()
    mech, inputs, t_ns = inputs_of(run)
    units = cut_units(inputs, 75)
    model = build_model(mech, units, t_ns[75:], FilterSettings())
    nominal = _initial_matching(model)
    strict = FilterSettings(divergence_nis_ratio=1e-9, divergence_window_s=0.05)
    state, entry = _burn_in(model, t_ns[75:175], strict, nominal.copy(), True)
    assert "the burn-in stopped" in entry["how"] and "diverged" in entry["how"]
    assert entry["added_sigma_at_restart"] == {}
    np.testing.assert_array_equal(state, nominal)
    learned, ok = _burn_in(model, t_ns[75:175], FilterSettings(), nominal.copy(), True)
    assert ok["how"].startswith("a moving start: the filter ran")
    assert not np.array_equal(learned, nominal)
