"""A_mn: Wahba on gravity directions and rates, covariance against Monte Carlo."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from imucal.calibration.alignment import align_units, wahba, wahba_covariance_from_inputs
from imucal.errors import CalibrationError
from imucal.simulate.multipos import fibonacci_sphere


def _perturb(d: np.ndarray, sigma: float, rng: np.random.Generator) -> np.ndarray:
    noisy = d + rng.normal(scale=sigma, size=d.shape)
    return noisy / np.linalg.norm(noisy, axis=1, keepdims=True)


def test_noise_free_is_exact_and_euler_is_zyx() -> None:
    truth = Rotation.from_euler("ZYX", [40.0, -20.0, 75.0], degrees=True)
    d_n = fibonacci_sphere(12)
    fit = align_units(truth.apply(d_n), d_n)
    np.testing.assert_allclose(fit.matrix, truth.as_matrix(), atol=1e-12)
    np.testing.assert_allclose(fit.euler_zyx_deg, [40.0, -20.0, 75.0], atol=1e-9)
    assert fit.residual_deg < 1e-9


def test_covariance_matches_monte_carlo() -> None:
    rng = np.random.default_rng(1)
    truth = Rotation.from_rotvec([0.3, -0.2, 1.0])
    d_n = fibonacci_sphere(24)
    sigma = 1e-3  # rad per component
    errors, sigmas = [], []
    for _ in range(300):
        est = wahba(
            _perturb(truth.apply(d_n), sigma, rng), _perturb(d_n, sigma, rng), unit_vectors=True
        )
        errors.append((Rotation.from_matrix(est.matrix) * truth.inv()).as_rotvec())
        sigmas.append(np.sqrt(np.diag(est.covariance_rad2)))
    scatter = np.std(errors, axis=0)
    np.testing.assert_allclose(np.mean(sigmas, axis=0) / scatter, 1.0, atol=0.15)
    # The design note's rule of thumb: sqrt(σ1² + σ2²) · sqrt(3 / (2N)) per axis.
    assert np.mean(scatter) == pytest.approx(np.sqrt(2) * sigma * np.sqrt(3 / 48), rel=0.2)


def test_calibration_covariance_matches_monte_carlo() -> None:
    # Directions scaled by an uncertain per-axis gain, common to all poses.
    rng = np.random.default_rng(2)
    truth = Rotation.from_rotvec([0.1, 0.5, -0.4])
    d_n = fibonacci_sphere(24)
    d_m = truth.apply(d_n)
    gain_sigma = 1e-3

    def scaled(d: np.ndarray, k: np.ndarray) -> np.ndarray:
        v = d * k
        return v / np.linalg.norm(v, axis=1, keepdims=True)

    def jac(d: np.ndarray) -> np.ndarray:
        out = np.empty((d.shape[0], 3, 3))
        for j in range(3):
            k = np.ones(3)
            k[j] += 1e-6
            out[:, :, j] = (scaled(d, k) - d) / 1e-6
        return out

    cov_k = np.eye(3) * gain_sigma**2
    predicted = wahba_covariance_from_inputs(d_m, d_n, jac(d_m), cov_k, jac(d_n), cov_k)
    errors = []
    for _ in range(300):
        a = scaled(d_m, 1 + rng.normal(scale=gain_sigma, size=3))
        b = scaled(d_n, 1 + rng.normal(scale=gain_sigma, size=3))
        est = wahba(a, b, unit_vectors=True)
        errors.append((Rotation.from_matrix(est.matrix) * truth.inv()).as_rotvec())
    np.testing.assert_allclose(np.sqrt(np.diag(predicted)), np.std(errors, axis=0), rtol=0.2)


def test_rates_refine_and_disagreement_is_reported() -> None:
    rng = np.random.default_rng(3)
    truth = Rotation.from_rotvec([0.2, 0.1, -0.3])
    d_n = fibonacci_sphere(12)
    d_m = _perturb(truth.apply(d_n), 2e-3, rng)
    w_n = rng.normal(size=(2000, 3))
    w_m = truth.apply(w_n) + rng.normal(scale=1e-3, size=w_n.shape)
    fit = align_units(d_m, d_n, rates_m=w_m, rates_n=w_n)
    assert fit.rates is not None and fit.difference_deg is not None
    assert np.all(fit.sigma_deg < fit.gravity.sigma_deg)
    err = (Rotation.from_matrix(fit.matrix) * truth.inv()).magnitude()
    err_g = (Rotation.from_matrix(fit.gravity.matrix) * truth.inv()).magnitude()
    assert err < err_g
    assert not fit.notes
    # Rates of a unit mounted 1° differently: the two estimates disagree, and it says so.
    off = Rotation.from_rotvec([0.0, np.radians(1.0), 0.0]) * truth
    bad = align_units(d_m, d_n, rates_m=off.apply(w_n), rates_n=w_n)
    assert bad.notes and "differ by 0.9" in bad.notes[0]  # 1° less gravity noise


def test_parallel_directions_are_refused() -> None:
    d = np.tile([0.0, 0.0, 1.0], (12, 1)) + 1e-4 * np.random.default_rng(0).normal(size=(12, 3))
    with pytest.raises(CalibrationError, match="parallel"):
        align_units(d, d, names=("imu0", "imu1"))
    with pytest.raises(CalibrationError, match="at least 3 common poses"):
        align_units(d[:2], d[:2])


def test_scipy_sensitivity_equals_the_explicit_information() -> None:
    rng = np.random.default_rng(9)
    d_n = fibonacci_sphere(20)
    d_m = _perturb(Rotation.from_rotvec([1.0, -0.5, 0.2]).apply(d_n), 1e-3, rng)
    via_scipy = wahba(d_m, d_n, unit_vectors=True).covariance_rad2
    explicit = wahba(d_m, d_n, unit_vectors=False).covariance_rad2  # same formula, 3 dof
    expected = explicit * (3 * 20 - 3) / (2 * 20 - 3)
    # scipy linearises about the measured rather than the rotated vectors: equal to O(σ).
    np.testing.assert_allclose(via_scipy, expected, rtol=0, atol=2e-3 * np.max(np.diag(expected)))
