"""Files of ``imucal simulate pendulum``: layout, round trips, --force, the CLI."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner

from commands.main import cli
from imucal.errors import OutputExistsError
from imucal.io.readers import read_log
from imucal.io.reference import read_reference
from imucal.io.yamlfile import read_yaml
from imucal.kinematics.mechanism import load_mechanism
from imucal.noise.files import read_noise_folder
from imucal.simulate.pendulum import (
    UNITS,
    DriveProfile,
    PendulumConfig,
    PendulumRun,
    pendulum_outputs,
    simulate_pendulum,
    truth_columns,
    write_pendulum,
)

DRIVE = DriveProfile(waypoints=((0.0, 0.0), (3.0, 25.0), (5.0, 25.0)))


@pytest.fixture(scope="module")
def run() -> PendulumRun:
    return simulate_pendulum(PendulumConfig(duration_s=8.0, rest_s=1.0, drive=DRIVE, seed=11))


@pytest.fixture(scope="module")
def written(run: PendulumRun, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("pendulum")
    write_pendulum(run, out)
    return out


def test_writes_every_output(written: Path) -> None:
    for path in pendulum_outputs(written):
        assert path.is_file(), path
    names = sorted(p.relative_to(written).as_posix() for p in written.rglob("*") if p.is_file())
    assert names == sorted(p.relative_to(written).as_posix() for p in pendulum_outputs(written))


def test_logs_round_trip(run: PendulumRun, written: Path) -> None:
    for unit in UNITS:
        log = read_log(written / "run" / f"{unit}.csv")
        original = run.logs[unit]
        np.testing.assert_array_equal(log.t_ns, original.t_ns)
        np.testing.assert_allclose(log.accel, original.accel, rtol=1e-9, atol=1e-12)
        assert log.gyro is not None and original.gyro is not None
        np.testing.assert_allclose(log.gyro, original.gyro, rtol=1e-9, atol=1e-12)
    assert run.logs["imu0"].t_ns[0] == run.config.start_ns
    assert np.all(np.diff(run.logs["imu0"].t_ns) == 10_000_000)


def test_reference_round_trip(run: PendulumRun, written: Path) -> None:
    ref = read_reference(written / "run" / "encoders.csv")
    assert ref.joints == ["base", "elbow"]
    np.testing.assert_array_equal(ref.t_ns, run.truth.t_ns)
    for joint in ref.joints:
        np.testing.assert_array_equal(ref.angles_rad[joint], run.reference.angles_rad[joint])


def test_mechanism_file_loads_and_points_at_the_run(run: PendulumRun, written: Path) -> None:
    mechanism = load_mechanism(written / "mechanism.yaml")
    assert list(mechanism.bodies) == ["rod1", "rod2"]
    assert mechanism.bodies["rod2"].units == ("imu2", "imu3")
    np.testing.assert_allclose(mechanism.bodies["rod1"].offsets_m["imu1"], [0, -0.5, 0])
    np.testing.assert_allclose(mechanism.gravity_m_s2, [0, -9.80665, 0])
    assert mechanism.joints["base"].parent == "ground"
    assert mechanism.joints["elbow"].parent == "rod1"
    assert mechanism.joints["elbow"].child == "rod2"
    for joint in ("base", "elbow"):
        np.testing.assert_allclose(mechanism.joints[joint].axis, [0, 0, 1])  # type: ignore[arg-type]
        for unit, vector in mechanism.joints[joint].vectors_m.items():
            error = vector - run.truth.vectors_m[joint][unit]
            np.testing.assert_allclose(error, run.initial_vector_errors_m[joint][unit], atol=1e-12)
    for unit in UNITS:
        assert mechanism.logs[unit] == (written / "run" / f"{unit}.csv").resolve()
    assert mechanism.reference == (written / "run" / "encoders.csv").resolve()
    noise = read_noise_folder(mechanism.noise)  # type: ignore[arg-type]
    assert sorted(noise) == list(UNITS)
    gm = noise["imu2"].gyroscope["z"].gauss_markov  # type: ignore[index]
    assert gm is not None
    assert gm.tau_c == pytest.approx(run.config.gyro_model.gm_tau_c[2])
    assert noise["imu0"].accelerometer["y"].white_noise_density == pytest.approx(
        run.config.accel_model.white_noise_density[1]
    )


def test_truth_files(run: PendulumRun, written: Path) -> None:
    data = read_yaml(written / "truth.yaml", schema="imucal.pendulum-truth/1")
    assert data["seed"] == 11
    assert data["samples"] == run.config.n_samples
    np.testing.assert_allclose(data["vectors"]["elbow"]["imu0"], [0, -0.65, 0])
    np.testing.assert_allclose(data["offsets"]["rod2"]["imu3"], [0, -0.5, 0])
    assert data["initial_vector_error"]["norm_sum_m"] == pytest.approx(
        run.initial_vector_error_sum_m
    )
    assert data["motion"]["max_abs_joint_angle_deg"]["base"] > 5.0
    assert data["encoders"]["bits"] == 12
    assert data["sensors"]["imu3"]["gyroscope"]["full_scale"] == pytest.approx(np.radians(400))

    table = pd.read_csv(written / "truth.csv")
    names, values = truth_columns(run.truth)
    assert list(table.columns) == ["#timestamp [ns]", *names]
    assert table["#timestamp [ns]"].dtype == np.int64
    np.testing.assert_array_equal(table["#timestamp [ns]"].to_numpy(), run.truth.t_ns)
    np.testing.assert_allclose(table[names].to_numpy(), values, rtol=1e-9, atol=1e-12)
    # SPEC §6 states.csv column names.
    for column in ("base.angle [rad]", "imu3.r_x [m]", "imu0.v_z [m s^-1]", "rod2.q_w"):
        assert column in table.columns
    np.testing.assert_array_equal(table["elbow.imu0.u_y [m]"], -0.65)
    np.testing.assert_allclose(table["imu3.r_y [m]"].iloc[0], -1.45)


def test_existing_outputs_need_force(run: PendulumRun, tmp_path: Path) -> None:
    (tmp_path / "run").mkdir()
    (tmp_path / "run" / "encoders.csv").write_text("keep")
    with pytest.raises(OutputExistsError, match=r"encoders\.csv"):
        write_pendulum(run, tmp_path)
    # Nothing was written.
    assert sorted(p.name for p in tmp_path.rglob("*")) == ["encoders.csv", "run"]
    assert (tmp_path / "run" / "encoders.csv").read_text() == "keep"
    write_pendulum(run, tmp_path, force=True)
    assert read_reference(tmp_path / "run" / "encoders.csv").n_samples == run.config.n_samples


def test_cli_writes_a_run(tmp_path: Path) -> None:
    runner = CliRunner()
    out = tmp_path / "out"
    args = ["simulate", "pendulum", "-o", str(out), "--duration", "6", "--rest", "1"]
    args += ["--drive", "4", "--seed", "5", "--u-error-sigma", "0.01", "--encoder-bits", "10"]
    args += ["--amplitude", "20"]
    result = runner.invoke(cli, args)
    assert result.exit_code == 0, result.output
    assert "max |angle|" in result.stderr
    assert result.stdout == ""
    truth = read_yaml(out / "truth.yaml", schema="imucal.pendulum-truth/1")
    assert truth["seed"] == 5
    assert truth["encoders"]["step_rad"] == pytest.approx(2 * np.pi / 1024)
    assert truth["initial_vector_error"]["sigma_m"] == 0.01
    assert truth["drive"]["end_s"] == pytest.approx(5.0)
    assert max(a for _, a in truth["drive"]["waypoints_s_deg"]) == pytest.approx(20.0)
    assert read_log(out / "run" / "imu0.csv").n_samples == 600

    again = runner.invoke(cli, args)
    assert again.exit_code == 1
    assert "exists already" in again.stderr and "--force" in again.stderr
    forced = runner.invoke(cli, [*args, "--force"])
    assert forced.exit_code == 0, forced.output


def test_compressed_outputs(run: PendulumRun, tmp_path: Path) -> None:
    write_pendulum(run, tmp_path, compress=True)
    for path in pendulum_outputs(tmp_path, compress=True):
        assert path.is_file(), path
    assert not (tmp_path / "truth.csv").exists()
    mechanism = load_mechanism(tmp_path / "mechanism.yaml")
    assert mechanism.logs["imu2"] == (tmp_path / "run" / "imu2.csv.gz").resolve()
    assert mechanism.reference is not None and mechanism.reference.name == "encoders.csv.gz"
    ref = read_reference(mechanism.reference)
    np.testing.assert_array_equal(ref.angles_rad["elbow"], run.reference.angles_rad["elbow"])
    log = read_log(mechanism.logs["imu2"])
    np.testing.assert_allclose(log.accel, run.logs["imu2"].accel, rtol=1e-9, atol=1e-12)
    table = pd.read_csv(tmp_path / "truth.csv.gz")
    np.testing.assert_allclose(
        table["imu3.v_x [m s^-1]"], run.truth.velocities_m_s["imu3"][:, 0], rtol=1e-9, atol=1e-12
    )
    # The in-memory mapping keeps the plain names of the contract.
    assert run.mechanism["logs"]["imu0"] == "run/imu0.csv"


def test_cli_accelerometer_only_second_units(tmp_path: Path) -> None:
    out = tmp_path / "out"
    args = ["simulate", "pendulum", "-o", str(out), "--duration", "2", "--rest", "2"]
    result = CliRunner().invoke(cli, [*args, "--drive", "0", "--accel-only-second"])
    assert result.exit_code == 0, result.output
    assert read_log(out / "run" / "imu1.csv").gyro is None
    assert read_log(out / "run" / "imu3.csv").gyro is None
    assert read_log(out / "run" / "imu2.csv").gyro is not None
    assert (out / "run" / "imu1.csv").read_text().splitlines()[0].count("w_RS_S") == 0
    mechanism = load_mechanism(out / "mechanism.yaml")
    assert mechanism.bodies["rod1"].units == ("imu0", "imu1")
    noise = read_noise_folder(out / "noise")
    assert noise["imu1"].gyroscope is None and noise["imu0"].gyroscope is not None


@pytest.mark.parametrize(
    ("extra", "code", "message"),
    [
        (["--rest", "10", "--duration", "5"], 1, "rest must be between 0 and the duration"),
        (["--rate", "-1"], 2, "--rate"),
        (["--encoder-bits", "0"], 2, "--encoder-bits"),
        (["--amplitude", "180"], 2, "--amplitude"),
        (["--seed", "x"], 2, "--seed"),
    ],
)
def test_cli_errors(tmp_path: Path, extra: list[str], code: int, message: str) -> None:
    result = CliRunner().invoke(cli, ["simulate", "pendulum", "-o", str(tmp_path / "o"), *extra])
    assert result.exit_code == code
    assert message in result.stderr
    assert not (tmp_path / "o" / "mechanism.yaml").exists()


def test_cli_help_states_units_and_defaults() -> None:
    result = CliRunner().invoke(cli, ["simulate", "pendulum", "--help"])
    assert result.exit_code == 0
    text = " ".join(result.output.split())
    for fragment in (
        "--duration-s SECONDS",
        "--rate-hz HZ",
        "--rest-s SECONDS",
        "--u-error-sigma-m METRES",
        "bits",
        "default: 360.0",
        "default: 0.025",
        "default: 12",
    ):
        assert fragment in text, fragment
