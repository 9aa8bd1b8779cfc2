"""The compiled scan of the static-log checks against numpy, and the window means."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from imucal.noise.analysis import _may_clip, _window_means
from imucal.noise.scan_kernel import extremes


def _may_clip_numpy(values: np.ndarray, min_run: int = 3) -> bool:
    """The numpy pre-test the compiled scan replaced (four passes per axis)."""
    for axis in range(values.shape[1]):
        column = values[:, axis]
        low, high = column.min(), column.max()
        if low == high:
            continue
        if (
            np.count_nonzero(column == high) >= min_run
            or np.count_nonzero(column == low) >= min_run
        ):
            return True
    return False


@settings(max_examples=60, deadline=None)
@given(
    n=st.integers(1, 400),
    levels=st.integers(2, 40),
    clip=st.integers(0, 5),
    nan=st.booleans(),
    constant=st.booleans(),
    seed=st.integers(0, 2**31),
)
def test_extremes_and_may_clip_match_numpy(
    n: int, levels: int, clip: int, nan: bool, constant: bool, seed: int
) -> None:
    rng = np.random.default_rng(seed)
    # few distinct levels so that extremes repeat; planted runs at +-inf or a clip level
    values = rng.integers(-levels, levels + 1, size=(n, 3)).astype(float)
    values[: min(clip, n), 1] = np.inf if clip % 2 else levels + 1.0
    if constant:
        values[:, 2] = 7.0
    if nan:
        values[rng.integers(0, n), 0] = np.nan
    low, high, n_low, n_high, has_nan = extremes(values)
    for c in range(3):
        column = values[:, c]
        ok = column[~np.isnan(column)]
        assert has_nan[c] == bool(np.isnan(column).any())
        if ok.size:
            assert (low[c], high[c]) == (ok.min(), ok.max())
            assert n_low[c] == np.count_nonzero(ok == ok.min())
            assert n_high[c] == np.count_nonzero(ok == ok.max())
    assert _may_clip(values) == _may_clip_numpy(values)


def test_window_means_match_reshaped_mean() -> None:
    rng = np.random.default_rng(4)
    for n, window in ((1000, 7), (10_000, 100), (12_345, 3), (99, 100)):
        values = rng.standard_normal((n, 3)) * 0.01 + [0.1, -0.2, 9.8]
        got = _window_means(values, window)
        m = (n // window) * window
        want = values[:m].reshape(-1, window, 3).mean(axis=1)
        assert got.shape == want.shape
        np.testing.assert_allclose(got, want, rtol=1e-13, atol=1e-15)


def test_window_sums_equal_numpy_reduceat() -> None:
    """The compiled window sums are numpy's ``np.add.reduceat`` of a sensor's (N, 3)
    array to the last bit (and the sign of zero), for windows below, at and past each of
    numpy's pairwise-summation thresholds (8, 128 terms), on noise around g, heavy-tailed
    walks, negative zeros and huge values."""
    from imucal.noise.scan_kernel import window_sums

    rng = np.random.default_rng(5)
    cases = [
        rng.normal(size=(20_000, 3)) * 0.02 + [0.1, -0.2, 9.8],
        np.cumsum(rng.standard_cauchy(size=(20_000, 3)), axis=0),
        np.full((20_000, 3), -0.0),
        rng.normal(size=(20_000, 3)) * 1e300,
    ]
    windows = [*range(1, 140), 255, 256, 257, 1000, 1001, 4000]
    for values in cases:
        for window in windows:
            n = (values.shape[0] // window) * window
            want = np.add.reduceat(values[:n], np.arange(0, n, window), axis=0)
            got = window_sums(values, window)
            assert np.array_equal(got, want), window
            assert np.array_equal(np.signbit(got), np.signbit(want)), window


def test_window_means_compiled_and_numpy_paths_agree() -> None:
    """``_window_means`` of a C-contiguous sensor (the compiled sums) and of the same
    values strided (numpy's ``reduceat``): the same means."""
    values = np.random.default_rng(6).standard_normal((10_007, 3)) * 0.01 + [0.1, -0.2, 9.8]
    strided = np.repeat(values, 2, axis=1)[:, ::2]
    assert not strided.flags.c_contiguous
    for window in (7, 100):
        assert np.array_equal(_window_means(values, window), _window_means(strided, window))
