"""Validation of the whole calibration against the multi-position simulator's truth.

24 poses, ADXL335-class accelerometer noise and LY510-class gyro noise (white noise, no
bias drift), scale-only and full (non-orthogonal, misaligned) sensor errors, in SI units
and as 12-bit ADC counts with an offset. Tolerances are the issue's: accelerometer bias
1 mg, scale 0.05 %, non-orthogonality 0.02°, A_mn 0.03° per axis, gyro scale 0.3 %.
For counts the bias is compared in physical units (M @ Δb), i.e. relative to the noise.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from imucal.calibration.accelerometer import non_orthogonality_deg
from imucal.calibration.procedure import AlignResult, AlignSettings, calibrate
from imucal.simulate.multipos import MultiposConfig, MultiposRun, simulate_multipos

MG = 9.80665e-3
CASES = [
    pytest.param((None, True), id="si-full"),
    pytest.param((None, False), id="si-scale-only"),
    pytest.param((12, True), id="counts-full"),
    pytest.param((12, False), id="counts-scale-only"),
]


@pytest.fixture(scope="module", params=CASES)
def calibrated(request: pytest.FixtureRequest) -> tuple[MultiposRun, AlignResult]:
    bits, full = request.param
    run = simulate_multipos(
        MultiposConfig(poses=24, units=("imu0", "imu1"), adc_bits=bits, full_errors=full, seed=11)
    )
    result = calibrate(run.logs, {"rod": ["imu0", "imu1"]}, AlignSettings())
    return run, result


def test_static_intervals_match_the_simulated_poses(calibrated) -> None:  # type: ignore[no-untyped-def]
    run, result = calibrated
    body = result.bodies[0]
    assert len(body.intervals) == 24
    for found, pose in zip(body.intervals, run.poses, strict=True):
        # Each detected interval lies (nearly) inside the true rest and covers most of it.
        edge = 300_000_000  # 0.3 s: minimum-jerk moves start and end very gently
        assert found.start_ns >= pose.start_ns - edge and found.end_ns <= pose.end_ns + edge
        assert found.duration_s > 0.6 * (pose.end_ns - pose.start_ns) * 1e-9
    assert not result.warnings


def test_accelerometer_accuracy(calibrated) -> None:  # type: ignore[no-untyped-def]
    run, result = calibrated
    for unit in ("imu0", "imu1"):
        truth = run.truth.units[unit].accelerometer
        fit = result.units[unit].accel
        bias_error = truth.matrix @ (fit.correction.bias - truth.bias)  # m/s², physical
        assert np.max(np.abs(bias_error)) < 1.0 * MG
        scale_error = np.diag(fit.correction.matrix) / np.diag(truth.matrix) - 1.0
        assert np.max(np.abs(scale_error)) < 0.05e-2
        no_error = fit.non_orthogonality_deg - non_orthogonality_deg(truth.matrix)
        assert np.max(np.abs(no_error)) < 0.02
        # Same canonical form: the whole matrix agrees, relative to its size.
        assert np.max(np.abs(fit.correction.matrix - truth.matrix)) < 5e-4 * truth.matrix[0, 0]
        # The 1σ are honest within a factor of a few (errors mostly below 4σ).
        assert np.all(np.abs(scale_error) < 5 * fit.scale_sigma / fit.scale + 1e-5)
        assert fit.residual_rms_m_s2 < 0.3 * MG


def test_gyroscope_accuracy(calibrated) -> None:  # type: ignore[no-untyped-def]
    run, result = calibrated
    for unit in ("imu0", "imu1"):
        truth = run.truth.units[unit].gyroscope
        gyro = result.units[unit].gyro
        assert gyro is not None
        m = gyro.correction.matrix
        scale_error = np.linalg.norm(m, axis=0) / np.linalg.norm(truth.matrix, axis=0) - 1.0
        assert np.max(np.abs(scale_error)) < 0.3e-2
        assert np.max(np.abs(m - truth.matrix)) < 2e-3 * np.abs(truth.matrix).max()
        # Bias from the initial rest (10 s by default): within 4σ of white noise of
        # density 0.017 °/s/√Hz averaged over 10 s.
        bias_error = truth.matrix @ (gyro.correction.bias - truth.bias)
        assert np.max(np.abs(bias_error)) < 4 * np.radians(0.017) / np.sqrt(10.0)
        assert np.sqrt(np.mean(gyro.move_residual_deg**2)) < 0.1
        assert np.all(gyro.move_residual_before_deg.mean() > 5 * gyro.move_residual_deg.mean())


def test_alignment_accuracy(calibrated) -> None:  # type: ignore[no-untyped-def]
    run, result = calibrated
    fit = result.bodies[0].alignments["imu1"]
    truth = run.truth.alignments[0].matrix
    error_deg = Rotation.from_matrix(fit.matrix @ truth.T).as_rotvec(degrees=True)
    assert np.max(np.abs(error_deg)) < 0.03
    # Both partial estimates agree with the truth, and the 1σ are in the right range.
    for part in (fit.gravity, fit.rates):
        assert part is not None
        err = Rotation.from_matrix(part.matrix @ truth.T).as_rotvec(degrees=True)
        assert np.max(np.abs(err)) < 0.03
    assert np.all(fit.sigma_deg > 0.0005) and np.all(fit.sigma_deg < 0.03)
    euler = Rotation.from_matrix(truth).as_euler("ZYX", degrees=True)
    assert np.max(np.abs(fit.euler_zyx_deg - euler)) < 0.1
    assert fit.residual_deg < 0.05


def test_coarse_adc_without_dither_still_finds_every_pose() -> None:
    # 8 bits over ±3 g: one count is 23 mg, far above the 1.5 mg noise, so the rest is
    # nearly constant; the detector's reference is floored at the quantisation step.
    run = simulate_multipos(MultiposConfig(poses=24, adc_bits=8, seed=2))
    result = calibrate(run.logs, {"rod": ["imu0", "imu1"]}, AlignSettings())
    assert len(result.bodies[0].intervals) == 24
    lsb = 6.0 * 9.80665 / 2**8
    for unit in ("imu0", "imu1"):
        truth = run.truth.units[unit].accelerometer
        fit = result.units[unit].accel
        assert np.max(np.abs(truth.matrix @ (fit.correction.bias - truth.bias))) < 0.25 * lsb
        scale_error = np.diag(fit.correction.matrix) / np.diag(truth.matrix) - 1.0
        assert np.max(np.abs(scale_error)) < 1e-2
