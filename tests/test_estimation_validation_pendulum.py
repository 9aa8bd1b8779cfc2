"""The paper's experiment in simulation: the 2-DoF pendulum, 6 minutes, 2.5 cm u errors.

Truth is the simulator's exact motion (imucal.simulate.pendulum). One 6-minute run of
KF1 (u in the state, adaptive) and KF2 (u held) is shared by the assertions below:

- KF1's sum of absolute in-plane u errors (the components the joints observe) falls
  from its initial value to <= 1 cm within a few hundred steps of motion and stays there;
  the along-axis components are held exactly (not observable);
- joint angles within 0.3° RMS of the truth;
- in-plane unit positions within 0.5 % of the 0.8 m rod once u has converged;
- KF1 better than KF2 on positions (the paper's Fig. 8);
- NIS and NEES statistics (the NIS is conservative; the NEES shows the radial positions
  somewhat over-confident).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from imucal.estimation.run import (
    EstimateResult,
    FilterSettings,
    UnitInput,
    build_model,
    run_filter,
)
from imucal.estimation.state import StateLayout
from imucal.kinematics.mechanism import Mechanism
from imucal.simulate.pendulum import PendulumConfig, PendulumRun, simulate_pendulum
from imucal.simulate.pendulum_inputs import filter_inputs

ROD_M = 0.8


@dataclass
class Runs:
    run: PendulumRun
    mechanism: Mechanism
    kf1: EstimateResult
    kf2: EstimateResult
    nees: np.ndarray  # (samples,) NEES of [r_xy, v_xy, θ_z] after convergence
    nees_dof: int
    motion_start: int
    layout: StateLayout


def pendulum_inputs(run: PendulumRun) -> tuple[Mechanism, dict[str, UnitInput], np.ndarray]:
    case = filter_inputs(run)
    return case.mechanism, case.units, case.t_ns


@pytest.fixture(scope="module")
def runs() -> Runs:
    run = simulate_pendulum(PendulumConfig(duration_s=360.0, seed=0))
    mech, inputs, t_ns = pendulum_inputs(run)
    model = build_model(mech, inputs, t_ns, FilterSettings())
    layout = model.layout
    truth = run.truth
    start = int(np.argmax(np.abs(truth.rates_rad_s["rod1"]) > 0.02))
    samples: list[float] = []
    # NEES on the in-plane positions and velocities and the attitudes about z
    idx = np.concatenate([layout.r[:, :2].ravel(), layout.v[:, :2].ravel(), layout.theta[:, 2]])

    def observe(k: int, p: np.ndarray) -> None:
        if k < start + 3000 or k % 50:
            return
        observed.append((k, p[np.ix_(idx, idx)].copy()))

    observed: list[tuple[int, np.ndarray]] = []
    kf1 = run_filter(mech, inputs, t_ns, FilterSettings(), covariance_observer=observe)
    kf2 = run_filter(mech, inputs, t_ns, FilterSettings(estimate_vectors=False))
    for k, p in observed:
        err = []
        for u in layout.units:
            err.append(truth.positions_m[u][k, :2] - kf1.positions_m[u][k, :2])
        for u in layout.units:
            err.append(truth.velocities_m_s[u][k, :2] - kf1.velocities_m_s[u][k, :2])
        for b in layout.bodies:
            # error-state attitude about z: true angle minus estimated angle (planar motion)
            q_est, q_true = kf1.orientations[b][k], truth.orientations[b][k]
            ang = lambda q: 2 * np.arctan2(q[3], q[0])  # noqa: E731
            err.append(np.array([np.angle(np.exp(1j * (ang(q_true) - ang(q_est))))]))
        e = np.concatenate(err)
        samples.append(float(e @ np.linalg.solve(p, e)))
    return Runs(run, mech, kf1, kf2, np.asarray(samples), idx.size, start, layout)


def inplane_error_sum(result: EstimateResult, run: PendulumRun) -> np.ndarray:
    total = np.zeros(result.t_ns.size)
    for joint, per_unit in result.vectors_m.items():
        for unit, traj in per_unit.items():
            total += np.abs(traj[:, :2] - run.truth.vectors_m[joint][unit][:2]).sum(axis=1)
    return total


def test_vectors_converge_within_a_few_hundred_steps_of_motion(runs: Runs) -> None:
    err = inplane_error_sum(runs.kf1, runs.run)
    start = runs.motion_start
    assert 900 <= start <= 1100  # the drive starts after the 10 s rest
    initial = sum(
        np.abs(np.asarray(v)[:2] - runs.run.truth.vectors_m[j][u][:2]).sum()
        for j, per in runs.run.mechanism["joints"].items()
        for u, v in per["vectors"].items()
    )
    assert initial > 0.15  # 2.5 cm per component over 12 in-plane components
    # the drive ramps up slowly (a 5° swing in the first 10 s): the radial components
    # need centripetal acceleration, so the last centimetre takes a few swings
    assert np.max(err[start + 300 :]) <= 0.02
    assert np.max(err[start + 1000 :]) <= 0.01
    assert np.max(err[start + 3000 :]) <= 0.003
    assert err[-1] <= 0.002
    # KF2 keeps its initial vectors
    assert inplane_error_sum(runs.kf2, runs.run)[-1] == pytest.approx(initial, rel=1e-12)


def test_along_axis_components_are_held_and_reported(runs: Runs) -> None:
    layout = runs.layout
    for joint, per_unit in runs.kf1.vectors_m.items():
        for unit, traj in per_unit.items():
            initial = np.asarray(runs.run.mechanism["joints"][joint]["vectors"][unit])
            # the component along the axis (z, as estimated at the rest) never moves
            axis = layout.vectors[layout.vector_position(joint, unit)].axis_unit
            assert axis is not None and abs(axis[2]) > 0.9999
            along = traj @ axis
            assert np.ptp(along) < 1e-12
            assert along[0] == pytest.approx(initial @ axis, abs=1e-12)
            assert runs.kf1.vector_sigma_m[joint][unit][2] == pytest.approx(0.025, rel=1e-3)
            assert np.all(runs.kf1.vector_sigma_m[joint][unit][:2] < 1e-3)
    notes = " ".join(runs.kf1.unobservable)
    assert "joint base: the component of u along the axis is not observable" in notes
    assert "joint elbow: the component of u along the axis is not observable" in notes


def test_joint_angles_within_0p3_deg_rms(runs: Runs) -> None:
    for joint in ("base", "elbow"):
        err = runs.kf1.joint_angles_rad[joint] - runs.run.truth.joint_angles_rad[joint]
        assert np.degrees(np.sqrt(np.mean(err**2))) <= 0.3, joint
        err2 = runs.kf2.joint_angles_rad[joint] - runs.run.truth.joint_angles_rad[joint]
        assert np.degrees(np.sqrt(np.mean(err2**2))) < 5.0  # KF2 still tracks


def _position_errors(result: EstimateResult, run: PendulumRun, start: int) -> dict[str, float]:
    return {
        u: float(
            np.max(
                np.linalg.norm(
                    result.positions_m[u][start:, :2] - run.truth.positions_m[u][start:, :2], axis=1
                )
            )
        )
        for u in result.positions_m
    }


def test_positions_within_half_a_percent_of_the_rod(runs: Runs) -> None:
    converged = runs.motion_start + 3000  # 30 s of motion
    kf1 = _position_errors(runs.kf1, runs.run, converged)
    kf2 = _position_errors(runs.kf2, runs.run, converged)
    for unit, err in kf1.items():
        assert err <= 0.005 * ROD_M, unit
        assert err < kf2[unit], unit  # KF1 better than KF2 (paper Fig. 8)
    # along the axis the offset is the held (unobservable) error of u, reported separately
    for unit in kf1:
        z_err = (
            runs.kf1.positions_m[unit][converged:, 2]
            - runs.run.truth.positions_m[unit][converged:, 2]
        )
        assert np.ptp(z_err) < 2e-3


def test_nis_and_nees_statistics(runs: Runs) -> None:
    dof = runs.kf1.nis_dof[0]
    mean_nis = float(np.mean(runs.kf1.nis)) / dof
    # pseudo-measurements of exact constraints with 0.1–0.4 mm deviations: conservative
    # (0.23 per dof with the nominal R); the matching of R, on by default, must not make
    # the filter more cautious where the nominal R is right (its tests rarely reject)
    assert 0.18 < mean_nis < 1.0
    for name, added in runs.kf1.noise_added_sigma.items():
        assert np.mean(added > 0) < 0.25, name
    assert runs.nees.size > 500
    mean_nees = float(np.mean(runs.nees)) / runs.nees_dof
    # radial positions are over-confident by about 3x in σ (u's radial error ~0.3 mm
    # against σ ~0.1 mm), the rest is consistent: see docs/estimate.md
    assert 0.5 < mean_nees < 10.0
    assert np.all(np.isfinite(runs.kf2.nis))
