"""Bad input and divergence: clear errors, partial results, determinism."""

from __future__ import annotations

import itertools
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from imucal.errors import EstimationError
from imucal.estimation.run import (
    FilterDivergedError,
    FilterSettings,
    UnitInput,
    noise_from_error_model,
    run_filter,
)
from imucal.kinematics.mechanism import Mechanism, parse_mechanism
from imucal.simulate.pendulum import PendulumConfig, PendulumRun, simulate_pendulum


@pytest.fixture(scope="module")
def short_run() -> PendulumRun:
    return simulate_pendulum(PendulumConfig(duration_s=25.0, rest_s=5.0, seed=3))


def inputs_of(
    run: PendulumRun, count: int | None = None
) -> tuple[Mechanism, dict[str, UnitInput], np.ndarray]:
    mech = parse_mechanism(run.mechanism, base_dir=Path("/nonexistent"))
    accel = noise_from_error_model(run.config.accel_model)
    gyro = noise_from_error_model(run.config.gyro_model)
    cut = slice(0, count)
    inputs = {
        u: UnitInput(
            accel_m_s2=log.accel[cut].copy(),
            gyro_rad_s=None if log.gyro is None else log.gyro[cut],
            accel_noise=accel,
            gyro_noise=gyro,
        )
        for u, log in run.logs.items()
    }
    return mech, inputs, run.logs["imu0"].t_ns[cut]


def test_deterministic(short_run: PendulumRun) -> None:
    mech, inputs, t_ns = inputs_of(short_run, 800)
    a = run_filter(mech, inputs, t_ns, FilterSettings())
    b = run_filter(mech, inputs, t_ns, FilterSettings())
    for unit in a.positions_m:
        np.testing.assert_array_equal(a.positions_m[unit], b.positions_m[unit])
    np.testing.assert_array_equal(a.nis, b.nis)


def test_progress_is_reported(short_run: PendulumRun) -> None:
    mech, inputs, t_ns = inputs_of(short_run, 600)
    seen: list[float] = []
    run_filter(mech, inputs, t_ns, FilterSettings(), progress=seen.append)
    assert seen[0] == 0.0 and seen[-1] == 1.0
    assert all(b >= a for a, b in itertools.pairwise(seen))


def test_divergence_names_time_and_constraint_and_keeps_partial(short_run: PendulumRun) -> None:
    """A unit that comes loose (its accelerometer reads 3 m/s² too much) is detected."""
    mech, inputs, t_ns = inputs_of(short_run)
    bad = inputs["imu3"].accel_m_s2.copy()
    bad[1500:, 0] += 3.0
    inputs["imu3"] = replace(inputs["imu3"], accel_m_s2=bad)
    with pytest.raises(FilterDivergedError) as info:
        run_filter(
            mech, inputs, t_ns, FilterSettings(divergence_window_s=0.5, divergence_nis_ratio=100.0)
        )
    err = info.value
    assert isinstance(err, EstimationError)
    assert 15.0 <= err.time_s < 25.0
    assert "diverged at t =" in str(err) and err.constraint in str(err)
    assert "rod2" in err.constraint or "elbow" in err.constraint
    partial = err.partial
    assert 1500 <= partial.t_ns.size < t_ns.size
    assert partial.positions_m["imu0"].shape == (partial.t_ns.size, 3)
    assert any("stopped at t =" in note for note in partial.unobservable)


def test_healthy_run_does_not_trigger_the_divergence_check(short_run: PendulumRun) -> None:
    mech, inputs, t_ns = inputs_of(short_run)
    result = run_filter(
        mech, inputs, t_ns, FilterSettings(divergence_window_s=0.5, divergence_nis_ratio=100.0)
    )
    assert result.t_ns.size == t_ns.size


def test_missing_unit_and_wrong_shapes(short_run: PendulumRun) -> None:
    mech, inputs, t_ns = inputs_of(short_run)
    del inputs["imu2"]
    with pytest.raises(EstimationError, match="no input data for unit imu2"):
        run_filter(mech, inputs, t_ns, FilterSettings())
    mech, inputs, t_ns = inputs_of(short_run)
    inputs["imu1"] = replace(inputs["imu1"], accel_m_s2=inputs["imu1"].accel_m_s2[:-1])
    with pytest.raises(EstimationError, match=r"unit imu1: accelerometer data has shape"):
        run_filter(mech, inputs, t_ns, FilterSettings())


def test_body_without_gyroscope(short_run: PendulumRun) -> None:
    mech, inputs, t_ns = inputs_of(short_run)
    for unit in ("imu2", "imu3"):
        inputs[unit] = replace(inputs[unit], gyro_rad_s=None, gyro_noise=None)
    with pytest.raises(EstimationError, match="body rod2 has no unit with a gyroscope"):
        run_filter(mech, inputs, t_ns, FilterSettings())


def test_accelerometer_only_unit_is_allowed(short_run: PendulumRun) -> None:
    mech, inputs, t_ns = inputs_of(short_run, 700)
    inputs["imu3"] = replace(inputs["imu3"], gyro_rad_s=None, gyro_noise=None)
    result = run_filter(mech, inputs, t_ns, FilterSettings())
    assert result.positions_m["imu3"].shape == (700, 3)


def test_motion_during_the_rest_is_refused(short_run: PendulumRun) -> None:
    mech, inputs, t_ns = inputs_of(short_run)
    with pytest.raises(EstimationError, match="moves during the initial rest"):
        run_filter(mech, inputs, t_ns, FilterSettings(initial_rest_s=12.0))


def test_rest_against_initial_orientation(short_run: PendulumRun) -> None:
    data = dict(short_run.mechanism)
    bodies = {name: dict(body) for name, body in data["bodies"].items()}
    # claim rod1 starts rotated by 30° about z: the rest's gravity disagrees
    half = np.radians(15.0)
    bodies["rod1"]["initial_orientation"] = [float(np.cos(half)), 0.0, 0.0, float(np.sin(half))]
    data["bodies"] = bodies
    mech = parse_mechanism(data, base_dir=Path("/nonexistent"))
    _, inputs, t_ns = inputs_of(short_run)
    with pytest.raises(EstimationError, match=r"body rod1: the initial rest's gravity direction"):
        run_filter(mech, inputs, t_ns, FilterSettings())


def test_small_mounting_tilt_is_absorbed_and_noted(short_run: PendulumRun) -> None:
    data = dict(short_run.mechanism)
    bodies = {name: dict(body) for name, body in data["bodies"].items()}
    half = np.radians(2.0) / 2  # 2° is far more than the 0.5° prior: re-centred, noted
    bodies["rod2"]["initial_orientation"] = [float(np.cos(half)), float(np.sin(half)), 0.0, 0.0]
    data["bodies"] = bodies
    mech = parse_mechanism(data, base_dir=Path("/nonexistent"))
    _, inputs, t_ns = inputs_of(short_run, 400)
    result = run_filter(mech, inputs, t_ns, FilterSettings())
    assert any(
        "rod2" in n and "aligned with the measured gravity" in n for n in result.unobservable
    )
    q = result.orientations["rod2"][0]
    # attitude back to the truth (identity) within the bias-tilt ambiguity
    assert 2 * np.degrees(np.arccos(min(1.0, abs(q[0])))) < 0.5
