"""The pendulum simulator's physics against independent truths.

Truths used: the energy of the rods computed from centre-of-mass velocity vectors (not
from the reduced Lagrangian), the power balance of the drive and friction, a hand-derived
closed form of the small-angle frequencies of two equal uniform rods, Newton-Euler
force/moment balance of each rod, finite differences of the truth, and rigid-body joint
constraints.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import cumulative_simpson

from imucal.errors import SimulationError
from imucal.simulate.dynamics import STANDARD_GRAVITY, DoublePendulum, Rod
from imucal.simulate.pendulum import (
    UNITS_OF_BODY,
    DriveProfile,
    PendulumConfig,
    PendulumRun,
    integrate_motion,
    simulate_pendulum,
)
from imucal.simulate.sensors import SensorErrorModel, preset

G = STANDARD_GRAVITY
IDEAL = SensorErrorModel()


#: A drive for short runs: up to 30°, braked to 15°, released after 16 s.
SHORT_DRIVE = DriveProfile(
    waypoints=((0.0, 0.0), (6.0, 30.0), (10.0, 30.0), (13.0, 15.0), (16.0, 15.0))
)


def short_config(**changes: object) -> PendulumConfig:
    """30 s: 2 s rest, 16 s drive, free swing."""
    base: dict[str, object] = {"duration_s": 30.0, "rest_s": 2.0, "drive": SHORT_DRIVE}
    base.update(changes)
    return PendulumConfig(**base)  # type: ignore[arg-type]


@pytest.fixture(scope="module")
def noisy_run() -> PendulumRun:
    return simulate_pendulum(short_config())


@pytest.fixture(scope="module")
def ideal_run() -> PendulumRun:
    return simulate_pendulum(short_config(accel_model=IDEAL, gyro_model=IDEAL, seed=3))


@pytest.fixture(scope="module")
def fine_run() -> PendulumRun:
    """1 kHz sampling, for finite differences with truncation errors far below 1e-6."""
    config = short_config(
        duration_s=12.0,
        rest_s=1.0,
        drive=SHORT_DRIVE.stretched(8.0),
        rate_hz=1000.0,
        accel_model=IDEAL,
        gyro_model=IDEAL,
    )
    return simulate_pendulum(config)


def derivative(x: np.ndarray, h: float) -> np.ndarray:
    """Five-point central difference at samples 2..K-3 (error h⁴/30 · x⁽⁵⁾)."""
    return (-x[4:] + 8 * x[3:-1] - 8 * x[1:-3] + x[:-4]) / (12 * h)


def t_seconds(run: PendulumRun) -> np.ndarray:
    return (run.truth.t_ns - run.truth.t_ns[0]) * 1e-9


# ----------------------------------------------------------------- equations of motion


def test_energy_conserved_without_drive_and_damping() -> None:
    config = PendulumConfig(
        duration_s=20.0,
        rest_s=0.0,
        drive=None,
        damping_base_n_m_s=0.0,
        damping_elbow_n_m_s=0.0,
        initial_angles_rad=(1.2, -0.8),
        initial_rates_rad_s=(0.5, 2.0),
    )
    t_s = np.arange(config.n_samples) / config.rate_hz
    motion = integrate_motion(config, t_s)
    model = config.pendulum()
    energy = model.energy_j(*motion.theta.T, *motion.rate.T)
    assert energy[0] > 5.0  # a large, chaotic swing
    assert np.max(np.abs(energy - energy[0])) / energy[0] < 1e-8
    # It really moved (a frozen integrator would conserve energy too).
    assert np.ptp(motion.theta[:, 1]) > 2.0


def test_power_balance_with_drive_and_damping(ideal_run: PendulumRun) -> None:
    truth, config = ideal_run.truth, ideal_run.config
    w1, w2 = truth.rates_rad_s["rod1"], truth.rates_rad_s["rod2"]
    power = (
        truth.torque_base_n_m * w1
        - config.damping_base_n_m_s * w1**2
        - config.damping_elbow_n_m_s * (w2 - w1) ** 2
    )
    work = cumulative_simpson(power, x=t_seconds(ideal_run), initial=0.0)
    gained = truth.energy_j - truth.energy_j[0]
    assert np.max(truth.energy_j) > 0.5  # the drive pumped energy in
    assert np.max(np.abs(gained - work)) < 1e-4 * np.max(truth.energy_j)


def test_small_angle_frequencies_closed_form() -> None:
    # Equal uniform rods: 7λ² − 42λ + 27 = 0 with ω² = λ g / L (derived by hand).
    length = 0.8
    model = DoublePendulum(Rod.uniform(length, 0.86), Rod.uniform(length, 0.86))
    lam = np.array([3.0 - math.sqrt(1008.0) / 14.0, 3.0 + math.sqrt(1008.0) / 14.0])
    expected_hz = np.sqrt(lam * G / length) / (2 * math.pi)
    np.testing.assert_allclose(model.small_angle_frequencies_hz(), expected_hz, rtol=1e-12)


def test_free_small_oscillation_in_the_lower_mode_has_the_closed_form_period() -> None:
    lam = 3.0 - math.sqrt(1008.0) / 14.0
    shape = (1.5 - 4.0 * lam / 3.0) / (lam / 2.0)  # θ2/θ1 of the lower mode
    amplitude = math.radians(0.5)
    config = PendulumConfig(
        duration_s=60.0,
        rest_s=0.0,
        drive=None,
        damping_base_n_m_s=0.0,
        damping_elbow_n_m_s=0.0,
        initial_angles_rad=(amplitude, shape * amplitude),
    )
    t_s = np.arange(config.n_samples) / config.rate_hz
    theta1 = integrate_motion(config, t_s).theta[:, 0]
    sign = np.signbit(theta1)
    idx = np.flatnonzero(sign[1:] != sign[:-1])
    crossings = t_s[idx] - theta1[idx] * (t_s[idx + 1] - t_s[idx]) / (theta1[idx + 1] - theta1[idx])
    period = 2.0 * np.mean(np.diff(crossings))
    expected = 2 * math.pi / math.sqrt(lam * G / config.rod_length_m)
    assert period == pytest.approx(expected, rel=2e-5)
    # A pure mode: the ratio of the angles stays the mode shape.
    theta2 = integrate_motion(config, t_s).theta[:, 1]
    big = np.abs(theta1) > 0.5 * amplitude
    np.testing.assert_allclose(theta2[big] / theta1[big], shape, rtol=1e-3)


def test_newton_euler_balance_of_each_rod(ideal_run: PendulumRun) -> None:
    """Forces from the centre-of-mass accelerations balance the moments on each rod."""
    truth, config = ideal_run.truth, ideal_run.config
    model = config.pendulum()
    r1, r2 = model.rod1, model.rod2
    g = np.array([0.0, -G])
    th1, th2 = truth.absolute_angles_rad["rod1"], truth.absolute_angles_rad["rod2"]
    w1, w2 = truth.rates_rad_s["rod1"], truth.rates_rad_s["rod2"]
    a1, a2 = truth.angular_accelerations_rad_s2["rod1"], truth.angular_accelerations_rad_s2["rod2"]

    def d(th: np.ndarray) -> np.ndarray:
        return np.column_stack([np.sin(th), -np.cos(th)])

    def e(th: np.ndarray) -> np.ndarray:
        return np.column_stack([np.cos(th), np.sin(th)])

    def cross(p: np.ndarray, f: np.ndarray) -> np.ndarray:
        return p[:, 0] * f[:, 1] - p[:, 1] * f[:, 0]

    r_com1 = r1.com_m * d(th1)
    r_elbow = r1.length_m * d(th1)
    r_com2 = r_elbow + r2.com_m * d(th2)
    acc_com1 = r1.com_m * (a1[:, None] * e(th1) - (w1**2)[:, None] * d(th1))
    acc_elbow = r1.length_m * (a1[:, None] * e(th1) - (w1**2)[:, None] * d(th1))
    acc_com2 = acc_elbow + r2.com_m * (a2[:, None] * e(th2) - (w2**2)[:, None] * d(th2))
    force_elbow_on_2 = r2.mass_kg * (acc_com2 - g)
    force_base_on_1 = r1.mass_kg * (acc_com1 - g) + force_elbow_on_2
    friction_elbow = -config.damping_elbow_n_m_s * (w2 - w1)  # on rod 2
    moment2 = cross(r_elbow - r_com2, force_elbow_on_2) + friction_elbow
    moment1 = (
        cross(-r_com1, force_base_on_1)
        + cross(r_elbow - r_com1, -force_elbow_on_2)
        + truth.torque_base_n_m
        - config.damping_base_n_m_s * w1
        - friction_elbow
    )
    np.testing.assert_allclose(moment2, r2.inertia_kg_m2 * a2, atol=1e-10)
    np.testing.assert_allclose(moment1, r1.inertia_kg_m2 * a1, atol=1e-10)


@settings(max_examples=50, deadline=None)
@given(
    state=st.lists(st.floats(-10.0, 10.0), min_size=4, max_size=4),
    torque=st.floats(-5.0, 5.0),
)
def test_scalar_fast_paths_agree_with_vectorised(state: list[float], torque: float) -> None:
    model = DoublePendulum(
        Rod.uniform(0.8, 0.9),
        Rod(0.7, 0.5, 0.3, 0.02),
        damping_base_n_m_s=0.01,
        damping_elbow_n_m_s=0.03,
    )
    th1, th2, w1, w2 = state
    fast = model.angular_accelerations_scalar(th1, th2, w1, w2, torque)
    slow = model.angular_accelerations(th1, th2, w1, w2, torque)
    np.testing.assert_allclose(fast, [float(slow[0]), float(slow[1])], rtol=1e-12, atol=1e-12)
    assert model.energy_scalar_j(th1, th2, w1, w2) == pytest.approx(
        float(model.energy_j(th1, th2, w1, w2)), rel=1e-12, abs=1e-12
    )


def test_rod_and_drive_validation() -> None:
    with pytest.raises(SimulationError, match="positive length"):
        Rod(0.0, 1.0, 0.0, 0.0)
    with pytest.raises(SimulationError, match="damping"):
        DoublePendulum(Rod.uniform(1, 1), Rod.uniform(1, 1), damping_base_n_m_s=-1)
    with pytest.raises(SimulationError, match="first at 0 s"):
        DriveProfile(waypoints=((1.0, 0.0), (2.0, 10.0)))
    with pytest.raises(SimulationError, match="amplitudes"):
        DriveProfile(waypoints=((0.0, 0.0), (2.0, 200.0)))
    with pytest.raises(SimulationError, match="max_torque_n_m"):
        DriveProfile(max_torque_n_m=0.0)


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"duration_s": 0.0}, "duration"),
        ({"rate_hz": -1.0}, "rate"),
        ({"duration_s": 0.01}, "fewer than two samples"),
        ({"rest_s": 400.0}, "rest"),
        ({"unit_distances_m": (0.5, 0.2)}, "unit distances"),
        ({"encoder_bits": 0}, "encoder bits"),
        ({"seed": -1}, "seed"),
        ({"u_error_sigma_m": -0.1}, "u_error_sigma_m"),
        ({"accelerometer_only": ("imu9",)}, "unknown units"),
        ({"accelerometer_only": ("imu0", "imu1")}, "rod1 needs at least one unit"),
    ],
)
def test_config_validation(changes: dict[str, object], message: str) -> None:
    with pytest.raises(SimulationError, match=message):
        PendulumConfig(**changes)  # type: ignore[arg-type]


def test_drive_reaches_its_schedule() -> None:
    drive = DriveProfile()
    assert drive.duration_s == 140.0
    assert drive.amplitude_rad(37.0) == pytest.approx(math.radians(35.0))
    assert drive.amplitude_rad(500.0) == pytest.approx(math.radians(45.0))
    stretched = drive.stretched(14.0)
    assert stretched.duration_s == pytest.approx(14.0)
    assert stretched.amplitude_rad(3.7) == pytest.approx(math.radians(35.0))
    scaled = drive.scaled(90.0)
    assert scaled.amplitude_rad(37.0) == pytest.approx(math.radians(70.0))
    assert scaled.max_torque_n_m == drive.max_torque_n_m
    with pytest.raises(SimulationError, match="peak amplitude"):
        drive.scaled(0.0)


# --------------------------------------------------------------------- kinematic truth


def test_truth_is_consistent_with_finite_differences(fine_run: PendulumRun) -> None:
    truth = fine_run.truth
    h = 1.0 / fine_run.config.rate_hz
    gravity = np.array([0.0, -G, 0.0])
    assert np.max(np.abs(truth.rates_rad_s["rod2"])) > 2.0  # a lively swing
    for body, units in UNITS_OF_BODY.items():
        theta = truth.absolute_angles_rad[body]
        rate = truth.rates_rad_s[body]
        np.testing.assert_allclose(derivative(theta, h), rate[2:-2], atol=1e-7)
        accel = truth.angular_accelerations_rad_s2[body]
        np.testing.assert_allclose(derivative(rate, h), accel[2:-2], atol=1e-5)
        # Quaternion: rotation about z by the body angle.
        q = truth.orientations[body]
        np.testing.assert_allclose(2 * np.arctan2(q[:, 3], q[:, 0]), theta, atol=1e-12)
        for unit in units:
            r, v = truth.positions_m[unit], truth.velocities_m_s[unit]
            a = truth.accelerations_m_s2[unit]
            np.testing.assert_allclose(derivative(r, h), v[2:-2], atol=1e-7)
            np.testing.assert_allclose(derivative(v, h), a[2:-2], atol=1e-5)
            # Specific force: R^T (a - g), R from the quaternion's angle.
            c, s = np.cos(theta), np.sin(theta)
            diff = a - gravity
            f_expected = np.column_stack(
                [c * diff[:, 0] + s * diff[:, 1], -s * diff[:, 0] + c * diff[:, 1], diff[:, 2]]
            )
            np.testing.assert_allclose(truth.specific_force_m_s2[unit], f_expected, atol=1e-12)
            np.testing.assert_allclose(truth.angular_rate_rad_s[unit][:, 2], rate, atol=0)
            np.testing.assert_array_equal(truth.angular_rate_rad_s[unit][:, :2], 0.0)
            assert np.max(np.abs(r[:, 2])) == 0.0  # planar


def test_joint_constraints_hold_in_the_truth(ideal_run: PendulumRun) -> None:
    truth = ideal_run.truth
    body_of = {u: b for b, units in UNITS_OF_BODY.items() for u in units}
    elbow = truth.joint_positions_m["elbow"]
    np.testing.assert_allclose(np.linalg.norm(elbow, axis=1), 0.8, atol=1e-12)
    np.testing.assert_array_equal(truth.joint_positions_m["base"], 0.0)
    assert set(truth.vectors_m["base"]) == {"imu0", "imu1"}
    assert set(truth.vectors_m["elbow"]) == {"imu0", "imu1", "imu2", "imu3"}
    for joint, per_unit in truth.vectors_m.items():
        joint_pos = truth.joint_positions_m[joint]
        for unit, u in per_unit.items():
            theta = truth.absolute_angles_rad[body_of[unit]]
            c, s = np.cos(theta), np.sin(theta)
            ru = np.column_stack([c * u[0] - s * u[1], s * u[0] + c * u[1], np.full_like(c, u[2])])
            np.testing.assert_allclose(truth.positions_m[unit] + ru, joint_pos, atol=1e-12)
            # Velocity constraint v + R (ω × u) = joint velocity (zero at the base).
            w = truth.rates_rad_s[body_of[unit]]
            v_joint = truth.velocities_m_s[unit] + w[:, None] * np.column_stack(
                [-ru[:, 1], ru[:, 0], np.zeros_like(c)]
            )
            if joint == "base":
                np.testing.assert_allclose(v_joint, 0.0, atol=1e-12)
    # Placement offsets (SPEC §5): imu1 = imu0 + R u_01, imu3 = imu2 + R u_23.
    for body, (first, second) in UNITS_OF_BODY.items():
        offset = truth.offsets_m[body][second]
        np.testing.assert_array_equal(offset, [0.0, -0.5, 0.0])
        theta = truth.absolute_angles_rad[body]
        ro = np.column_stack([-np.sin(theta) * offset[1], np.cos(theta) * offset[1], 0 * theta])
        np.testing.assert_allclose(
            truth.positions_m[second], truth.positions_m[first] + ro, atol=1e-12
        )


def test_paper_geometry_eq_47(ideal_run: PendulumRun) -> None:
    vectors = ideal_run.truth.vectors_m
    expected = {
        "base": {"imu0": [0, 0.15, 0], "imu1": [0, 0.65, 0]},
        "elbow": {
            "imu0": [0, -0.65, 0],
            "imu1": [0, -0.15, 0],
            "imu2": [0, 0.15, 0],
            "imu3": [0, 0.65, 0],
        },
    }
    for joint, per_unit in expected.items():
        for unit, u in per_unit.items():
            np.testing.assert_allclose(vectors[joint][unit], u, atol=1e-15)
    r0 = {u: p[0] for u, p in ideal_run.truth.positions_m.items()}
    np.testing.assert_allclose(r0["imu0"], [0, -0.15, 0], atol=1e-15)
    np.testing.assert_allclose(r0["imu3"], [0, -1.45, 0], atol=1e-15)


# --------------------------------------------------------------------------- sensors


def test_ideal_sensors_read_the_truth(ideal_run: PendulumRun) -> None:
    for unit, log in ideal_run.logs.items():
        np.testing.assert_array_equal(log.accel, ideal_run.truth.specific_force_m_s2[unit])
        assert log.gyro is not None
        np.testing.assert_array_equal(log.gyro, ideal_run.truth.angular_rate_rad_s[unit])


def test_accelerometer_reads_plus_g_on_y_at_rest(noisy_run: PendulumRun) -> None:
    rest = t_seconds(noisy_run) < noisy_run.config.rest_s - 0.01
    assert rest.sum() >= 190
    for unit, log in noisy_run.logs.items():
        f_rest = noisy_run.truth.specific_force_m_s2[unit][rest]
        np.testing.assert_allclose(f_rest, np.broadcast_to([0.0, G, 0.0], f_rest.shape), atol=1e-15)
        # GM bias σ = 2 mg per axis plus averaged white noise: 0.1 m/s² is > 4σ.
        np.testing.assert_allclose(log.accel[rest].mean(axis=0), [0.0, G, 0.0], atol=0.1)
        assert log.gyro is not None
        np.testing.assert_allclose(log.gyro[rest].mean(axis=0), 0.0, atol=1e-3)


def test_sensor_noise_has_the_model_density(noisy_run: PendulumRun) -> None:
    truth, config = noisy_run.truth, noisy_run.config
    for unit, log in noisy_run.logs.items():
        error = log.accel - truth.specific_force_m_s2[unit]
        # Differencing removes the slow biases; white noise of density N has std N√f.
        sigma = np.std(np.diff(error, axis=0), axis=0) / math.sqrt(2)
        expected = config.accel_model.white_noise_density * math.sqrt(config.rate_hz)
        np.testing.assert_allclose(sigma, expected, rtol=0.05)


def test_encoders_agree_with_integrated_gyro_rates(
    ideal_run: PendulumRun, noisy_run: PendulumRun
) -> None:
    for run, tolerance in ((ideal_run, None), (noisy_run, 0.03)):
        t = t_seconds(run)
        step = run.config.encoder_step_rad
        gyro = {u: log.gyro[:, 2] for u, log in run.logs.items() if log.gyro is not None}
        rates = {"base": gyro["imu0"], "elbow": gyro["imu2"] - gyro["imu0"]}
        for joint, rate in rates.items():
            integrated = cumulative_simpson(rate, x=t, initial=0.0)
            encoder = run.reference.angles_rad[joint]
            assert np.ptp(encoder) > 0.5  # the joint moved by tens of degrees
            diff = np.abs(integrated - encoder)
            if tolerance is None:
                # Quantisation (half a step) plus Simpson error on the exact rates.
                assert np.max(diff) < step / 2 + 1e-6
            else:
                # 4σ of gyro bias (GM 0.01°/s), white noise and random walk over 30 s.
                assert np.max(diff) < tolerance


def test_encoders_are_quantised_truth(noisy_run: PendulumRun) -> None:
    step = noisy_run.config.encoder_step_rad
    assert step == pytest.approx(2 * math.pi / 4096)
    for joint, angle in noisy_run.reference.angles_rad.items():
        counts = angle / step
        np.testing.assert_allclose(counts, np.round(counts), atol=1e-9)
        truth = noisy_run.truth.joint_angles_rad[joint]
        assert np.max(np.abs(angle - truth)) <= step / 2 + 1e-12
    elbow = noisy_run.truth.joint_angles_rad["elbow"]
    np.testing.assert_allclose(
        elbow,
        noisy_run.truth.absolute_angles_rad["rod2"] - noisy_run.truth.absolute_angles_rad["rod1"],
    )


def test_saturation_is_reported() -> None:
    config = PendulumConfig(
        duration_s=1.0, rest_s=1.0, drive=None, accel_model=preset("adxl335").with_(full_scale=5.0)
    )
    run = simulate_pendulum(config)
    assert any("imu0 accelerometer" in note and "beyond full scale" in note for note in run.notes)
    assert np.max(np.abs(run.logs["imu0"].accel)) == 5.0


def test_accelerometer_only_units() -> None:
    base = short_config(duration_s=3.0, drive=None)
    full = simulate_pendulum(base)
    partial = simulate_pendulum(
        PendulumConfig(**{**base.__dict__, "accelerometer_only": ("imu1", "imu3")})
    )
    assert partial.logs["imu1"].gyro is None and partial.logs["imu3"].gyro is None
    assert partial.logs["imu0"].gyro is not None
    # The accelerometer streams do not depend on which units have gyroscopes.
    for unit in ("imu0", "imu1", "imu2", "imu3"):
        np.testing.assert_array_equal(partial.logs[unit].accel, full.logs[unit].accel)


def test_deterministic_for_a_seed() -> None:
    config = short_config(duration_s=4.0, rest_s=1.0, drive=SHORT_DRIVE.stretched(2.0))
    one, two = simulate_pendulum(config), simulate_pendulum(config)
    other = simulate_pendulum(PendulumConfig(**{**config.__dict__, "seed": 1}))
    for unit in one.logs:
        np.testing.assert_array_equal(one.logs[unit].accel, two.logs[unit].accel)
        np.testing.assert_array_equal(one.logs[unit].gyro, two.logs[unit].gyro)
        assert not np.array_equal(one.logs[unit].accel, other.logs[unit].accel)
    assert one.mechanism == two.mechanism
    assert one.mechanism != other.mechanism
    np.testing.assert_array_equal(
        one.reference.angles_rad["base"], two.reference.angles_rad["base"]
    )
    # Same seed, same motion: only the noise depends on the seed.
    np.testing.assert_array_equal(one.truth.positions_m["imu3"], other.truth.positions_m["imu3"])


def test_initial_vector_errors_have_the_set_sigma() -> None:
    errors = []
    for seed in range(150):
        run = simulate_pendulum(PendulumConfig(duration_s=0.03, rest_s=0.03, drive=None, seed=seed))
        for joint, per_unit in run.mechanism["joints"].items():
            for unit, vector in per_unit["vectors"].items():
                truth = run.truth.vectors_m[joint][unit]
                errors.append(np.asarray(vector) - truth)
                np.testing.assert_allclose(
                    run.initial_vector_errors_m[joint][unit], errors[-1], atol=1e-12
                )
    values = np.concatenate(errors)
    assert values.size == 150 * 18
    # σ̂ has a relative standard error of 1/√(2n) ≈ 1.4 %: 5 % is > 3.5σ.
    assert np.std(values) == pytest.approx(0.025, rel=0.05)
    assert abs(np.mean(values)) < 4 * 0.025 / math.sqrt(values.size)
    # Components are independent: the x, y and z errors are uncorrelated.
    xyz = np.array(errors)
    corr = np.corrcoef(xyz.T)
    assert np.max(np.abs(corr - np.eye(3))) < 0.1


def test_zero_sigma_gives_the_true_vectors() -> None:
    run = simulate_pendulum(
        PendulumConfig(duration_s=0.03, rest_s=0.03, drive=None, u_error_sigma_m=0.0)
    )
    for joint, per_unit in run.mechanism["joints"].items():
        for unit, vector in per_unit["vectors"].items():
            np.testing.assert_array_equal(vector, run.truth.vectors_m[joint][unit])
    assert run.initial_vector_error_sum_m == 0.0


def test_default_run_swings_large_within_sensor_range() -> None:
    """The 6-minute default: rest, drive to tens of degrees, free swing; no clipping."""
    run = simulate_pendulum(PendulumConfig())
    truth = run.truth
    t = t_seconds(run)
    assert run.config.n_samples == 36_000 and t[-1] == pytest.approx(359.99)
    assert run.notes == ()  # no sensor saturates
    rod1 = np.degrees(np.abs(truth.absolute_angles_rad["rod1"]))
    rod2 = np.degrees(np.abs(truth.absolute_angles_rad["rod2"]))
    assert np.all(rod1[t < 10.0] == 0.0)  # hanging rest
    assert 40.0 < rod1.max() < 50.0 and 45.0 < rod2.max() < 60.0
    assert 15.0 < np.degrees(np.abs(truth.joint_angles_rad["elbow"])).max() < 40.0
    assert rod1[(t > 100) & (t < 150)].max() > 40.0  # the last driven plateau
    assert rod1[t > 300].max() < 20.0  # swung down
    assert np.all(truth.torque_base_n_m[t > 152.0] == 0.0)  # free swing
    energy = truth.energy_j
    assert np.all(np.diff(energy[t > 152.0]) <= 1e-12)  # friction only takes energy out
