"""Compiled loops of the Allan deviation: against plain numpy formulas and allantools,
bit-identical across thread counts, numba loaded only when a deviation is computed."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import allantools
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from imucal.errors import NoiseError
from imucal.noise import adev_kernel
from imucal.noise.adev import (
    ONE_SIGMA_CI,
    allan_deviation,
    averaging_factors,
    confidence_interval,
    greenhall_edf,
)

EPS = float(np.finfo(float).eps)


def _numpy_sums(phase: np.ndarray, ms: np.ndarray) -> np.ndarray:
    """The formula the compiled loop replaces, one full-length expression per m."""
    out = []
    for m in ms.tolist():
        d = phase[2 * m :] - 2.0 * phase[m:-m] + phase[: -2 * m]
        out.append(float(np.dot(d, d)))
    return np.array(out)


@settings(max_examples=40, deadline=None)
@given(
    n=st.integers(8, 5000),
    block=st.integers(1, 600),
    offset=st.floats(-1e3, 1e3),
    walk=st.floats(0.0, 1.0),
    seed=st.integers(0, 2**31),
)
def test_sum_squares_match_numpy_formula(
    n: int, block: int, offset: float, walk: float, seed: int
) -> None:
    rng = np.random.default_rng(seed)
    y = rng.standard_normal(n) + offset + walk * np.cumsum(rng.standard_normal(n))
    phase = np.empty(n + 1)
    adev_kernel.running_sum_into(y, float(np.mean(y)), phase)
    ms = averaging_factors(n, 1.0, "dense", per_decade=10)
    totals = np.zeros(ms.size)
    adev_kernel.sum_squares_into(phase, ms, block, totals)
    np.testing.assert_allclose(totals, _numpy_sums(phase, ms), rtol=1e-12, atol=0)


@settings(max_examples=25, deadline=None)
@given(
    n=st.integers(16, 4000),
    rate=st.sampled_from([1.0, 100.0, 400.0]),
    offset=st.floats(-50.0, 50.0),
    seed=st.integers(0, 2**31),
)
def test_dense_deviation_matches_allantools(n: int, rate: float, offset: float, seed: int) -> None:
    x = np.random.default_rng(seed).standard_normal(n) * 0.01 + offset
    result = allan_deviation(x, rate, "dense", per_decade=20)
    _, devs, _, _ = allantools.oadev(x, rate=rate, data_type="freq", taus=result.tau_s)
    np.testing.assert_allclose(result.adev[:, 0], devs, rtol=1e-9, atol=0)


def test_running_sum_is_numpy_cumsum_bit_for_bit() -> None:
    data = np.random.default_rng(5).standard_normal((10_001, 3)) + np.array([0.0, 9.8, -3.0])
    column = data[:, 1]  # strided
    mean = float(np.mean(column))
    out = np.full(column.size + 3, np.nan)
    adev_kernel.running_sum_into(column, mean, out)
    assert out[0] == 0.0
    assert np.array_equal(out[1 : column.size + 1], np.cumsum(column - mean))
    assert np.isnan(out[column.size + 1 :]).all()  # nothing written past N + 1


@pytest.mark.parametrize("n", [1, 4095, 4096, 4097, 100_003])
def test_column_sums_within_their_error_bound(n: int) -> None:
    data = np.random.default_rng(n).standard_normal((n, 4)) * [1.0, 1e-3, 1e3, 1.0]
    data[:, 3] += 9.80665
    sums = adev_kernel.column_sums(np.asfortranarray(data))  # any strides
    for c in range(4):
        exact = math.fsum(data[:, c].tolist())
        bound = (4096 + n / 4096 + 2) * EPS * float(np.sum(np.abs(data[:, c])))
        assert abs(sums[c] - exact) <= bound


def test_column_sums_flag_non_finite() -> None:
    data = np.zeros((9000, 3))
    data[8000, 1] = np.nan
    data[10, 2] = np.inf
    sums = adev_kernel.column_sums(data)
    assert sums[0] == 0.0 and np.isnan(sums[1]) and np.isinf(sums[2])


def test_bit_identical_across_threads_blocks_and_runs(monkeypatch: pytest.MonkeyPatch) -> None:
    import imucal.noise.adev as adev

    rng = np.random.default_rng(11)
    x = rng.standard_normal((60_000, 5)) * [1.0, 1e-3, 5.0, 1.0, 1.0] + [9.8, 0, 0, 1, -1]
    x[:, 4] += np.cumsum(rng.standard_normal(60_000)) * 1e-2
    pieces = [slice(0, 25_000), slice(25_000, 60_000)]
    runs = [allan_deviation(x, 100.0, "dense", workers=w, segments=pieces) for w in (1, 2, 3, 2)]
    for other in runs[1:]:
        assert np.array_equal(runs[0].avar, other.avar)
    # a channel's numbers do not depend on its neighbours (which thread, which group)
    alone = allan_deviation(x[:, 2], 100.0, "dense", workers=1, segments=pieces)
    assert np.array_equal(alone.avar[:, 0], runs[0].avar[:, 2])
    # another block length changes the summation order only
    monkeypatch.setattr(adev, "BLOCK_ROWS", 977)
    reblocked = allan_deviation(x, 100.0, "dense", workers=2, segments=pieces)
    np.testing.assert_allclose(reblocked.avar, runs[0].avar, rtol=1e-12, atol=0)


def test_non_finite_sample_named_by_row_and_channel() -> None:
    x = np.ones((1000, 3))
    x[700, 2] = np.nan
    x[900, 1] = -np.inf
    with pytest.raises(NoiseError, match="sample 900 of channel 1 is not a finite number"):
        allan_deviation(x, 10.0, segments=[slice(0, 400), slice(400, 1000)])
    # also in a segment too short for any tau
    y = np.ones((1000, 1))
    y[0, 0] = np.nan
    with pytest.raises(NoiseError, match="sample 0 of channel 0 "):
        allan_deviation(y, 10.0, segments=[slice(0, 1), slice(1, 1000)])


def test_numba_loaded_only_when_computing() -> None:
    root = Path(__file__).resolve().parent.parent
    script = (
        "import sys, numpy as np\n"
        "import imucal, commands.main, commands.allan, imucal.noise.analysis\n"
        "print('numba' in sys.modules)\n"
        "imucal.noise.analysis.allan_deviation(np.arange(100.0), 1.0)\n"
        "print('numba' in sys.modules)\n"
    )
    result = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, cwd=root, check=True
    )
    assert result.stdout.split() == ["False", "True"], result.stderr


@pytest.mark.parametrize("alpha", [2, 1, 0, -1, -2])
def test_greenhall_edf_matches_allantools(alpha: int) -> None:
    # every branch: direct sums with finite and infinite F, the table, few averages
    for n_phase in (9, 40, 301, 1001, 100_001, 8_640_001):
        for m in sorted({1, 2, 3, 5, 20, 33, 34, 50, 100, 128, 1000, n_phase // 5, n_phase // 4}):
            if n_phase - 2 * m < 1 or m < 1:
                continue
            got = greenhall_edf(alpha, m, n_phase)
            try:
                expected = allantools.edf_greenhall(alpha, 2, m, n_phase, overlapping=True)
            except NotImplementedError:
                assert alpha == 2
                expected = allantools.edf_greenhall(0, 2, m, n_phase, overlapping=True)
            assert got == pytest.approx(float(expected), rel=1e-12), (m, n_phase)


def test_greenhall_edf_refuses_unknown_alpha() -> None:
    with pytest.raises(NoiseError, match="alpha = -3"):
        greenhall_edf(-3, 4, 100)


def test_interval_quantiles_are_scipy_chi2() -> None:
    from scipy.stats import chi2

    edf = np.array([0.7, 1.0, 3.5, 40.0, 1e4, 0.0])
    dev = np.full(edf.shape, 2.0)
    for ci in (ONE_SIGMA_CI, 0.9, 0.95):
        low, high = confidence_interval(dev, edf, ci)
        tail = (1.0 - ci) / 2.0
        with np.errstate(invalid="ignore", divide="ignore"):
            want_low = np.sqrt(edf * 4.0 / chi2.ppf(1.0 - tail, edf))
            want_high = np.sqrt(edf * 4.0 / chi2.ppf(tail, edf))
        np.testing.assert_allclose(low[:-1], want_low[:-1], rtol=1e-14)
        np.testing.assert_allclose(high[:-1], want_high[:-1], rtol=1e-14)
        assert np.isnan(low[-1]) and np.isnan(high[-1])
    assert abs(ONE_SIGMA_CI - 0.682689492137) < 1e-12


def test_allan_command_path_does_not_load_allantools() -> None:
    root = Path(__file__).resolve().parent.parent
    script = (
        "import sys, numpy as np\n"
        "import commands.allan, imucal.noise.analysis, imucal.plots.allan\n"
        "imucal.noise.analysis.allan_deviation(np.arange(1000.0) % 7, 1.0)\n"
        "print(sorted(m for m in ('allantools', 'scipy.stats') if m in sys.modules))\n"
    )
    result = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, cwd=root, check=True
    )
    assert result.stdout.strip() == "[]", result.stderr


def test_load_kernels_covers_what_the_analysis_calls() -> None:
    """After the warm-up no call of a 3-axis analysis compiles another specialisation."""
    from imucal.noise import analysis, scan_kernel

    analysis.load_kernels()
    from imucal.io.validation import check_units
    from imucal.noise import robust_kernel

    loops = [
        adev_kernel.column_sums,
        adev_kernel.running_sum_into,
        adev_kernel.sum_squares_into,
        scan_kernel.extremes,
        scan_kernel.window_sums,
        robust_kernel._kth_pairs,
        robust_kernel.running_median,
    ]
    before = [list(f.signatures) for f in loops]
    x = np.random.default_rng(0).standard_normal((5000, 3))
    allan_deviation(x, 100.0, "dense", segments=[slice(0, 2000), slice(2000, 5000)])
    analysis._may_clip(x)
    g = np.array([0.0, 0.0, 9.8])
    check_units(x + g, x * 1e-3, rate_hz=100.0)
    t_ns = np.arange(5000, dtype=np.int64) * 10_000_000
    analysis.find_motion(analysis.ImuLog("u", t_ns, x * 1e-3 + g, x * 1e-4))
    assert [list(f.signatures) for f in loops] == before


def test_shared_running_sum_buffers_give_the_same_curve() -> None:
    """``work=`` buffers reused across calls (grown when short) change nothing."""
    rng = np.random.default_rng(3)
    short, long = rng.standard_normal((3000, 3)), rng.standard_normal((7000, 3))
    work: list[np.ndarray] = []
    for x in (short, long, short):
        alone = allan_deviation(x, 50.0, "octave")
        shared = allan_deviation(x, 50.0, "octave", work=work)
        assert np.array_equal(alone.avar, shared.avar) and np.array_equal(alone.edf, shared.edf)
    assert work and all(w.shape[0] >= long.shape[0] + 1 for w in work)


@pytest.mark.parametrize("n", [1, 4095, 4097, 100_003])
def test_column_sums_of_a_sensor_equal_the_general_loop(n: int) -> None:
    """Three columns (a sensor: the block sums in registers) give the same sums, bit for
    bit, as the general loop over any number of columns (here the same three and a
    fourth)."""
    data = np.random.default_rng(n).standard_normal((n, 4)) * [1.0, 1e-3, 1e3, 1.0]
    data[:, 2] += 9.80665
    three = adev_kernel.column_sums(np.ascontiguousarray(data[:, :3]))
    four = adev_kernel.column_sums(data)
    assert np.array_equal(three, four[:3])
