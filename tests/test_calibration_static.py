"""Static interval detector, initial-rest check and pose-spread refusal."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from imucal.calibration.static import (
    check_initial_rest,
    check_pose_spread,
    detect_static,
    pose_spread,
    rolling_variance_norm,
    static_runs,
)
from imucal.errors import CalibrationError
from imucal.simulate.multipos import fibonacci_sphere


@settings(max_examples=40, deadline=None)
@given(st.integers(5, 60), st.integers(0, 7), st.integers(0, 2**31))
def test_rolling_variance_matches_brute_force(n: int, half: int, seed: int) -> None:
    x = np.random.default_rng(seed).normal(size=(n, 3)) * [1.0, 5.0, 0.1] + 2000.0
    fast = rolling_variance_norm(x, half)
    for i in range(n):
        window = x[max(0, i - half) : i + half + 1]
        assert fast[i] == pytest.approx(np.linalg.norm(window.var(axis=0)), rel=1e-7, abs=1e-9)


def test_static_runs_and_min_length() -> None:
    mask = np.array([1, 1, 1, 0, 1, 1, 0, 0, 1, 1, 1, 1], dtype=bool)
    t = np.arange(mask.size, dtype=np.int64) * 10
    runs = static_runs(mask, t, 3)
    assert [(r.start, r.stop) for r in runs] == [(0, 3), (8, 12)]
    assert runs[1].start_ns == 80 and runs[1].end_ns == 110 and runs[1].n_samples == 4


def test_detector_finds_rests_between_moves() -> None:
    rng = np.random.default_rng(0)
    rate = 100
    x = rng.normal(scale=0.01, size=(3000, 3))
    moves = [(1000, 1200), (1800, 2100)]
    for a, b in moves:
        x[a:b] += np.sin(np.linspace(0, np.pi, b - a))[:, None] * [1.0, -2.0, 0.5]
    t = (np.arange(3000) * 1e9 / rate).astype(np.int64)
    rest = check_initial_rest(t, x, None, 5.0, unit="u")
    norm = rolling_variance_norm(x, 50)
    found = detect_static([norm], [rest.variance_norm], 3.0, t, 200)
    assert len(found) == 3
    assert found[0].start == 0 and abs(found[0].stop - 1000) < 60
    assert abs(found[1].start - 1200) < 60 and abs(found[1].stop - 1800) < 60
    # A second unit that moves at another time splits the common intervals.
    y = rng.normal(scale=0.01, size=(3000, 3))
    y[1480:1500] += 1.0
    norms = [norm, rolling_variance_norm(y, 50)]
    both = detect_static(norms, [rest.variance_norm] * 2, 3.0, t, 150)
    assert len(both) == 4


def test_initial_rest_refuses_motion_and_short_logs() -> None:
    rng = np.random.default_rng(1)
    t = (np.arange(2000) * 1e7).astype(np.int64)  # 100 Hz, 20 s
    x = rng.normal(scale=0.01, size=(2000, 3)) + np.array([0, 0, 9.81])
    check_initial_rest(t, x, x * 0.01, 10.0, unit="u")
    moved = x.copy()
    moved[600:700] += np.sin(np.linspace(0, np.pi, 100))[:, None] * 3.0
    with pytest.raises(CalibrationError, match=r"no initial rest.*near t = 6"):
        check_initial_rest(t, moved, None, 10.0, unit="u")
    drift = x + np.linspace(0, 1, 2000)[:, None] * [0.5, 0, 0]  # slow tilt
    with pytest.raises(CalibrationError, match="no initial rest"):
        check_initial_rest(t, drift, None, 10.0, unit="u")
    with pytest.raises(CalibrationError, match=r"lasts 20\.0 s"):
        check_initial_rest(t, x, None, 30.0, unit="u")
    # Quantised data that barely flickers is still a rest.
    q = np.round(rng.normal(scale=0.3, size=(2000, 3))) + 512
    check_initial_rest(t, q, q, 10.0, unit="u")


def test_pose_spread_refusals_and_warning() -> None:
    good = fibonacci_sphere(24)
    assert check_pose_spread(good, unit="u") == []
    assert pose_spread(good).eigenvalues == pytest.approx([1 / 3] * 3, abs=0.02)
    assert "recommended" in check_pose_spread(fibonacci_sphere(14), unit="u")[0]
    with pytest.raises(CalibrationError, match="found 9 static poses, need at least 12"):
        check_pose_spread(fibonacci_sphere(9), unit="u")
    angles = np.linspace(0, 2 * np.pi, 24, endpoint=False)
    plane = np.column_stack([np.cos(angles), np.sin(angles), np.zeros(24)])
    with pytest.raises(CalibrationError, match="poorly spread"):
        check_pose_spread(plane, unit="u")
    upper = fibonacci_sphere(48)
    upper = upper[upper[:, 2] > 0.3]  # z never points down
    with pytest.raises(CalibrationError, match="axis z"):
        check_pose_spread(upper, unit="u")
