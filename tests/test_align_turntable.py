"""``imucal align --turntable-rate / --turntable-angle`` on a synthetic turntable log.

The unit starts tilted, rests, then turns 90° at a time about one of its own axes
(either sense) at a known constant rate of 15 °/s with 0.5 s ramps, resting between the
turns. 90° turns of a generic start direction visit up to 24 distinct gravity directions.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from commands.main import cli
from imucal.calibration.files import read_calibration
from imucal.io.logs import ImuLog, write_log

G = 9.80665
RATE_HZ = 100.0
RATE = math.radians(15.0)
RAMP_S = 0.5


def _turn_profile() -> np.ndarray:
    """Rate profile (n,) of one 90° turn: linear ramps, constant 15 °/s."""
    steady_s = math.radians(90.0) / RATE - RAMP_S
    ramp = np.arange(1, round(RAMP_S * RATE_HZ) + 1) / (RAMP_S * RATE_HZ)
    profile = np.concatenate([ramp, np.ones(round(steady_s * RATE_HZ)), ramp[::-1]]) * RATE
    # Scale so the sampled rectangle-rule angle is exactly 90° (dt = 0.01 s).
    return profile * math.radians(90.0) / (profile.sum() / RATE_HZ)


@pytest.fixture(scope="module")
def turntable_log(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, np.ndarray]:
    rng = np.random.default_rng(4)
    s_accel = np.diag([1.01, 0.99, 1.005])
    s_accel[0, 1], s_accel[1, 2] = 0.004, -0.003
    s_gyro = np.eye(3) + 0.01 * rng.normal(size=(3, 3))
    b_accel = np.array([0.2, -0.1, 0.15])
    b_gyro = np.array([0.01, -0.02, 0.015])
    orientation = Rotation.from_rotvec([0.4, -0.7, 0.2])  # body to navigation
    omega = [np.zeros((1200, 3))]
    quats = [np.tile(orientation.as_quat(), (1200, 1))]
    profile = _turn_profile()
    axes = [0, 1, 2] * 8
    signs = rng.choice([-1.0, 1.0], size=len(axes))
    for axis, sign in zip(axes, signs, strict=True):
        w = np.zeros((profile.size, 3))
        w[:, axis] = sign * profile
        steps = Rotation.from_rotvec(w / RATE_HZ)
        seq = []
        for step in steps:
            orientation = orientation * step
            seq.append(orientation.as_quat())
        omega += [w, np.zeros((400, 3))]
        quats += [np.array(seq), np.tile(orientation.as_quat(), (400, 1))]
    w_true = np.vstack(omega)
    body_to_nav = Rotation.from_quat(np.vstack(quats))
    f_true = body_to_nav.inv().apply(np.tile([0.0, 0.0, G], (w_true.shape[0], 1)))
    accel = f_true @ s_accel.T + b_accel + rng.normal(scale=1.5e-3 * G, size=f_true.shape)
    gyro = w_true @ s_gyro.T + b_gyro + rng.normal(scale=math.radians(0.17), size=w_true.shape)
    t_ns = (np.arange(w_true.shape[0]) * 1e7).astype(np.int64) + 10**18
    path = tmp_path_factory.mktemp("turntable") / "imu0.csv"
    write_log(path, ImuLog(unit="imu0", t_ns=t_ns, accel=accel, gyro=gyro))
    return path, np.linalg.inv(s_gyro)


@pytest.mark.parametrize(
    ("option", "value"), [("--turntable-rate", "15"), ("--turntable-angle", "90")]
)
def test_turntable_modes_recover_the_gyro(
    cli_runner, turntable_log, tmp_path: Path, option: str, value: str
) -> None:  # type: ignore[no-untyped-def]
    path, m_true = turntable_log
    out = tmp_path / "c.yaml"
    result = cli_runner.invoke(cli, ["align", str(path), "-o", str(out), option, value])
    assert result.exit_code == 0, result.stderr
    gyro = read_calibration(out).units["imu0"].gyroscope
    assert gyro is not None
    assert gyro.extra["mode"] == option.removeprefix("--")
    scale_error = np.linalg.norm(gyro.matrix, axis=0) / np.linalg.norm(m_true, axis=0) - 1
    assert np.max(np.abs(scale_error)) < 0.3e-2
    np.testing.assert_allclose(gyro.matrix, m_true, atol=3e-3)
