"""Signal preparation of ``imucal identify`` and the sketch reader, on known inputs."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from imucal.errors import MechanismError
from imucal.identify.joint import _cross, levenberg_marquardt, perpendicular_basis
from imucal.identify.signals import (
    clean_unit,
    derivative,
    motion_stretch,
    rest_mask,
    saturated,
    spikes,
)
from imucal.kinematics.mechanism import load_mechanism, load_sketch, missing_geometry

RATE = 100.0


def _swing(n: int = 2000, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    t = np.arange(n) / RATE
    gyro = np.column_stack([np.zeros(n), np.zeros(n), 2.0 * np.sin(2 * np.pi * 0.7 * t)])
    accel = np.column_stack([np.zeros(n), np.full(n, 9.81), np.zeros(n)])
    accel[:, 0] = 3.0 * np.cos(2 * np.pi * 0.7 * t)
    return gyro + rng.normal(0, 0.003, (n, 3)), accel + rng.normal(0, 0.02, (n, 3))


def test_spikes_found_on_a_fast_smooth_signal_and_nowhere_else() -> None:
    gyro, accel = _swing()
    assert not spikes(gyro).any() and not spikes(accel).any()
    accel[[300, 900, 1500], 1] += 25.0
    found = set(np.flatnonzero(spikes(accel)).tolist())
    assert {300, 900, 1500} <= found  # and at most their neighbours (half the jump)
    assert found <= {k + d for k in (300, 900, 1500) for d in (-1, 0, 1)}


def test_saturation_runs_at_the_extreme() -> None:
    _, accel = _swing()
    assert not saturated(accel).any()
    clipped = accel.copy()
    clipped[:, 0] = np.clip(clipped[:, 0], -2.5, 2.5)
    sat = saturated(clipped)
    assert sat.any()
    np.testing.assert_array_equal(sat, np.abs(clipped[:, 0]) == 2.5)


def test_clean_unit_removes_the_rest_bias_and_bridges_spikes() -> None:
    gyro, accel = _swing(3000)
    gyro[:500] = np.random.default_rng(1).normal(0, 0.003, (500, 3))  # a 5 s rest
    accel[:500] = [0.0, 9.81, 0.0]
    gyro += [0.01, -0.02, 0.005]
    gyro[1200, 2] += 8.0
    cleaned = clean_unit(gyro, accel, RATE, 5, 9.81)
    np.testing.assert_allclose(cleaned.gyro_bias_rad_s, [0.01, -0.02, 0.005], atol=1e-3)
    assert cleaned.bad[1195:1206].all() and cleaned.n_spikes >= 1
    assert cleaned.gyro_rad_s is not None and abs(cleaned.gyro_rad_s[1200, 2]) < 2.5


def test_rests_and_motion_stretch() -> None:
    gyro, accel = _swing(3000)
    gyro[:400] = 0.0
    accel[:400] = [0.0, 9.81, 0.0]
    gyro[2600:] = 0.0
    rest = rest_mask(gyro, accel, RATE, 9.81)
    assert rest[:350].all() and not rest[1000:1100].any()
    start, stop = motion_stretch([gyro], RATE)
    assert 330 <= start <= 400 and 2600 <= stop <= 2660


def test_derivative_of_a_cubic_is_exact_and_unshrunk() -> None:
    t = np.arange(200) / RATE
    x = np.column_stack([t**3, np.sin(2 * np.pi * 1.3 * t), t])
    same, dx = derivative(x, RATE, 11)
    np.testing.assert_array_equal(same, x)
    np.testing.assert_allclose(dx[20:-20, 0], 3 * t[20:-20] ** 2, atol=1e-9)
    truth = 2 * np.pi * 1.3 * np.cos(2 * np.pi * 1.3 * t)
    assert np.max(np.abs(dx[20:-20, 1] - truth[20:-20])) < 0.01 * np.max(np.abs(truth))


def test_helpers() -> None:
    a, b = np.random.default_rng(2).normal(size=(2, 50, 3))
    np.testing.assert_allclose(_cross(a, b), np.cross(a, b))
    e1, e2 = perpendicular_basis(np.array([0.2, -0.5, 3.0]))
    j = np.array([0.2, -0.5, 3.0]) / np.linalg.norm([0.2, -0.5, 3.0])
    np.testing.assert_allclose(np.linalg.det(np.column_stack([j, e1, e2])), 1.0)
    # robust LM: a line through outliers
    t = np.linspace(0, 1, 200)
    y = 2.0 * t + 1.0
    y[::25] += 50.0

    def fun(p: np.ndarray) -> np.ndarray:
        return (p[0] * t + p[1] - y) / 0.01

    def jac(p: np.ndarray) -> np.ndarray:
        return np.column_stack([t, np.ones_like(t)]) / 0.01

    x, info = levenberg_marquardt(fun, jac, np.zeros(2))
    np.testing.assert_allclose(x, [2.0, 1.0], atol=0.01)  # least squares: +2 m offset
    assert info.shape == (2, 2)


SKETCH = """schema: imucal.mechanism/1
gravity: [0, -9.81, 0]
bodies:
  rod1: {units: [imu0, imu1], offsets: {imu1: [0, -0.5, 0]}}
joints:
  base:
    type: revolute
    parent: ground
    child: rod1
    vectors: {imu0: [0, 0.15, 0]}
logs: {imu0: a.csv, imu1: b.csv}
"""


def test_sketch_reader(tmp_path: Path) -> None:
    path = tmp_path / "sketch.yaml"
    path.write_text(SKETCH)
    sketch = load_sketch(path)
    assert sketch.joints["base"].axis is None
    assert missing_geometry(sketch) == ["joints.base.axis", "joints.base.vectors.imu1"]
    with pytest.raises(MechanismError, match="axis"):
        load_mechanism(path)
    path.write_text(SKETCH.replace("    vectors: {imu0: [0, 0.15, 0]}\n", ""))
    assert "joints.base.vectors.imu0" in missing_geometry(load_sketch(path))
    path.write_text(SKETCH.replace("vectors: {imu0:", "vectors: {imu7:"))
    with pytest.raises(MechanismError, match="imu7"):
        load_sketch(path)
