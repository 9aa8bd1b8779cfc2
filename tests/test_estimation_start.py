"""The start from what the recording offers, against the simulator's truth.

A simulated pendulum that rests for 1 s: the detected window ends with the rest (the
drive starts gently). One that swings from its first sample (no rest, |f| off g by the
centripetal acceleration): no window, and the velocities taken from the joint constraints
at the first sample agree with the true ones within their σ; the joint angles converge.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np
import pytest
from test_estimation_filter_errors import inputs_of

from imucal.errors import EstimationError
from imucal.estimation.run import FilterSettings, detect_initial_window, run_filter
from imucal.simulate.pendulum import PendulumConfig, PendulumRun, simulate_pendulum


@lru_cache(maxsize=1)
def swinging() -> PendulumRun:
    return simulate_pendulum(
        PendulumConfig(
            duration_s=8.0, rest_s=0.0, drive=None, initial_rates_rad_s=(1.0, -0.5), seed=5
        )
    )


def test_window_ends_with_the_simulated_rest() -> None:
    run = simulate_pendulum(PendulumConfig(duration_s=3.0, rest_s=1.0, seed=5))
    mech, inputs, t_ns = inputs_of(run)
    window = detect_initial_window(
        list(inputs.values()), 9.81, 100.0, gyro_bias_sigma_rad_s=math.radians(0.5)
    )
    onset = int(np.argmax(np.abs(run.truth.rates_rad_s["rod1"]) > 1e-6))
    assert 95 <= onset <= 105
    # the drive ramps up: the window may run a little into the (still slow) motion
    assert onset - 5 <= window.samples <= onset + 30
    result = run_filter(mech, inputs, t_ns, FilterSettings())
    assert result.start["window"] == "detected"
    assert result.start["window_samples"] == window.samples


def test_swinging_start_without_window() -> None:
    run = swinging()
    mech, inputs, t_ns = inputs_of(run)
    result = run_filter(mech, inputs, t_ns, FilterSettings())
    start = result.start
    assert start["window"] == "none" and start["window_samples"] == 0
    assert start["moving_start"]
    for unit, truth in run.truth.velocities_m_s.items():
        v0 = np.asarray(start["initial_velocity_m_s"][unit])
        sigma = np.asarray(start["sigma"]["velocity_m_s"][unit])
        assert np.linalg.norm(truth[0]) > 0.1
        assert np.all(np.abs(v0 - truth[0]) <= 3.0 * sigma), unit
    for joint, angle in result.joint_angles_rad.items():
        true = run.truth.joint_angles_rad[joint] - run.truth.joint_angles_rad[joint][0]
        err = np.degrees(angle - true)
        assert float(np.sqrt(np.mean(err[200:] ** 2))) <= 0.2, joint
        assert float(np.max(np.abs(err))) <= 1.0, joint
    assert math.isfinite(float(np.mean(result.nis)))


def test_swinging_start_refuses_a_declared_rest() -> None:
    mech, inputs, t_ns = inputs_of(swinging())
    with pytest.raises(EstimationError, match="moves during the initial rest"):
        run_filter(mech, inputs, t_ns, FilterSettings(initial_rest_s=1.0))


@pytest.mark.parametrize(
    ("rate_rad_s", "expected"),
    [(0.0, 200), (0.015, 200), (0.05, 0), (0.34, 0)],
)
def test_a_constant_turn_no_bias_explains_is_no_window(rate_rad_s: float, expected: int) -> None:
    """A unit turning at a constant rate about the vertical keeps its specific force at
    |g| and its rate at its running mean: only the rate's size tells it from a rest.
    Within the gyro bound plus 3σ of the bias prior (0.02 + 0.026 rad/s) it may be a
    bias (the whole log is the window); beyond, it is motion (no window). The KUKA arm
    40 s into its trial turns at 0.39 rad/s about the vertical (its link_1)."""
    from imucal.estimation.inputs import DEFAULT_ACCEL_NOISE, DEFAULT_GYRO_NOISE
    from imucal.estimation.settings import UnitInput

    rng = np.random.default_rng(3)
    samples = 200
    accel = np.tile([0.0, 9.81, 0.0], (samples, 1)) + 1e-3 * rng.standard_normal((samples, 3))
    gyro = np.tile([0.0, rate_rad_s, 0.0], (samples, 1)) + 1e-4 * rng.standard_normal((samples, 3))
    unit = UnitInput(accel, gyro, DEFAULT_ACCEL_NOISE, DEFAULT_GYRO_NOISE)
    sigma = FilterSettings().sigma_gyro_bias_initial_rad_s
    window = detect_initial_window([unit], 9.81, 100.0, gyro_bias_sigma_rad_s=sigma)
    assert window.samples == expected
    # still throughout: what the gate cut is kept for the note that says so
    assert window.still_samples == 200
    if expected == 0:
        assert window.gate_rate_rad_s == pytest.approx(rate_rad_s, abs=1e-3)
    else:
        assert window.gate_rate_rad_s == 0.0
    # a bias declared known (prior σ 0): only the bound remains
    known = detect_initial_window([unit], 9.81, 100.0, gyro_bias_sigma_rad_s=0.0)
    assert known.samples == (200 if rate_rad_s <= 0.015 else 0)


def test_a_rest_with_a_gyro_bias_beyond_the_prior_follows_the_note() -> None:
    """The other side of the gate: units truly at rest whose gyro biases (0.1 rad/s per
    axis, 5.7 deg/s: a cheap uncalibrated MEMS) lie far beyond the default prior (0.5
    deg/s) look like a constant turn. The window is then empty and a note says what to
    give; with that (the prior's sigma at 0.1 rad/s) the 2-s rest is the window again and
    the joint angles are about 7x better."""
    from dataclasses import replace

    run = simulate_pendulum(PendulumConfig(duration_s=20.0, rest_s=2.0, seed=5))
    mech, inputs, t_ns = inputs_of(run)
    bias = np.array([0.1, -0.1, 0.1])
    biased = {
        u: replace(x, gyro_rad_s=None if x.gyro_rad_s is None else x.gyro_rad_s + bias)
        for u, x in inputs.items()
    }

    def worst_rms_deg(settings: FilterSettings) -> tuple[float, dict[str, object], list[str]]:
        result = run_filter(mech, biased, t_ns, settings)
        worst = 0.0
        for joint, angle in result.joint_angles_rad.items():
            true = run.truth.joint_angles_rad[joint] - run.truth.joint_angles_rad[joint][0]
            err = np.degrees(angle - true)[200:]
            worst = max(worst, float(np.sqrt(np.mean((err - err.mean()) ** 2))))
        return worst, result.start, result.unobservable

    default, start, notes = worst_rms_deg(FilterSettings())
    assert start["window_samples"] == 0 and start["window_still_samples"] > 190
    assert any("sigma_gyro_bias_initial_rad_s" in note for note in notes)
    advised, start, notes = worst_rms_deg(FilterSettings(sigma_gyro_bias_initial_rad_s=0.1))
    assert start["window_samples"] == start["window_still_samples"] > 190
    assert not any("as still as a rest" in note for note in notes)
    # the figures docs/estimate.md quotes (shown with pytest -s)
    print(f"worst joint RMS: default prior {default:.2f} deg, sigma 0.1 rad/s {advised:.2f} deg")
    assert advised <= 0.2 < default
