"""The multi-position simulator against its own stated truth."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from commands.main import cli
from imucal.calibration.files import read_calibration
from imucal.io.readers import read_log
from imucal.simulate.multipos import MultiposConfig, fibonacci_sphere, simulate_multipos

G = 9.80665


@pytest.fixture(scope="module")
def run():  # type: ignore[no-untyped-def]
    return simulate_multipos(MultiposConfig(poses=12, units=("a", "b", "c"), seed=5))


def _pose_mask(t_ns: np.ndarray, pose) -> np.ndarray:  # type: ignore[no-untyped-def]
    return (t_ns >= pose.start_ns) & (t_ns <= pose.end_ns)


def test_truth_calibration_recovers_gravity_and_alignment(run) -> None:  # type: ignore[no-untyped-def]
    refs = {a.unit: a.matrix for a in run.truth.alignments}
    refs["a"] = np.eye(3)
    for unit, log in run.logs.items():
        cal = run.truth.units[unit]
        accel = cal.accelerometer.apply(log.accel)
        gyro = cal.gyroscope.apply(log.gyro)
        for pose in run.poses:
            m = _pose_mask(log.t_ns, pose)
            mean = accel[m].mean(axis=0)
            # ADXL335-class noise averaged over >= 500 samples: well below 1 mg.
            assert abs(np.linalg.norm(mean) - G) < 1e-3 * G
            np.testing.assert_allclose(refs[unit] @ mean / G, pose.up_body, atol=1e-3)
            assert np.abs(gyro[m]).mean() < 0.01  # at rest: noise only (rad/s)


def test_gyro_integrates_to_the_pose_change(run) -> None:  # type: ignore[no-untyped-def]
    log = run.logs["b"]
    cal = run.truth.units["b"].gyroscope
    rate = cal.apply(log.gyro)
    a_mn = run.truth.alignments[0].matrix
    for p0, p1 in zip(run.poses[:-1], run.poses[1:], strict=True):
        m = (log.t_ns > p0.end_ns) & (log.t_ns < p1.start_ns)
        steps = Rotation.from_rotvec(rate[m] * 0.01)
        total = Rotation.identity()
        for step in steps:
            total = total * step
        q0 = Rotation.from_quat(np.roll(p0.orientation, -1))
        q1 = Rotation.from_quat(np.roll(p1.orientation, -1))
        unit = Rotation.from_matrix(a_mn)
        expected = unit.inv() * q0.inv() * q1 * unit  # unit-frame rotation over the move
        assert (expected.inv() * total).magnitude() < np.radians(0.3)


def test_deterministic_and_spread() -> None:
    cfg = MultiposConfig(poses=6, seed=2, initial_rest_s=5.0)
    a, b = simulate_multipos(cfg), simulate_multipos(cfg)
    np.testing.assert_array_equal(a.logs["imu1"].accel, b.logs["imu1"].accel)
    c = simulate_multipos(MultiposConfig(poses=6, seed=3, initial_rest_s=5.0))
    assert not np.array_equal(a.logs["imu1"].accel, c.logs["imu1"].accel)
    d = fibonacci_sphere(24)
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1.0)
    np.testing.assert_allclose(d.T @ d / 24, np.eye(3) / 3, atol=0.02)


def test_adc_counts_and_scale_only() -> None:
    run = simulate_multipos(
        MultiposConfig(poses=6, seed=1, adc_bits=12, full_errors=False, initial_rest_s=5.0)
    )
    log = run.logs["imu0"]
    assert log.accel_unit == "counts"
    assert np.all(log.accel == np.round(log.accel))
    assert log.accel.min() >= 0 and log.accel.max() <= 4095
    m = run.truth.units["imu0"].accelerometer.matrix
    np.testing.assert_array_equal(m, np.diag(np.diag(m)))
    # ±3 g over 12 bits: about 683 counts per g.
    assert np.diag(m) == pytest.approx([G / 682.7] * 3, rel=0.1)


def test_cli_writes_logs_and_truth(tmp_path: Path, cli_runner) -> None:  # type: ignore[no-untyped-def]
    out = tmp_path / "mp"
    args = [
        "simulate",
        "multipos",
        "--poses",
        "5",
        "--units",
        "u0,u1",
        "--initial-rest-s",
        "5",
        "--seed",
        "4",
        "-o",
        str(out),
    ]
    result = cli_runner.invoke(cli, args)
    assert result.exit_code == 0, result.output
    truth = read_calibration(out / "truth.yaml")
    assert list(truth.units) == ["u0", "u1"]
    assert truth.alignments[0].unit == "u1"
    log = read_log(out / "u1.csv")
    assert log.n_samples == 500 + 4 * 500 + 4 * 300
    again = cli_runner.invoke(cli, args)
    assert again.exit_code == 1 and "exists" in again.output
    bad = cli_runner.invoke(cli, ["simulate", "multipos", "--units", "a,a", "-o", str(out)])
    assert bad.exit_code == 2
