"""Overlapping Allan deviation: against allantools, NIST/NBS14 reference values, EDF/CI."""

from __future__ import annotations

import allantools
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from imucal.errors import NoiseError
from imucal.noise.adev import (
    ONE_SIGMA_CI,
    allan_deviation,
    averaging_factors,
    confidence_interval,
    equivalent_dof,
)

# NBS14 test sets, NIST SP 1065 "Handbook of Frequency Stability Analysis" (Riley 2008),
# section 12.3 / pp. 107-108 (also W. Riley, "Stable32 ... test suite", Table III), as
# carried in allantools' own tests (aewallin/allantools, tests/nbs14/nbs14_test.py).
NBS14_9_FREQ = [892.0, 809.0, 823.0, 798.0, 671.0, 644.0, 883.0, 903.0, 677.0]
NBS14_9_OADEV = {1: 91.22945, 2: 85.95287}
NBS14_1000_OADEV = {1: 2.922319e-01, 10: 9.159953e-02, 100: 3.241343e-02}


def nbs14_1000() -> np.ndarray:
    """The 1000-point NBS14 frequency set: Lehmer generator n' = 16807 n mod (2^31 - 1)."""
    n = [1234567890]
    for _ in range(999):
        n.append((16807 * n[-1]) % 2147483647)
    assert n[1:4] == [395529916, 1209410747, 633705974]  # as printed in SP 1065
    return np.array(n, dtype=np.float64) / 2147483647.0


def test_nbs14_1000_point_reference() -> None:
    result = allan_deviation(nbs14_1000(), 1.0, [1.0, 10.0, 100.0])
    for tau, expected in NBS14_1000_OADEV.items():
        got = result.adev[list(result.m).index(tau), 0]
        assert got == pytest.approx(expected, rel=1e-6)


def test_nbs14_9_point_reference() -> None:
    result = allan_deviation(np.array(NBS14_9_FREQ), 1.0, [1.0, 2.0], min_averages=4)
    assert result.adev[:, 0] == pytest.approx([NBS14_9_OADEV[1], NBS14_9_OADEV[2]], rel=1e-6)


def _reference(x: np.ndarray, rate: float, m: np.ndarray) -> np.ndarray:
    taus, devs, _, _ = allantools.oadev(x, rate=rate, data_type="freq", taus=m / rate)
    assert np.allclose(taus, m / rate)
    return np.asarray(devs)


@pytest.mark.parametrize("spec", ["octave", "decade", "dense"])
def test_agrees_with_allantools(spec: str) -> None:
    rng = np.random.default_rng(3)
    n = 200_000
    # white + random walk + a large offset, three channels of different scale
    x = rng.standard_normal((n, 3)) * [1.0, 1e-3, 50.0]
    x += np.cumsum(rng.standard_normal((n, 3)), axis=0) * 1e-3 + [1e3, -5.0, 0.0]
    result = allan_deviation(x, 200.0, spec, per_decade=20)
    assert result.m[-1] <= n // 4
    for c in range(3):
        expected = _reference(x[:, c], 200.0, result.m)
        np.testing.assert_allclose(result.adev[:, c], expected, rtol=1e-9, atol=0)


def test_blocks_and_threads_do_not_change_numbers(monkeypatch: pytest.MonkeyPatch) -> None:
    import imucal.noise.adev as adev

    x = np.random.default_rng(1).standard_normal((50_001, 2))
    one = allan_deviation(x, 10.0, workers=1)
    monkeypatch.setattr(adev, "BLOCK_ROWS", 977)
    two = allan_deviation(x, 10.0, workers=2)
    np.testing.assert_allclose(one.avar, two.avar, rtol=1e-12)


@settings(max_examples=30, deadline=None)
@given(
    n=st.integers(8, 3000),
    rate=st.sampled_from([1.0, 100.0, 400.0]),
    seed=st.integers(0, 2**31),
)
def test_agrees_with_allantools_any_length(n: int, rate: float, seed: int) -> None:
    x = np.random.default_rng(seed).standard_normal(n)
    result = allan_deviation(x, rate, "octave")
    np.testing.assert_allclose(result.adev[:, 0], _reference(x, rate, result.m), rtol=1e-9)


