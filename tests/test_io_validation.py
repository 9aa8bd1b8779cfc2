"""Gaps, sampling statistics and saturation against constructed truth."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from imucal.io.validation import (
    Gap,
    find_gaps,
    find_saturation,
    sampling,
    split_at_gaps,
)


def regular(n: int, dt_ns: int = 10_000_000, t0: int = 1_403_636_579_758_555_392) -> np.ndarray:
    return t0 + np.arange(n, dtype=np.int64) * dt_ns


def test_no_gaps_in_regular_stamps() -> None:
    t = regular(1000)
    assert find_gaps(t) == []
    assert split_at_gaps(t, []) == [slice(0, 1000)]


def test_gaps_found_where_made() -> None:
    t = regular(1000)
    t[400:] += 35_000_000  # 3.5 intervals missing between 399 and 400
    t[700:] += 6_000_000  # interval 1.6 x median between 699 and 700
    gaps = find_gaps(t)
    assert gaps == [
        Gap(399, int(t[399]), int(t[400])),
        Gap(699, int(t[699]), int(t[700])),
    ]
    assert gaps[0].duration_s == pytest.approx(0.045)
    assert split_at_gaps(t, gaps) == [slice(0, 400), slice(400, 700), slice(700, 1000)]
    # a looser threshold keeps only the big one
    assert [g.index for g in find_gaps(t, max_interval_factor=2.0)] == [399]


def test_threshold_is_strict_greater() -> None:
    t = regular(100)
    t[50:] += 5_000_000  # exactly 1.5 x the median
    assert find_gaps(t, max_interval_factor=1.5) == []
    assert [g.index for g in find_gaps(t, max_interval_factor=1.49)] == [49]


def test_find_gaps_rejects_factor_at_most_one() -> None:
    with pytest.raises(ValueError, match="> 1"):
        find_gaps(regular(10), max_interval_factor=1.0)


@settings(max_examples=40, deadline=None)
@given(
    n=st.integers(3, 300),
    cuts=st.sets(st.integers(1, 299), max_size=6),
    extra=st.integers(2, 50),
)
def test_split_covers_all_samples(n: int, cuts: set[int], extra: int) -> None:
    assume(n - 1 > 2 * len(cuts))  # most intervals regular: the median is the base step
    t = regular(n)
    for c in sorted(cuts):
        if c < n:
            t[c:] += extra * 10_000_000
    gaps = find_gaps(t)
    assert {g.index + 1 for g in gaps} == {c for c in cuts if c < n}
    segments = split_at_gaps(t, gaps)
    joined = np.concatenate([t[s] for s in segments])
    np.testing.assert_array_equal(joined, t)
    for s in segments:
        assert find_gaps(t[s]) == []


def test_sampling_rate_and_jitter() -> None:
    rng = np.random.default_rng(1)
    n = 20_000
    jitter_ns = rng.integers(-200_000, 200_001, size=n)  # ±0.2 ms uniform on a 5 ms grid
    t = regular(n, dt_ns=5_000_000) + jitter_ns
    s = sampling(t)
    assert s.rate_hz == pytest.approx(200.0, rel=1e-3)
    # interval deviation = difference of two iid uniforms: rms = sqrt(2) * 0.2 ms / sqrt(3)
    assert s.jitter_rms_s == pytest.approx(np.sqrt(2 / 3) * 0.2e-3, rel=0.03)
    assert s.jitter_max_s <= 0.4e-3 + 1e-9
    assert s.n_gaps == 0
    with pytest.raises(ValueError):
        sampling(t[:1])


def test_sampling_counts_gaps_and_excludes_them_from_jitter() -> None:
    t = regular(100)
    t[60:] += 1_000_000_000
    s = sampling(t)
    assert s.n_gaps == 1
    assert s.jitter_rms_s == 0.0
    assert s.max_interval_s == pytest.approx(1.01)


def test_saturation_of_clipped_sine() -> None:
    n = 10_000
    phase = np.linspace(0, 20 * np.pi, n)
    true = np.column_stack([30 * np.sin(phase), 0.5 * np.cos(phase), np.full(n, 9.8)])
    true[:, 2] += np.random.default_rng(2).normal(0, 0.01, n)
    clipped = np.clip(true, -29.4, 29.4)
    sat = find_saturation(clipped)
    expected = np.mean(np.abs(true[:, 0]) >= 29.4)
    assert sat.fraction[0] == pytest.approx(expected, abs=2 / n)
    assert sat.fraction[1] == 0.0 and sat.fraction[2] == 0.0
    assert sat.first_index == int(np.argmax(np.abs(true[:, 0]) >= 29.4))
    assert sat.any
    assert sat.high[0] == 29.4 and sat.low[0] == -29.4


def test_unclipped_noise_is_not_saturated() -> None:
    values = np.random.default_rng(3).normal(0, 1, (50_000, 3))
    sat = find_saturation(values)
    assert not sat.any
    assert sat.first_index is None


def test_full_scale_counts_every_sample_at_range() -> None:
    values = np.zeros((10, 3))
    values[3, 1] = 4.0
    values[7, 1] = -5.0
    values[8, 2] = 3.9
    sat = find_saturation(values, full_scale=4.0)
    np.testing.assert_array_equal(sat.count, [0, 2, 0])
    assert sat.first_index == 3
    np.testing.assert_allclose(sat.fraction, [0, 0.2, 0])


def test_constant_axis_is_not_clipping() -> None:
    values = np.zeros((100, 3))
    values[:, 0] = np.arange(100)
    assert not find_saturation(values).any


def test_saturation_rejects_bad_shape() -> None:
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        find_saturation(np.zeros((5, 2)))


def test_quantised_unclipped_signal_is_not_saturated() -> None:
    rng = np.random.default_rng(8)
    n = 200_000
    # a static axis in ADC counts: few levels, the extreme ones visited in runs
    values = np.column_stack(
        [
            np.round(4096 + rng.normal(0, 0.35, n)),  # mostly 4096, some 4095/4097
            np.round(rng.normal(0, 1.0, n)),
            np.round(2048 + 0.6 * rng.normal(0, 1, n)),
        ]
    )
    assert not find_saturation(values).any


def test_quantised_clipped_signal_is_saturated() -> None:
    n = 20_000
    phase = np.linspace(0, 40 * np.pi, n)
    true = 3000 * np.sin(phase) + 2048
    counts = np.clip(np.round(true), 0, 4095)
    noise = np.round(np.random.default_rng(9).normal(0, 30, n))
    values = np.column_stack([counts, noise, np.zeros(n)])
    sat = find_saturation(values)
    expected = np.mean((true >= 4095) | (true <= 0))
    assert sat.fraction[0] == pytest.approx(expected, rel=0.02)
    assert sat.count[1] == 0 and sat.count[2] == 0
