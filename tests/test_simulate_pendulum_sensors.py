"""Per-unit sensors and mountings of the pendulum simulator (coherent with multipos).

Truths used: rigid-body joint constraints r_n + R A_1n u_n = joint centre; the same
motion simulated with every unit aligned (the rotated unit's truth must be A_1nᵀ of it);
exact inversion of raw = S @ true + offset without noise; the white-noise density of the
error model for the residual after calibration; the multi-position simulator's own
calibration truth for ``--sensors-from``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from scipy.spatial.transform import Rotation

from commands.main import cli
from imucal.calibration.files import read_calibration
from imucal.errors import InputError, SimulationError
from imucal.estimation.inputs import load_inputs
from imucal.io.readers import read_log
from imucal.io.yamlfile import read_yaml
from imucal.kinematics.mechanism import load_mechanism
from imucal.simulate.pendulum import (
    CALIBRATION_TRUTH,
    UNITS,
    UNITS_OF_BODY,
    DriveProfile,
    PendulumConfig,
    PendulumRun,
    pendulum_outputs,
    sensors_from_calibration,
    simulate_pendulum,
    true_calibration,
    write_pendulum,
)
from imucal.simulate.sensors import SensorErrorModel, preset, scale_misalignment

DRIVE = DriveProfile(waypoints=((0.0, 0.0), (3.0, 30.0), (5.0, 30.0)))
IDEAL = SensorErrorModel()
MOUNTINGS = {
    "imu1": Rotation.from_euler("ZYX", [120.0, -35.0, 70.0], degrees=True).as_matrix(),
    "imu3": Rotation.from_euler("ZYX", [-80.0, 10.0, 165.0], degrees=True).as_matrix(),
}


def base_config(**changes: object) -> PendulumConfig:
    """10 s: 1 s rest, 5 s drive to 30°, free swing."""
    values: dict[str, object] = {"duration_s": 10.0, "rest_s": 1.0, "drive": DRIVE, "seed": 4}
    values.update(changes)
    return PendulumConfig(**values)  # type: ignore[arg-type]


def sensor_errors(model: SensorErrorModel, seed: int, offset: float) -> dict[str, SensorErrorModel]:
    """Per-unit models with scale/misalignment and an offset drawn from ``seed``."""
    rng = np.random.default_rng(seed)
    return {
        u: model.with_(
            matrix=scale_misalignment(rng, 0.02, np.radians(0.5)),
            offset=offset * rng.standard_normal(3),
        )
        for u in UNITS
    }


@pytest.fixture(scope="module")
def aligned_run() -> PendulumRun:
    return simulate_pendulum(base_config(accel_model=IDEAL, gyro_model=IDEAL))


@pytest.fixture(scope="module")
def rotated_run() -> PendulumRun:
    """Noise-free sensors with S, offset per unit, and rotated second units."""
    return simulate_pendulum(
        base_config(
            accel_model=IDEAL,
            gyro_model=IDEAL,
            accel_models=sensor_errors(IDEAL, 1, 0.5),
            gyro_models=sensor_errors(IDEAL, 2, 0.02),
            mountings=MOUNTINGS,
        )
    )


def body_rotation(run: PendulumRun, body: str) -> np.ndarray:
    """(K, 3, 3) body-to-reference rotations from the truth quaternions (w first)."""
    quat = run.truth.orientations[body]
    return Rotation.from_quat(quat[:, [1, 2, 3, 0]]).as_matrix()


def test_joint_constraints_hold_with_rotated_mountings(rotated_run: PendulumRun) -> None:
    truth = rotated_run.truth
    body_of = {u: b for b, units in UNITS_OF_BODY.items() for u in units}
    for joint, per_unit in truth.vectors_m.items():
        for unit, u in per_unit.items():
            a_1n = rotated_run.config.mounting_of(unit)
            r_body = body_rotation(rotated_run, body_of[unit])
            joint_from_unit = truth.positions_m[unit] + r_body @ (a_1n @ u)
            np.testing.assert_allclose(joint_from_unit, truth.joint_positions_m[joint], atol=1e-12)
    # The rotated units' u really is in their own frame (not the body frame).
    assert not np.allclose(truth.vectors_m["base"]["imu1"], [0.0, 0.65, 0.0], atol=0.1)
    np.testing.assert_allclose(
        MOUNTINGS["imu1"] @ truth.vectors_m["base"]["imu1"], [0, 0.65, 0], atol=1e-15
    )
    # Placement offsets stay in the first unit's frame (SPEC §5).
    for body, (first, second) in UNITS_OF_BODY.items():
        offset = truth.offsets_m[body][second]
        np.testing.assert_array_equal(offset, [0.0, -0.5, 0.0])
        r_body = body_rotation(rotated_run, body)
        np.testing.assert_allclose(
            truth.positions_m[second], truth.positions_m[first] + r_body @ offset, atol=1e-12
        )
    assert rotated_run.mechanism["bodies"]["rod1"]["offsets"]["imu1"] == [0.0, -0.5, 0.0]


def test_rotated_units_sense_the_rotated_truth(
    aligned_run: PendulumRun, rotated_run: PendulumRun
) -> None:
    # Same motion (the mounting changes no physics); the sensed vectors are A_1nᵀ of it.
    np.testing.assert_array_equal(
        aligned_run.truth.joint_angles_rad["elbow"], rotated_run.truth.joint_angles_rad["elbow"]
    )
    for unit in UNITS:
        a_1n = rotated_run.config.mounting_of(unit)
        for name in ("specific_force_m_s2", "angular_rate_rad_s"):
            aligned = getattr(aligned_run.truth, name)[unit]
            rotated = getattr(rotated_run.truth, name)[unit]
            np.testing.assert_allclose(rotated, aligned @ a_1n, atol=1e-12)
            np.testing.assert_allclose(rotated @ a_1n.T, aligned, atol=1e-12)
    # The first units are not rotated: identical to the aligned run.
    np.testing.assert_array_equal(
        rotated_run.truth.specific_force_m_s2["imu0"], aligned_run.truth.specific_force_m_s2["imu0"]
    )


def test_truth_calibration_inverts_noise_free_raw_logs_exactly(rotated_run: PendulumRun) -> None:
    calibration = true_calibration(rotated_run.config)
    truth = rotated_run.truth
    for unit in UNITS:
        log = rotated_run.logs[unit]
        entry = calibration.units[unit]
        assert entry.accelerometer is not None and entry.gyroscope is not None
        # Raw logs differ from the truth by S and offset ...
        assert np.max(np.abs(log.accel - truth.specific_force_m_s2[unit])) > 0.05
        # ... and the calibration truth removes both.
        np.testing.assert_allclose(
            entry.accelerometer.apply(log.accel), truth.specific_force_m_s2[unit], atol=1e-12
        )
        assert log.gyro is not None
        np.testing.assert_allclose(
            entry.gyroscope.apply(log.gyro), truth.angular_rate_rad_s[unit], atol=1e-13
        )
    for alignment in calibration.alignments:
        assert alignment.reference == UNITS_OF_BODY[alignment.body][0]
        np.testing.assert_array_equal(alignment.matrix, MOUNTINGS[alignment.unit])


def test_truth_calibration_recovers_the_truth_to_noise_level() -> None:
    # Full preset noise (white, Gauss-Markov, random walk) with S and offsets per unit.
    accel, gyro = preset("adxl335"), preset("ly510")
    config = base_config(
        duration_s=60.0,
        accel_models=sensor_errors(accel, 5, 0.5),
        gyro_models=sensor_errors(gyro, 6, 0.02),
        mountings=MOUNTINGS,
    )
    run = simulate_pendulum(config)
    calibration = true_calibration(config)
    rate = config.rate_hz
    for unit in UNITS:
        log, entry = run.logs[unit], calibration.units[unit]
        assert entry.accelerometer is not None and entry.gyroscope is not None
        assert log.gyro is not None
        for model, corrected, true in (
            (accel, entry.accelerometer.apply(log.accel), run.truth.specific_force_m_s2[unit]),
            (gyro, entry.gyroscope.apply(log.gyro), run.truth.angular_rate_rad_s[unit]),
        ):
            error = corrected - true
            white = model.white_noise_density * np.sqrt(rate)
            # Sample-to-sample differences see only the white noise: std √2·N·√f.
            np.testing.assert_allclose(
                np.std(np.diff(error, axis=0), axis=0) / np.sqrt(2), white, rtol=0.05
            )
            # What is left is the slow bias: within 5σ of the Gauss-Markov law.
            assert np.all(np.abs(np.mean(error, axis=0)) < 5 * model.gm_sigma + 5 * white / 70)
            # Without the calibration the error is far larger (S and offset are real).
            raw_error = (log.accel if model is accel else log.gyro) - true
            assert np.max(np.abs(np.mean(raw_error, axis=0))) > 5 * np.max(model.gm_sigma)


def test_same_seed_same_output_and_files(tmp_path: Path) -> None:
    config = base_config(
        duration_s=4.0,
        accel_models=sensor_errors(preset("adxl335"), 7, 0.5),
        mountings=MOUNTINGS,
    )
    one, two = simulate_pendulum(config), simulate_pendulum(config)
    for unit in UNITS:
        np.testing.assert_array_equal(one.logs[unit].accel, two.logs[unit].accel)
    write_pendulum(one, tmp_path / "a")
    write_pendulum(two, tmp_path / "b")
    files = pendulum_outputs(tmp_path / "a", calibration=True)
    names = sorted(p.relative_to(tmp_path / "a") for p in (tmp_path / "a").rglob("*.*"))
    assert names == sorted(p.relative_to(tmp_path / "a") for p in files)
    for path in files:
        other = tmp_path / "b" / path.relative_to(tmp_path / "a")
        assert path.read_bytes() == other.read_bytes(), path


def test_written_truth_and_calibration(rotated_run: PendulumRun, tmp_path: Path) -> None:
    write_pendulum(rotated_run, tmp_path)
    truth = read_yaml(tmp_path / "truth.yaml", schema="imucal.pendulum-truth/1")
    config = rotated_run.config
    for unit in UNITS:
        sensors = truth["sensors"][unit]
        np.testing.assert_allclose(sensors["mounting"], config.mounting_of(unit), atol=1e-15)
        np.testing.assert_allclose(
            sensors["accelerometer"]["matrix"], config.accel_model_of(unit).matrix, atol=1e-15
        )
        np.testing.assert_allclose(
            sensors["gyroscope"]["offset"], config.gyro_model_of(unit).offset, atol=1e-15
        )
    np.testing.assert_allclose(truth["alignments"]["rod2"]["imu3"], MOUNTINGS["imu3"])
    assert truth["calibration"] == CALIBRATION_TRUTH
    mechanism = load_mechanism(tmp_path / "mechanism.yaml")
    assert mechanism.calibration == (tmp_path / CALIBRATION_TRUTH).resolve()
    calibration = read_calibration(tmp_path / CALIBRATION_TRUTH)
    accel = calibration.units["imu2"].accelerometer
    assert accel is not None
    np.testing.assert_allclose(accel.bias, config.accel_model_of("imu2").offset, atol=1e-15)
    # The estimator's input builder picks up the calibration and the mountings.
    inputs = load_inputs(mechanism)
    for unit in UNITS:
        np.testing.assert_allclose(inputs.units[unit].alignment, config.mounting_of(unit))
        np.testing.assert_allclose(
            inputs.units[unit].accel_m_s2, rotated_run.truth.specific_force_m_s2[unit], atol=1e-8
        )


def test_mounting_validation() -> None:
    with pytest.raises(SimulationError, match="rotation matrix"):
        PendulumConfig(mountings={"imu1": np.diag([1.0, 1.0, -1.0])})
    with pytest.raises(SimulationError, match="first unit of body rod2"):
        PendulumConfig(mountings={"imu2": MOUNTINGS["imu1"]})
    with pytest.raises(SimulationError, match="unknown units"):
        PendulumConfig(accel_models={"imu9": IDEAL})
    with pytest.raises(SimulationError, match="without a gyroscope"):
        PendulumConfig(accelerometer_only=("imu1",), gyro_models={"imu1": IDEAL})
    assert PendulumConfig().ideal_calibration
    assert PendulumConfig(mountings={"imu0": np.eye(3)}).ideal_calibration


# ------------------------------------------------------------------ --sensors-from


def multipos(tmp_path: Path, name: str, *extra: str) -> Path:
    out = tmp_path / name
    args = ["simulate", "multipos", "-o", str(out), "--poses", "3", "--initial-rest-s", "1"]
    args += ["--pose-s", "1", "--move-s", "1", *extra]
    result = CliRunner().invoke(cli, args)
    assert result.exit_code == 0, result.output
    return out / "truth.yaml"


def test_cli_sensors_from_multipos_truth(tmp_path: Path) -> None:
    rod1 = multipos(tmp_path, "rod1", "--body", "rod1", "--units", "imu0,imu1", "--seed", "1")
    rod2 = multipos(tmp_path, "rod2", "--body", "rod2", "--units", "imu2,imu3", "--seed", "2")
    out = tmp_path / "pendulum"
    args = ["simulate", "pendulum", "-o", str(out), "--duration", "3", "--rest", "1"]
    args += ["--drive", "2", "--sensors-from", str(rod1), "--sensors-from", str(rod2)]
    result = CliRunner().invoke(cli, args)
    assert result.exit_code == 0, result.output
    assert "calibration.truth.yaml" in result.stderr
    written = read_calibration(out / CALIBRATION_TRUTH)
    truth = read_yaml(out / "truth.yaml", schema="imucal.pendulum-truth/1")
    assert truth["sensors_from"] == [str(rod1), str(rod2)]
    for source in (rod1, rod2):
        given = read_calibration(source)
        for unit, entry in given.units.items():
            for kind in ("accelerometer", "gyroscope"):
                expected, got = getattr(entry, kind), getattr(written.units[unit], kind)
                np.testing.assert_allclose(got.bias, expected.bias, rtol=0, atol=1e-15)
                np.testing.assert_allclose(got.matrix, expected.matrix, rtol=1e-12)
                s = np.asarray(truth["sensors"][unit][kind]["matrix"])
                np.testing.assert_allclose(s @ expected.matrix, np.eye(3), atol=1e-12)
        (alignment,) = given.alignments
        (mine,) = [a for a in written.alignments if a.unit == alignment.unit]
        np.testing.assert_allclose(mine.matrix, alignment.matrix, atol=1e-15)
        np.testing.assert_allclose(truth["sensors"][alignment.unit]["mounting"], alignment.matrix)
    # The raw log of a rotated unit at rest reads S A_1nᵀ [0, g, 0] + offset.
    log = read_log(out / "run" / "imu1.csv")
    correction = written.units["imu1"].accelerometer
    assert correction is not None
    rest = correction.apply(log.accel[:50]).mean(axis=0)
    a_1n = next(a for a in written.alignments if a.unit == "imu1").matrix
    np.testing.assert_allclose(a_1n @ rest, [0.0, 9.80665, 0.0], atol=0.05)
    # A second run without --force is refused, naming the file.
    again = CliRunner().invoke(cli, args)
    assert again.exit_code == 1 and "exists already" in again.stderr


def test_cli_sensors_from_refuses_unusable_truths(tmp_path: Path) -> None:
    other = multipos(tmp_path, "other", "--units", "imu0,imu7")
    counts = multipos(tmp_path, "counts", "--adc-bits", "12")
    args = ["simulate", "pendulum", "--duration", "1", "--rest", "1", "--drive", "0"]
    for source, message in ((other, "'imu7' is not a pendulum unit"), (counts, "'counts'")):
        out = tmp_path / f"out-{source.parent.name}"
        result = CliRunner().invoke(cli, [*args, "-o", str(out), "--sensors-from", str(source)])
        assert result.exit_code == 1, result.output
        assert message in result.stderr and str(source) in result.stderr
        assert not out.exists() or not any(out.iterdir())
    good = multipos(tmp_path, "good", "--units", "imu2,imu3")
    twice = [*args, "-o", str(tmp_path / "twice"), "--sensors-from", str(good)]
    result = CliRunner().invoke(cli, [*twice, "--sensors-from", str(good)])
    assert result.exit_code == 1
    assert "units.imu2: unit 'imu2' has sensors already" in result.stderr


def test_alignment_given_the_other_way_round_is_inverted(tmp_path: Path) -> None:
    source = multipos(tmp_path, "rev", "--units", "imu3,imu2")
    calibration = read_calibration(source)
    config = sensors_from_calibration(PendulumConfig(), calibration, source=source)
    (alignment,) = calibration.alignments
    assert alignment.reference == "imu3"
    np.testing.assert_allclose(config.mounting_of("imu3"), alignment.matrix.T)
    with pytest.raises(InputError, match="the two units of a pendulum body"):
        bad = multipos(tmp_path, "bad", "--units", "imu0,imu2")
        sensors_from_calibration(PendulumConfig(), read_calibration(bad), source=bad)


def test_noise_follows_the_sensor_class_of_the_truth(tmp_path: Path) -> None:
    tactical = multipos(tmp_path, "tactical", "--preset", "tactical")
    config = sensors_from_calibration(PendulumConfig(), read_calibration(tactical))
    for unit in ("imu0", "imu1"):
        np.testing.assert_array_equal(
            config.accel_model_of(unit).white_noise_density,
            preset("tactical-accel").white_noise_density,
        )
        np.testing.assert_array_equal(
            config.gyro_model_of(unit).gm_sigma, preset("tactical-gyro").gm_sigma
        )
    assert config.accel_model_of("imu2") is config.accel_model  # not named: default kept
    # Without a sensor class in the file, the configuration's models give the noise.
    calibration = read_calibration(tactical)
    plain = type(calibration)(units=calibration.units, alignments=calibration.alignments)
    quiet = SensorErrorModel(white_noise_density=np.full(3, 1e-3))
    config = sensors_from_calibration(PendulumConfig(accel_model=quiet), plain)
    np.testing.assert_array_equal(config.accel_model_of("imu1").white_noise_density, 1e-3)
    accel = calibration.units["imu1"].accelerometer
    assert accel is not None
    np.testing.assert_allclose(
        config.accel_model_of("imu1").matrix @ accel.matrix, np.eye(3), atol=1e-12
    )
