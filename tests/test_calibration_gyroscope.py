"""Gyro calibration: RK4 increments, tree product, fits from moves and turntables."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from imucal.calibration.gyroscope import (
    TurntableSegment,
    fit_gyro_moves,
    fit_gyro_turntable,
    quat_multiply,
    rk4_increments,
    tree_product,
)
from imucal.calibration.static import StaticInterval
from imucal.errors import CalibrationError


def _wxyz(r: Rotation) -> np.ndarray:
    return np.roll(r.as_quat(), 1, axis=-1)


def test_rk4_constant_rate_is_the_exponential() -> None:
    rng = np.random.default_rng(0)
    w = rng.normal(size=(50, 3))
    rates = np.repeat(w[:, None, :], 2, axis=1)  # (50, 2, 3): one step each
    dt = np.full((50, 1), 0.01)
    q = rk4_increments(rates, dt)[:, 0]
    expected = _wxyz(Rotation.from_rotvec(w * 0.01))
    np.testing.assert_allclose(np.abs(np.sum(q * expected, axis=1)), 1.0, atol=1e-13)


def test_rk4_with_linear_rates_converges_at_second_order() -> None:
    # Rate turning about a changing axis; reference: many tiny steps.
    def rates(t: np.ndarray) -> np.ndarray:
        return np.column_stack([np.sin(3 * t), np.cos(2 * t), 0.5 + t])

    def total(n: int) -> np.ndarray:
        t = np.linspace(0, 1, n + 1)
        return tree_product(rk4_increments(rates(t), np.diff(t)))

    ref = total(20000)
    err = [
        (
            Rotation.from_quat(np.roll(total(n), -1)).inv() * Rotation.from_quat(np.roll(ref, -1))
        ).magnitude()
        for n in (50, 100)
    ]
    # Linear interpolation of ω within a step limits the order to 2 (sampled rates).
    assert 3.5 < err[0] / err[1] < 4.5
    assert err[1] < 1e-4  # 100 Hz, ~1.5 rad/s for 1 s


@settings(max_examples=30, deadline=None)
@given(st.integers(1, 40), st.integers(0, 2**31))
def test_tree_product_is_the_ordered_product(n: int, seed: int) -> None:
    q = _wxyz(Rotation.random(n, random_state=seed))
    seq = q[0]
    for k in range(1, n):
        seq = quat_multiply(seq, q[k])
    tree = tree_product(q[None, :, :])[0]
    assert abs(np.dot(seq, tree)) == pytest.approx(1.0, abs=1e-12)


def _moves_log(
    axes: list[np.ndarray],
    angles_deg: list[float],
    m_true: np.ndarray,
    bias: np.ndarray,
    noise: float = 0.0,
    seed: int = 0,
):  # type: ignore[no-untyped-def]
    """Rest, then moves about the given body axes with minimum-jerk profiles."""
    rng = np.random.default_rng(seed)
    rate_hz, rest_n, move_n, pose_n = 100.0, 1000, 200, 300
    rates = [np.zeros((rest_n, 3))]
    poses = [(0, rest_n)]
    start = rest_n
    up = [np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])]
    orientation = Rotation.identity()
    for axis, angle in zip(axes, angles_deg, strict=True):
        tau = (np.arange(move_n) + 1.0) / (move_n + 1.0)
        ds = 30 * tau**2 * (1 - tau) ** 2 / ((move_n + 1) / rate_hz)
        phi = np.radians(angle) * axis / np.linalg.norm(axis)
        rates.append(ds[:, None] * phi)
        rates.append(np.zeros((pose_n, 3)))
        start += move_n
        poses.append((start, start + pose_n))
        start += pose_n
        orientation = orientation * Rotation.from_rotvec(phi)
        up.append(orientation.inv().apply(up[0]))
    true = np.vstack(rates)
    raw = true @ np.linalg.inv(m_true).T + bias + rng.normal(scale=noise, size=true.shape)
    t_ns = (np.arange(true.shape[0]) * 1e7).astype(np.int64)
    intervals = [StaticInterval(a, b, int(t_ns[a]), int(t_ns[b - 1])) for a, b in poses]
    return t_ns, raw, intervals, np.array(up)


def test_moves_fit_recovers_scale_and_misalignment() -> None:
    rng = np.random.default_rng(3)
    axes = [rng.normal(size=3) for _ in range(14)]
    angles = list(rng.uniform(60, 150, size=14) * rng.choice([-1, 1], size=14))
    m_true = np.eye(3) + 0.02 * rng.normal(size=(3, 3))
    bias = np.array([0.01, -0.02, 0.005])
    t_ns, raw, poses, up = _moves_log(axes, angles, m_true, bias)
    fit = fit_gyro_moves(t_ns, raw, slice(0, 1000), poses, up)
    np.testing.assert_allclose(fit.correction.bias, bias, atol=1e-12)
    np.testing.assert_allclose(fit.correction.matrix, m_true, atol=2e-5)
    assert np.max(fit.move_residual_deg) < 1e-3
    assert np.mean(fit.move_residual_before_deg) > 0.5
    # In counts (gain 50 per rad/s): the start comes from the data, the fit is the same.
    counts = fit_gyro_moves(t_ns, raw * 50.0 + 2048.0, slice(0, 1000), poses, up, raw_unit="counts")
    np.testing.assert_allclose(counts.correction.matrix * 50.0, m_true, atol=2e-5)


def test_axis_not_rotated_is_refused() -> None:
    x, y = np.array([1.0, 0, 0]), np.array([0, 1.0, 0])
    axes = [x, y, -x, y, x, -y, x, y, -x, -y, x, y]
    angles = [90.0, 60.0, 120.0, -45.0, 70.0, 80.0, -90.0, 100.0, 50.0, 60.0, 80.0, -70.0]
    t_ns, raw, poses, up = _moves_log(axes, angles, np.eye(3), np.zeros(3), noise=1e-4)
    with pytest.raises(CalibrationError, match=r"axis z \(0°\) was not rotated enough"):
        fit_gyro_moves(t_ns, raw, slice(0, 1000), poses, up)


@pytest.mark.parametrize("mode", ["rate", "angle"])
def test_turntable(mode: str) -> None:
    rng = np.random.default_rng(5)
    s_true = np.eye(3) + 0.01 * rng.normal(size=(3, 3))
    bias = np.array([0.02, -0.01, 0.03])
    rate = np.radians(30.0)
    chunks = [np.zeros((500, 3))]
    segments = []
    start = 500
    for axis in range(3):
        for sign in (1.0, -1.0):
            w = np.zeros((600, 3))
            if mode == "rate":
                w[:, axis] = sign * rate
                segments.append(TurntableSegment(start, start + 600))
            else:
                tau = (np.arange(600) + 1.0) / 601.0
                w[:, axis] = sign * np.radians(90.0) * 30 * tau**2 * (1 - tau) ** 2 / 6.01
                segments.append(TurntableSegment(start - 1, start + 601))
            chunks += [w, np.zeros((200, 3))]
            start += 800
    true = np.vstack(chunks)
    raw = true @ s_true.T + bias + rng.normal(scale=1e-4, size=true.shape)
    t_ns = (np.arange(true.shape[0]) * 1e7).astype(np.int64)
    fit = fit_gyro_turntable(
        t_ns,
        raw,
        slice(0, 500),
        segments,
        rate_rad_s=rate if mode == "rate" else None,
        angle_rad=np.radians(90.0) if mode == "angle" else None,
    )
    np.testing.assert_allclose(fit.correction.matrix, np.linalg.inv(s_true), atol=2e-4)
    assert fit.mode == f"turntable-{mode}"
    with pytest.raises(CalibrationError, match="axis z"):
        fit_gyro_turntable(t_ns, raw, slice(0, 500), segments[:4], rate_rad_s=rate)
