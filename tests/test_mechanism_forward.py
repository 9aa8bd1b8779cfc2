"""Forward kinematics from joint angles against closed forms."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from mechanism_data import pendulum_data

from imucal.errors import InputError, MechanismError
from imucal.io.reference import JointAngles
from imucal.kinematics.forward import angle_rate, axis_rotation, forward_kinematics
from imucal.kinematics.mechanism import parse_mechanism
from imucal.kinematics.rotations import quat_to_matrix


def planar(elbow_vectors: dict[str, list[float]] | None = None) -> dict[str, Any]:
    return pendulum_data(elbow_vectors=elbow_vectors)


def _rz(a: np.ndarray) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    out = np.zeros((a.size, 3, 3))
    out[:, 0, 0], out[:, 0, 1], out[:, 1, 0], out[:, 1, 1], out[:, 2, 2] = c, -s, s, c, 1
    return out


def test_planar_double_pendulum_closed_form() -> None:
    mech = parse_mechanism(planar())
    rate = 200.0
    t = np.arange(0, 4.0, 1 / rate)
    t_ns = (1_000_000_000 + np.round(t * 1e9)).astype(np.int64)
    w1, w2 = 2 * math.pi * 0.7, 2 * math.pi * 1.1
    th1 = 0.9 * np.sin(w1 * t)
    th2 = 0.6 * np.sin(w2 * t + 0.4)
    dth1 = 0.9 * w1 * np.cos(w1 * t)
    dth2 = 0.6 * w2 * np.cos(w2 * t + 0.4)
    fk = forward_kinematics(
        mech,
        JointAngles(t_ns=t_ns, angles_rad={"base": th1, "elbow": th2}),
        derivative_window_s=0.1,
    )
    a1, a2 = th1, th1 + th2
    down = np.array([0.0, -1.0, 0.0])

    def point(angle: np.ndarray, length: float) -> np.ndarray:
        return length * np.einsum("kij,j->ki", _rz(angle), down)

    def speed(angle: np.ndarray, rate_: np.ndarray, length: float) -> np.ndarray:
        # d/dt of Rz(a) @ (0, -L, 0) = L * a' * (sin a, -cos a, 0) rotated ... closed form:
        return (
            length
            * rate_[:, None]
            * np.column_stack([np.cos(angle), np.sin(angle), np.zeros_like(angle)])
        )

    expected = {
        "imu0": (point(a1, 0.15), speed(a1, dth1, 0.15)),
        "imu1": (point(a1, 0.65), speed(a1, dth1, 0.65)),
        "imu2": (
            point(a1, 0.8) + point(a2, 0.15),
            speed(a1, dth1, 0.8) + speed(a2, dth1 + dth2, 0.15),
        ),
        "imu3": (
            point(a1, 0.8) + point(a2, 0.65),
            speed(a1, dth1, 0.8) + speed(a2, dth1 + dth2, 0.65),
        ),
    }
    inner = slice(20, -20)  # Savitzky-Golay edges use a one-sided fit
    for unit, (r, v) in expected.items():
        np.testing.assert_allclose(fk.positions_m[unit], r, atol=1e-12)
        np.testing.assert_allclose(fk.velocities_m_s[unit][inner], v[inner], atol=2e-4)
        np.testing.assert_allclose(fk.velocities_m_s[unit], v, atol=1e-2)
    np.testing.assert_allclose(quat_to_matrix(fk.orientations["rod2"]), _rz(a2), atol=1e-12)
    np.testing.assert_allclose(
        fk.angular_velocities_rad_s["rod2"][inner, 2], (dth1 + dth2)[inner], atol=3e-4
    )
    np.testing.assert_allclose(fk.joint_centres_m["elbow"], point(a1, 0.8), atol=1e-12)
    np.testing.assert_allclose(fk.joint_centres_m["base"], 0.0)


def test_initial_orientation_and_alignment() -> None:
    """A body mounted rotated: frames follow, positions do not change."""
    data = planar()
    # rod2's first unit is mounted turned by 90 deg about y (a fixed residual, not a twist)
    qy = [math.cos(math.pi / 4), 0.0, math.sin(math.pi / 4), 0.0]
    data["bodies"]["rod2"]["initial_orientation"] = qy
    r_mount = quat_to_matrix(np.array(qy))
    # vectors expressed in the mounted frame: u_frame = R_mount^T u_n
    for unit, y in (("imu2", 0.15), ("imu3", 0.65)):
        data["joints"]["elbow"]["vectors"][unit] = (r_mount.T @ [0.0, y, 0.0]).tolist()
    # imu3 additionally turned 30 deg about its own x relative to imu2 (A_23)
    a_23 = axis_rotation(np.array([1.0, 0.0, 0.0]), np.array([math.radians(30)]))[0]
    data["joints"]["elbow"]["vectors"]["imu3"] = (a_23.T @ r_mount.T @ [0.0, 0.65, 0.0]).tolist()
    mech = parse_mechanism(data)
    t_ns = np.arange(50, dtype=np.int64) * 10_000_000
    th = {"base": np.linspace(0, 1, 50), "elbow": np.linspace(0, -2, 50)}
    fk = forward_kinematics(mech, JointAngles(t_ns=t_ns, angles_rad=th), alignments={"imu3": a_23})
    plain = forward_kinematics(parse_mechanism(planar()), JointAngles(t_ns=t_ns, angles_rad=th))
    for unit in ("imu2", "imu3"):
        np.testing.assert_allclose(fk.positions_m[unit], plain.positions_m[unit], atol=1e-12)
    np.testing.assert_allclose(
        quat_to_matrix(fk.orientations["rod2"]),
        quat_to_matrix(plain.orientations["rod2"]) @ r_mount,
        atol=1e-12,
    )


def test_vectors_override_and_inconsistent_parent_vectors_are_averaged() -> None:
    data = planar(
        {
            "imu0": [0.0, -0.66, 0.0],
            "imu1": [0.0, -0.14, 0.0],
            "imu2": [0.0, 0.15, 0.0],
            "imu3": [0.0, 0.65, 0.0],
        }
    )
    mech = parse_mechanism(data)
    t_ns = np.arange(3, dtype=np.int64)
    angles = JointAngles(t_ns=t_ns, angles_rad={"base": np.zeros(3), "elbow": np.zeros(3)})
    fk = forward_kinematics(mech, angles)
    # imu0 says the elbow is at -0.81, imu1 says -0.79: the centre is their mean
    np.testing.assert_allclose(fk.joint_centres_m["elbow"][0], [0, -0.8, 0], atol=1e-12)
    fk2 = forward_kinematics(
        mech,
        angles,
        vectors_m={"elbow": {"imu0": np.array([0, -0.65, 0.0]), "imu1": np.array([0, -0.15, 0.0])}},
    )
    np.testing.assert_allclose(fk2.positions_m["imu3"][0], [0, -1.45, 0], atol=1e-12)


def test_fixed_and_spherical_joints() -> None:
    data = planar()
    data["joints"]["elbow"]["type"] = "fixed"
    del data["joints"]["elbow"]["axis"]
    mech = parse_mechanism(data)
    t_ns = np.arange(4, dtype=np.int64)
    fk = forward_kinematics(mech, JointAngles(t_ns=t_ns, angles_rad={"base": np.full(4, 0.5)}))
    np.testing.assert_allclose(fk.orientations["rod2"], fk.orientations["rod1"], atol=1e-12)
    data["joints"]["elbow"]["type"] = "spherical"
    with pytest.raises(MechanismError, match=r"joints\.elbow\.type: a spherical joint cannot"):
        forward_kinematics(
            parse_mechanism(data), JointAngles(t_ns=t_ns, angles_rad={"base": np.zeros(4)})
        )


def test_missing_joint_column() -> None:
    mech = parse_mechanism(planar())
    t_ns = np.arange(4, dtype=np.int64)
    with pytest.raises(InputError, match=r"enc\.csv: no angles for revolute joint 'elbow'"):
        forward_kinematics(
            mech, JointAngles(t_ns=t_ns, angles_rad={"base": np.zeros(4)}), source="enc.csv"
        )


@settings(max_examples=30, deadline=None)
@given(st.floats(0.1, 3.0), st.floats(0.0, 6.0), st.integers(50, 400))
def test_angle_rate_matches_derivative(freq: float, phase: float, rate: int) -> None:
    t = np.arange(0, 2.0, 1.0 / rate)
    t_ns = np.round(t * 1e9).astype(np.int64)
    w = 2 * math.pi * freq
    theta = np.angle(np.exp(1j * (3.0 * np.sin(w * t + phase))))  # wrapped on purpose
    expected = 3.0 * w * np.cos(w * t + phase)
    got = angle_rate(t_ns, theta, 0.1)
    inner = slice(rate // 10, -rate // 10)
    # cubic Savitzky-Golay over 0.1 s: error ~ (w*0.05)^4 relative
    np.testing.assert_allclose(got[inner], expected[inner], atol=3.0 * w * 0.02 + 1e-6)
    # non-uniform stamps fall back to central differences
    jitter = t_ns.copy()
    jitter[1::2] += 1_000_000 // rate
    got2 = angle_rate(jitter, theta, 0.1)
    assert np.all(np.isfinite(got2))


def test_initial_joint_angles_from_initial_orientations() -> None:
    data = planar()
    q = [math.cos(0.15), 0.0, 0.0, math.sin(0.15)]  # 0.3 rad about z
    data["bodies"]["rod1"]["initial_orientation"] = q
    data["bodies"]["rod2"]["initial_orientation"] = q
    from imucal.kinematics.forward import initial_joint_angles

    phi0 = initial_joint_angles(parse_mechanism(data))
    assert phi0["base"] == pytest.approx(0.3, abs=1e-12)
    assert phi0["elbow"] == pytest.approx(0.0, abs=1e-12)
    # with the pose given, the forward kinematics at the encoder angles (0.3, 0) is that pose
    t_ns = np.arange(2, dtype=np.int64)
    fk = forward_kinematics(
        parse_mechanism(data),
        JointAngles(t_ns=t_ns, angles_rad={"base": np.full(2, 0.3), "elbow": np.zeros(2)}),
    )
    np.testing.assert_allclose(fk.orientations["rod1"][0], q, atol=1e-12)
