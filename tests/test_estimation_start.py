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
    window = detect_initial_window(list(inputs.values()), 9.81, 100.0)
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
