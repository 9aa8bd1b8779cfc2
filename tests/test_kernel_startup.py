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
