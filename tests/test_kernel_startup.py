"""What ``imucal estimate`` loads before its loop stays light (#12.2): no scipy.spatial,
scipy.stats or pandas; the closed-form Euler matrix that replaced scipy's when reading a
calibration file agrees with scipy."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from imucal.calibration.files import euler_zyx_matrix

SCRIPT = """
import sys
import commands.estimate
import imucal.estimation.evaluation, imucal.estimation.inputs, imucal.estimation.run
import imucal.estimation.kernel
print(" ".join(m for m in ("scipy.spatial", "scipy.stats", "pandas") if m in sys.modules))
"""


def test_the_estimate_command_does_not_import_heavy_modules() -> None:
    root = Path(__file__).resolve().parent.parent
    result = subprocess.run(
        [sys.executable, "-c", SCRIPT], capture_output=True, text=True, cwd=root, check=True
    )
    assert result.stdout.strip() == "", result.stdout + result.stderr


def test_euler_zyx_matrix_is_scipys_intrinsic_zyx() -> None:
    rng = np.random.default_rng(3)
    angles = np.column_stack(
        [rng.uniform(-180, 180, 50), rng.uniform(-89, 89, 50), rng.uniform(-180, 180, 50)]
    )
    for euler in (*angles, np.array([90.0, 0.0, 0.0]), np.zeros(3)):
        want = Rotation.from_euler("ZYX", euler, degrees=True).as_matrix()
        np.testing.assert_allclose(euler_zyx_matrix(euler), want, atol=1e-14)
    # and a wrong order would fail: XYZ differs from ZYX for the general angles
    euler = angles[0]
    other = Rotation.from_euler("XYZ", euler[::-1], degrees=True).as_matrix()
    assert not np.allclose(euler_zyx_matrix(euler), other, atol=1e-6)


SMALL_RUN = """
import sys
from pathlib import Path
from imucal.estimation.run import FilterSettings, UnitInput, noise_from_error_model, run_filter
from imucal.kinematics.mechanism import parse_mechanism
from imucal.simulate.pendulum import PendulumConfig, simulate_pendulum
run = simulate_pendulum(PendulumConfig(duration_s=4.0, rest_s=2.5, seed=0))
accel = noise_from_error_model(run.config.accel_model)
gyro = noise_from_error_model(run.config.gyro_model)
inputs = {
    u: UnitInput(accel_m_s2=log.accel, gyro_rad_s=log.gyro, accel_noise=accel, gyro_noise=gyro)
    for u, log in run.logs.items()
}
mech = parse_mechanism(run.mechanism, base_dir=Path("/nonexistent"))
run_filter(mech, inputs, run.logs["imu0"].t_ns, FilterSettings())
before = "imucal.estimation.kernel_large" in sys.modules
from imucal.estimation import kernel
kernel.steps_function(kernel.LARGE_MIN_STATES, kernel.LARGE_MIN_ROWS)
print(before, "imucal.estimation.kernel_large" in sys.modules)
"""


def test_a_small_mechanism_does_not_load_the_large_loop() -> None:
    """The pendulum runs the small loop: the large mechanisms' module (and so its
    compile, issue #12.1's first run) stays out; a large model's loop imports it."""
    root = Path(__file__).resolve().parent.parent
    result = subprocess.run(
        [sys.executable, "-c", SMALL_RUN],
        capture_output=True,
        text=True,
        cwd=root,
        check=True,
    )
    assert result.stdout.split() == ["False", "True"], result.stdout + result.stderr
