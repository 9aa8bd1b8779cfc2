"""Reference errors and forward kinematics against the simulated pendulum's truth."""

from __future__ import annotations

import dataclasses
import math
from functools import lru_cache

import numpy as np
import pytest

from imucal.errors import InputError
from imucal.estimation.reference import compare_to_reference, reference_on, wrap_angle
from imucal.io.reference import JointAngles
from imucal.kinematics.forward import forward_kinematics
from imucal.kinematics.mechanism import Mechanism, parse_mechanism
from imucal.kinematics.rotations import quat_exp, quat_multiply
from imucal.simulate.pendulum import PendulumConfig, PendulumRun, simulate_pendulum


@lru_cache(maxsize=1)
def run() -> PendulumRun:
    return simulate_pendulum(PendulumConfig(duration_s=30.0, rest_s=3.0, seed=3))


def mechanism() -> Mechanism:
    return parse_mechanism(run().mechanism)


def test_forward_kinematics_reproduces_truth_to_encoder_quantisation() -> None:
    sim = run()
    step = 2 * math.pi / 2**sim.config.encoder_bits
    fk = forward_kinematics(mechanism(), sim.reference, vectors_m=sim.truth.vectors_m)
    # worst case: half a step at each joint, lever arms up to the distal unit
    bound = {"imu0": 0.15, "imu1": 0.65, "imu2": 0.8 + 0.15, "imu3": 0.8 + 0.65}
    for unit, lever in bound.items():
        err = np.linalg.norm(fk.positions_m[unit] - sim.truth.positions_m[unit], axis=1)
        assert err.max() <= lever * step * 1.01 + 1e-9, unit
        assert err.max() > 0  # quantisation is there: the test can see an error
    # velocities from smoothed encoder rates: within a few cm/s of the truth
    for unit in bound:
        err = np.linalg.norm(fk.velocities_m_s[unit] - sim.truth.velocities_m_s[unit], axis=1)
        assert np.sqrt(np.mean(err**2)) < 0.01, unit


def test_true_vectors_matter() -> None:
    """With the mechanism's perturbed vectors the reference is off by centimetres."""
    sim = run()
    fk = forward_kinematics(mechanism(), sim.reference)
    err = np.linalg.norm(fk.positions_m["imu3"] - sim.truth.positions_m["imu3"], axis=1)
    assert err.max() > 0.01


def test_truth_as_estimate_has_quantisation_level_errors() -> None:
    sim = run()
    step = 2 * math.pi / 2**sim.config.encoder_bits
    cmp = compare_to_reference(mechanism(), sim.truth, sim.reference, vectors_m=sim.truth.vectors_m)
    # all but the first and last half derivative window (0.1 s = 10 samples at 100 Hz each),
    # where the reference velocity would be a one-sided extrapolation
    assert cmp.index.size == sim.truth.t_ns.size - 20
    assert np.array_equal(cmp.index, np.arange(10, sim.truth.t_ns.size - 10))
    assert any("first and last 0.1 s are not compared" in n for n in cmp.notes)
    for joint in ("base", "elbow"):
        assert cmp.joints[joint].angle_max_deg <= math.degrees(step / 2) * 1.001
        # uniform quantisation error: RMS = step / sqrt(12) (when the angle moves)
        assert cmp.joints[joint].angle_rms_deg == pytest.approx(
            math.degrees(step / math.sqrt(12)), rel=0.35
        )
    assert cmp.units["imu3"].position_max_m <= 1.45 * step
    assert cmp.units["imu3"].velocity_rms_m_s < 0.01
    for body in ("rod1", "rod2"):
        assert cmp.bodies[body].orientation_max_deg <= math.degrees(step) * 1.001
    summary = cmp.summary()
    assert set(summary["joints"]["base"]) == {
        "angle_rms_deg",
        "angle_max_deg",
        "angle_rms_offset_removed_deg",
        "angle_max_offset_removed_deg",
        "angle_offset_deg",
    }
    for joint in ("base", "elbow"):
        err = cmp.joints[joint]
        # the mean offset removed: RMS² = RMS_centred² + offset², exactly
        assert err.angle_rms_deg**2 == pytest.approx(
            err.angle_rms_offset_removed_deg**2 + err.angle_offset_deg**2, rel=1e-9
        )
    assert set(summary["units"]["imu0"]) == {
        "position_rms_m",
        "position_max_m",
        "velocity_rms_m_s",
        "velocity_max_m_s",
        "position_rms_across_axis_m",
        "position_max_across_axis_m",
    }


