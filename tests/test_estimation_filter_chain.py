"""A longer tree than the pendulum: a planar chain of three bodies (truth: analytic motion).

The chain generator is the benchmark's (``benchmarks/estimate.py``): joint angles are
smooth sums of sinusoids, unit accelerations and rates are differentiated from them.
"""

from __future__ import annotations

import importlib.util
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from imucal.estimation.run import FilterSettings, run_filter

_BENCH = Path(__file__).resolve().parents[1] / "benchmarks" / "estimate.py"


def chain_case_function() -> Callable[..., Any]:
    """``benchmarks/estimate.py``'s ``chain_case`` (the benchmark is not a package)."""
    return _chain_case()


def _chain_case() -> Callable[..., Any]:
    spec = importlib.util.spec_from_file_location("imucal_bench_estimate", _BENCH)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    chain_case: Callable[..., Any] = module.chain_case
    return chain_case


def test_three_body_chain_tracks_angles_and_vectors() -> None:
    mech, inputs, t_ns, angles = _chain_case()(3, 20.0, seed=1)
    result = run_filter(mech, inputs, t_ns, FilterSettings())
    late = slice(1000, None)  # after 8 s of motion
    for joint, truth in angles.items():
        err = result.joint_angles_rad[joint][late] - truth[late]
        assert np.degrees(np.sqrt(np.mean(err**2))) < 0.3, joint
    # in-plane u components converge from their 1 cm errors (true u: 0.15/0.65 m up,
    # 0.65/0.15 m down from the next joint)
    for joint, per_unit in result.vectors_m.items():
        index = int(joint[1:])
        for unit, traj in per_unit.items():
            body = int(unit[1])
            d = (0.15, 0.65)[int(unit[3])]
            true = np.array([0.0, d, 0.0]) if body == index else np.array([0.0, -(0.8 - d), 0.0])
            assert np.abs(traj[-1, :2] - true[:2]).max() < 2e-3, (joint, unit)
    assert np.all(np.isfinite(result.nis))


def test_eight_body_chain_large_loop_equals_the_exact_small_loop(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """The large-mechanism loop (chosen for the chain's 252 states) gives the small
    loop's angles, positions and NIS to round-off, and tracks the true angles."""
    from imucal.estimation import kernel

    mech, inputs, t_ns, angles = _chain_case()(8, 10.0, seed=4)
    large = run_filter(mech, inputs, t_ns, FilterSettings())
    monkeypatch.setattr(kernel, "LARGE_MIN_STATES", 10**9)
    small = run_filter(mech, inputs, t_ns, FilterSettings())
    for joint, truth in angles.items():
        want = small.joint_angles_rad[joint]
        np.testing.assert_allclose(large.joint_angles_rad[joint], want, rtol=0, atol=1e-9)
        late = slice(600, None)  # after 4 s of motion
        err = large.joint_angles_rad[joint][late] - truth[late]
        assert np.degrees(np.sqrt(np.mean(err**2))) < 0.3, joint
    for unit, want in small.positions_m.items():
        np.testing.assert_allclose(large.positions_m[unit], want, rtol=0, atol=1e-9)
    np.testing.assert_allclose(large.nis, small.nis, rtol=1e-7)
