"""Accelerometer fit against closed-form truth, ADC counts, 1σ and normal gravity."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from imucal.calibration.accelerometer import (
    accel_matrix,
    fit_accelerometer,
    non_orthogonality_deg,
    normal_gravity,
)
from imucal.errors import CalibrationError
from imucal.simulate.multipos import fibonacci_sphere

G = 9.80665


def _raw_means(m_true: np.ndarray, bias: np.ndarray, up: np.ndarray, g: float) -> np.ndarray:
    return (g * up) @ np.linalg.inv(m_true).T + bias


@settings(max_examples=25, deadline=None)
@given(
    st.lists(st.floats(-0.5, 0.5), min_size=3, max_size=3),
    st.lists(st.floats(0.9, 1.1), min_size=3, max_size=3),
    st.lists(st.floats(-0.02, 0.02), min_size=3, max_size=3),
    st.integers(12, 30),
)
def test_noise_free_fit_is_exact(bias, scale, mis, poses) -> None:  # type: ignore[no-untyped-def]
    m_true = accel_matrix(np.array(scale), np.array(mis))
    up = fibonacci_sphere(poses)
    fit = fit_accelerometer(_raw_means(m_true, np.array(bias), up, G), gravity_m_s2=G)
    np.testing.assert_allclose(fit.correction.bias, bias, atol=1e-8)
    np.testing.assert_allclose(fit.correction.matrix, m_true, atol=1e-9)
    np.testing.assert_allclose(fit.directions, up, atol=1e-9)
    assert fit.residual_rms_m_s2 < 1e-9


def test_adc_counts_start_from_the_data() -> None:
    # 10-bit ratiometric ADC: 1 g is about 171 counts, zero at 512 + offset.
    k = G / np.array([171.0, 168.0, 175.0])
    m_true = accel_matrix(k, np.array([0.004, -0.003, 0.006]))
    bias = np.array([519.3, 505.1, 530.7])
    up = fibonacci_sphere(18)
    fit = fit_accelerometer(_raw_means(m_true, bias, up, G), gravity_m_s2=G, raw_unit="counts")
    np.testing.assert_allclose(fit.correction.bias, bias, atol=1e-6)
    np.testing.assert_allclose(fit.correction.matrix, m_true, rtol=1e-8, atol=1e-12)
    assert fit.correction.raw_unit == "counts"
    # "before" is the data-driven start, which is already close (within a few %).
    assert np.max(np.abs(fit.pose_residual_before_m_s2)) < 0.1 * G


def test_sigma_matches_monte_carlo_scatter() -> None:
    rng = np.random.default_rng(0)
    m_true = accel_matrix(np.array([1.01, 0.99, 1.02]), np.array([0.003, -0.002, 0.004]))
    bias = np.array([0.1, -0.2, 0.3])
    up = fibonacci_sphere(24)
    clean = _raw_means(m_true, bias, up, G)
    noise = 2e-3  # m/s² per pose mean
    errors, sigmas = [], []
    for _ in range(150):
        fit = fit_accelerometer(clean + rng.normal(scale=noise, size=clean.shape), gravity_m_s2=G)
        errors.append(np.concatenate([fit.correction.bias - bias, fit.scale - [1.01, 0.99, 1.02]]))
        sigmas.append(np.concatenate([fit.bias_sigma, fit.scale_sigma]))
    scatter = np.std(errors, axis=0)
    mean_sigma = np.mean(sigmas, axis=0)
    np.testing.assert_allclose(mean_sigma / scatter, 1.0, atol=0.25)


def test_non_orthogonality_of_known_axes() -> None:
    angle = np.radians(0.3)
    axes = np.array([[1, 0, 0], [np.sin(angle), np.cos(angle), 0], [0, 0, 1]])  # rows of S
    m = np.linalg.inv(axes)
    np.testing.assert_allclose(non_orthogonality_deg(m), [0.3, 0.0, 0.0], atol=1e-9)


def test_too_few_poses() -> None:
    with pytest.raises(CalibrationError, match="at least 10 poses"):
        fit_accelerometer(fibonacci_sphere(8) * G, gravity_m_s2=G)


def test_normal_gravity_reference_values() -> None:
    # WGS 84 (NIMA TR8350.2 table 3.4): equator 9.7803253359, poles 9.8321849378 m/s².
    assert normal_gravity(0.0) == pytest.approx(9.7803253359, abs=1e-9)
    assert normal_gravity(90.0) == pytest.approx(9.8321849378, abs=1e-9)
    assert normal_gravity(-90.0) == pytest.approx(9.8321849378, abs=1e-9)
    # Free-air gradient about -3.086e-6 s^-2 near the surface.
    gradient = (normal_gravity(46.0, 100.0) - normal_gravity(46.0, 0.0)) / 100.0
    assert gradient == pytest.approx(-3.086e-6, rel=0.01)
    assert 9.80 < normal_gravity(46.05, 295.0) < 9.81  # Ljubljana
    with pytest.raises(CalibrationError):
        normal_gravity(91.0)