def test_tau_lists_and_caps() -> None:
    assert list(averaging_factors(1000, 1.0, "octave")) == [1, 2, 4, 8, 16, 32, 64, 128]
    assert list(averaging_factors(1000, 1.0, "decade")) == [1, 2, 4, 10, 20, 40, 100, 200]
    dense = averaging_factors(10**6, 100.0, "dense")
    assert dense[-1] <= 250_000 and len(dense) > 200
    per_decade = np.histogram(np.log10(dense), bins=[3, 4, 5])[0]
    assert np.all(per_decade >= 45)
    assert list(averaging_factors(1000, 10.0, [0.1, 0.5, 0.5, 25.0])) == [1, 5, 250]
    with pytest.raises(NoiseError, match=r"tau 30 s needs a record of at least 120 s"):
        averaging_factors(1000, 10.0, [30.0])
    with pytest.raises(NoiseError, match="shorter than one sample"):
        averaging_factors(1000, 10.0, [0.01])
    with pytest.raises(NoiseError, match="too short"):
        averaging_factors(5, 10.0, "octave")


def test_nan_refused() -> None:
    x = np.ones((100, 3))
    x[17, 2] = np.nan
    with pytest.raises(NoiseError, match="sample 17 of channel 2"):
        allan_deviation(x, 1.0)


def test_segments_pool_sums() -> None:
    rng = np.random.default_rng(5)
    a, b = rng.standard_normal(4000), rng.standard_normal(1000) + 7.0
    x = np.concatenate([a, b])
    result = allan_deviation(
        x, 1.0, [1.0, 4.0, 600.0], segments=[slice(0, 4000), slice(4000, None)]
    )
    for j, m in enumerate(result.m):
        num, den = 0.0, 0.0
        for seg in (a, b):
            if seg.size + 1 - 2 * m < 1:
                continue
            s = np.concatenate([[0.0], np.cumsum(seg)])
            d = s[2 * m :] - 2 * s[m:-m] + s[: -2 * m]
            num += float(np.sum(d * d))
            den += 2.0 * d.size * m * m
        assert result.avar[j, 0] == pytest.approx(num / den, rel=1e-10)
    assert result.n_segments == 2 and result.n_samples == 5000
    # the 600-s point rests on the first segment only
    assert result.n_terms[-1] == 4001 - 1200


def test_edf_and_interval_match_allantools() -> None:
    x = np.random.default_rng(2).standard_normal(100_000)
    result = allan_deviation(x, 1.0, "octave")
    assert np.all(result.alpha[:-3, 0] == 0)  # white rate noise identified
    for j, m in enumerate(result.m):
        a = int(result.alpha[j, 0])
        edf = allantools.edf_greenhall(a, 2, int(m), 100_001, overlapping=True)
        assert result.edf[j, 0] == pytest.approx(edf, rel=1e-12)
        low, high = allantools.confidence_interval(result.adev[j, 0], edf, ONE_SIGMA_CI)
        assert result.ci_low[j, 0] == pytest.approx(low, rel=1e-12)
        assert result.ci_high[j, 0] == pytest.approx(high, rel=1e-12)
    lo, hi = confidence_interval(np.array([1.0]), np.array([10.0]), 0.95)
    assert lo[0] < 1.0 < hi[0]


def test_interval_coverage_white_noise() -> None:
    """About 68 % of independent records' deviations fall in the true-value interval."""
    rng = np.random.default_rng(11)
    runs = 300
    x = rng.standard_normal((4096, runs))
    result = allan_deviation(x, 1.0, [1.0, 64.0, 512.0])
    # true AVAR of unit white rate noise at m: 1/m (tau0 = 1)
    true = 1.0 / np.sqrt(result.m.astype(float))[:, None]
    # the interval around the estimate covers the truth in ~68 % of runs
    covered = (result.ci_low <= true) & (true <= result.ci_high)
    np.testing.assert_allclose(covered.mean(axis=1), ONE_SIGMA_CI, atol=0.08)
    assert equivalent_dof(result.m, result.alpha, [4096]).shape == (3, runs)