def test_known_errors_are_measured() -> None:
    """A constant position offset, angle offset and attitude tilt come out as given."""
    sim = run()
    truth = sim.truth
    shift = np.array([0.003, -0.004, 0.012])  # 5 mm in the plane, 12 mm along the axis
    tilt = np.array([0.0, 0.0, math.radians(0.7)])
    q_err = quat_exp(tilt)
    estimate = dataclasses.replace(
        truth,
        positions_m={**truth.positions_m, "imu1": truth.positions_m["imu1"] + shift},
        joint_angles_rad={
            **truth.joint_angles_rad,
            "elbow": truth.joint_angles_rad["elbow"] + 0.01,
        },
        orientations={
            **truth.orientations,
            "rod2": quat_multiply(q_err, truth.orientations["rod2"]),
        },
    )
    cmp = compare_to_reference(mechanism(), estimate, sim.reference, vectors_m=truth.vectors_m)
    assert cmp.units["imu1"].position_rms_m == pytest.approx(0.013, abs=0.0008)
    assert cmp.units["imu1"].position_rms_across_axis_m == pytest.approx(0.005, abs=0.0008)
    np.testing.assert_allclose(cmp.position_error_m["imu1"].mean(axis=0), shift, atol=3e-4)
    np.testing.assert_allclose(
        cmp.position_error_across_axis_m["imu1"].mean(axis=0), [0.003, -0.004, 0.0], atol=3e-4
    )
    assert cmp.joints["elbow"].angle_rms_deg == pytest.approx(math.degrees(0.01), abs=0.05)
    assert cmp.bodies["rod2"].orientation_rms_deg == pytest.approx(0.7, abs=0.1)
    assert np.mean(cmp.axis_angle_error_rad["rod2"]) == pytest.approx(tilt[2], abs=2e-3)


def test_reference_on_other_time_base_is_interpolated_and_noted() -> None:
    t_ref = np.arange(0, 1_000_000_001, 100_000_000, dtype=np.int64)  # 0..1 s at 10 Hz
    ref = JointAngles(t_ns=t_ref, angles_rad={"base": t_ref * 1e-9 * 2.0})
    t = np.arange(-200_000_000, 1_200_000_000, 50_000_000, dtype=np.int64)
    angles, index, notes = reference_on(ref, t)
    assert t[index[0]] == 0 and t[index[-1]] == 1_000_000_000
    np.testing.assert_allclose(angles.angles_rad["base"], t[index] * 1e-9 * 2.0, atol=1e-12)
    assert any("interpolated linearly" in n for n in notes)
    assert any("outside the reference's time span" in n for n in notes)
    _same, index2, notes2 = reference_on(ref, t_ref + 3, tolerance_ns=5)
    assert notes2 == [] and index2.size == t_ref.size
    with pytest.raises(InputError, match="does not overlap"):
        reference_on(ref, t + 10_000_000_000)


def test_wrap_angle() -> None:
    x = np.array([0.0, math.pi, -math.pi, 3 * math.pi / 2, -3 * math.pi / 2, 7.0])
    w = wrap_angle(x)
    assert np.all(w > -math.pi) and np.all(w <= math.pi)
    np.testing.assert_allclose(np.cos(w), np.cos(x), atol=1e-12)
    np.testing.assert_allclose(np.sin(w), np.sin(x), atol=1e-12)


def test_vector_errors_split_along_axis() -> None:
    from imucal.estimation.reference import vector_errors

    mech = mechanism()
    truth = run().truth.vectors_m
    k = 5
    est = {j: {u: np.tile(v, (k, 1)) for u, v in units.items()} for j, units in truth.items()}
    est["base"]["imu0"] = est["base"]["imu0"] + np.array([0.01, -0.02, 0.03])  # z = axis
    est["elbow"]["imu3"] = est["elbow"]["imu3"] + np.linspace(0.0, 1.0, k)[:, None] * [
        0.0,
        0.004,
        0.0,
    ]
    errs = vector_errors(mech, est, truth)
    np.testing.assert_allclose(errs.sum_m, 0.06 + np.linspace(0, 0.004, k), atol=1e-12)
    np.testing.assert_allclose(errs.sum_along_axis_m, 0.03, atol=1e-12)
    np.testing.assert_allclose(errs.sum_observable_m, 0.03 + np.linspace(0, 0.004, k), atol=1e-12)
    np.testing.assert_allclose(errs.final_m["base"]["imu0"], [0.01, -0.02, 0.03], atol=1e-12)
    np.testing.assert_allclose(errs.axis_in_unit["elbow"]["imu2"], [0, 0, 1])
    s = errs.summary()
    assert s["final_sum_m"] == pytest.approx(0.064)
    # "initial" is the mechanism's (perturbed) vectors, not the first estimate
    initial = sum(
        np.abs(joint.vectors_m[u] - truth[j][u]).sum()
        for j, joint in mech.joints.items()
        for u in joint.vectors_m
    )
    assert errs.initial_sum_m == pytest.approx(initial) and initial > 0.05
    initial_in_plane = sum(
        np.abs((joint.vectors_m[u] - truth[j][u])[:2]).sum()
        for j, joint in mech.joints.items()
        for u in joint.vectors_m
    )
    assert errs.initial_sum_observable_m == pytest.approx(initial_in_plane)
    with pytest.raises(InputError, match="no true vector for joint 'base', unit 'imu0'"):
        vector_errors(mech, est, {"elbow": truth["elbow"]})
