"""The compiled medians of the motion check against numpy's (the reference): the same
floating-point values on noise, quantised noise with ties, heavy tails, sorted and
periodic data (the sample bracket misses and the full sort is used), NaN columns."""

from __future__ import annotations

import numpy as np
import pytest
from real_data import real_imu_logs

from imucal.noise.analysis import _white_sd, _white_sd_numpy
from imucal.noise.robust_kernel import abs_median, diff_median_mad, norm_order_pair


def _numpy(values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    d = np.diff(values, axis=0)
    med = np.median(d, axis=0)
    return med, np.median(np.abs(d - med), axis=0)


def _case(kind: str, n: int, rng: np.random.Generator) -> np.ndarray:
    if kind == "normal":
        return rng.normal(size=(n, 3))
    if kind == "quantised":
        return np.round(rng.normal(size=(n, 3)) * 2.0) / 2.0
    if kind == "cauchy-walk":
        return np.cumsum(rng.standard_cauchy(size=(n, 3)), axis=0)
    if kind == "sorted":
        return np.sort(rng.normal(size=(n, 3)), axis=0)
    if kind == "periodic":  # every sampled difference is the same value: bracket misses
        x = np.zeros((n, 3))
        x[1::2] = rng.normal(size=(n // 2, 3))
        return x
    if kind == "strided":
        return rng.normal(size=(n, 6))[:, ::2]
    raise AssertionError(kind)


@pytest.mark.parametrize("n", [2, 3, 11, 1000, 65537, 65538, 200_001])
@pytest.mark.parametrize(
    "kind", ["normal", "quantised", "cauchy-walk", "sorted", "periodic", "strided"]
)
def test_same_values_as_numpy(kind: str, n: int) -> None:
    values = _case(kind, n, np.random.default_rng(n))
    med, mad = diff_median_mad(values)
    ref_med, ref_mad = _numpy(values)
    assert np.array_equal(med, ref_med) and np.array_equal(mad, ref_mad)


def test_nan_column_is_nan_like_numpy() -> None:
    values = np.random.default_rng(3).normal(size=(70_000, 3))
    values[500, 1] = np.nan
    med, mad = diff_median_mad(values)
    ref_med, ref_mad = _numpy(values)
    assert np.array_equal(med, ref_med, equal_nan=True)
    assert np.array_equal(mad, ref_mad, equal_nan=True)
    assert np.isnan(mad[1]) and np.isfinite(mad[[0, 2]]).all()


@pytest.mark.parametrize("scale", [1.0, 1e-3])
def test_white_sd_equals_the_numpy_version(scale: float) -> None:
    rng = np.random.default_rng(4)
    values = rng.normal(size=(100_000, 3)) * scale
    values[:, 2] = np.round(values[:, 2] * 0.2 / scale)  # mostly zero differences: plain sd
    assert np.array_equal(_white_sd(values), _white_sd_numpy(values))


REAL = real_imu_logs()


@pytest.mark.skipif(not REAL, reason="real recordings not available")
def test_real_logs_tiled_past_the_sample_bracket() -> None:
    """The real recordings (up to 5541 rows) repeated to 100 000 rows, so that the
    bracket path (not the small-array sort) is taken, on real sensor values."""
    from imucal.io import read_log

    for path in REAL[::3]:
        log = read_log(path)
        for values in (log.accel, log.gyro):
            if values is None:
                continue
            tiled = np.tile(values, (100_000 // values.shape[0] + 1, 1))[:100_000]
            med, mad = diff_median_mad(tiled)
            ref_med, ref_mad = _numpy(tiled)
            assert np.array_equal(med, ref_med) and np.array_equal(mad, ref_mad), path


@pytest.mark.parametrize("n", [1, 2, 1000, 70_001, 100_000])
@pytest.mark.parametrize("kind", ["normal", "quantised", "periodic", "strided"])
def test_abs_median_equals_numpy(kind: str, n: int) -> None:
    values = _case(kind, max(n, 2), np.random.default_rng(n + 7))[:n] - 0.3
    assert np.array_equal(abs_median(values), np.median(np.abs(values)))
    values[n // 2, 0] = np.nan
    assert np.isnan(abs_median(values)) and np.isnan(np.median(np.abs(values)))


@pytest.mark.parametrize("n", [1, 2, 1000, 70_001, 100_000])
@pytest.mark.parametrize("kind", ["normal", "quantised", "periodic", "strided", "sorted"])
def test_norm_order_pair_equals_numpy(kind: str, n: int) -> None:
    """The k-th and (k+1)-th row norms, as numpy's partition of ``np.linalg.norm``."""
    values = _case(kind, max(n, 2), np.random.default_rng(n + 11))[:n]
    norms = np.linalg.norm(values, axis=1)
    for k in sorted({0, (n - 1) // 2, int(0.999 * (n - 1)), n - 1}):
        ordered = np.sort(norms)
        expected = (ordered[k], ordered[min(k + 1, n - 1)])
        assert norm_order_pair(values, k) == expected, k
    values[n // 2, 1] = np.nan
    assert all(np.isnan(v) for v in norm_order_pair(values, 0))


@pytest.mark.parametrize("n", [1, 2, 5, 30, 31, 32, 1000])
@pytest.mark.parametrize("kind", ["normal", "quantised", "sorted", "strided"])
def test_running_median_equals_scipy(kind: str, n: int) -> None:
    from scipy.ndimage import median_filter

    from imucal.noise.analysis import MOTION_NEIGHBOURS
    from imucal.noise.robust_kernel import running_median

    values = _case(kind, max(n, 2), np.random.default_rng(n + 5))[:n]
    size = min(MOTION_NEIGHBOURS, n | 1)
    expected = median_filter(values, size=(size, 1), mode="nearest")
    assert np.array_equal(running_median(values, size), expected)


def test_running_median_non_finite_column_is_nan() -> None:
    from imucal.noise.robust_kernel import running_median

    values = np.random.default_rng(2).normal(size=(200, 3))
    values[50, 1] = np.nan
    values[7, 2] = np.inf
    out = running_median(values, 31)
    assert np.isnan(out[:, 1:]).all() and np.isfinite(out[:, 0]).all()
