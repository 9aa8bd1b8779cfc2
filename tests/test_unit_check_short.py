"""The unit check of a short log (at most ``UNIT_NUMPY_ROWS`` rows) runs on numpy, not
on the compiled scans: the same floating-point window statistics, quiet windows and rate
percentile as the compiled loops, on noise, clipped, quantised, NaN and strided data, and
a short log's check loads none of the noise kernels."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from imucal.io import validation
from imucal.noise.robust_kernel import abs_median, norm_order_pair
from imucal.noise.scan_kernel import window_moments


def _case(kind: str, n: int, rng: np.random.Generator) -> np.ndarray:
    x = rng.normal(size=(n, 3)) * 0.05 + np.array([0.1, -0.2, 9.8])
    if kind == "clipped":
        x[:, 0] = np.clip(x[:, 0], None, 0.15)
    elif kind == "quantised":
        x = np.round(x * 40.0) / 40.0
    elif kind == "nan":
        x[17, 2] = np.nan
    elif kind == "strided":
        x = np.repeat(x, 2, axis=1)[:, ::2]
    return x


def _compiled_percentile(values: np.ndarray, percent: float) -> float:
    """The compiled order-statistic path of ``_norm_percentile`` (numpy's lerp)."""
    n = values.shape[0]
    virtual = (n - 1) * (percent / 100.0)
    below = int(np.floor(virtual))
    a, b = norm_order_pair(np.asarray(values, dtype=np.float64), min(max(below, 0), n - 1))
    if below >= n - 1:
        b = a
    gamma = virtual - below
    diff = b - a
    return float(b - diff * (1 - gamma)) if gamma >= 0.5 else float(a + diff * gamma)


@pytest.mark.parametrize("window", [1, 7, 50])
@pytest.mark.parametrize("kind", ["normal", "clipped", "quantised", "nan", "strided"])
def test_short_window_stats_equal_compiled(kind: str, window: int) -> None:
    values = _case(kind, 36_001, np.random.default_rng(window))
    assert values.shape[0] <= validation.UNIT_NUMPY_ROWS
    got = validation._window_stats(values, window)
    want = window_moments(np.asarray(values, dtype=np.float64), window)
    for g, w in zip(got, want, strict=True):
        assert g.shape == w.shape
        assert np.array_equal(g, w, equal_nan=g.dtype.kind == "f")
    if kind == "clipped":
        assert got[2].any()  # the clipping level is found


@pytest.mark.parametrize("n", [1, 2, 3, 999, 36_000])
@pytest.mark.parametrize("percent", [0.0, 50.0, 99.9, 100.0])
def test_short_norm_percentile_equals_compiled(n: int, percent: float) -> None:
    values = np.random.default_rng(n).normal(size=(n, 3))
    assert validation._norm_percentile(values, percent) == _compiled_percentile(values, percent)


@pytest.mark.parametrize("kind", ["normal", "clipped", "quantised"])
def test_short_quiet_means_equal_compiled(kind: str, monkeypatch: pytest.MonkeyPatch) -> None:
    rng = np.random.default_rng(3)
    accel = _case(kind, 30_000, rng)
    gyro = rng.normal(size=(30_000, 3)) * 1e-3
    gyro[12_000:13_000] += 0.5  # a turn: not quiet
    short = validation._quiet_means(accel, gyro, 50)
    assert float(np.median(np.abs(accel))) == abs_median(accel)
    monkeypatch.setattr(validation, "UNIT_NUMPY_ROWS", 0)  # force the compiled loops
    compiled = validation._quiet_means(accel, gyro, 50)
    for s, c in zip(short, compiled, strict=True):
        assert s is not None and c is not None
        assert np.array_equal(s, c)
    a_quiet = short[0]
    assert 0 < a_quiet.shape[0] <= 60  # a tenth of the 600 windows (fewer: clipped ones out)


def test_short_log_check_loads_no_noise_kernel() -> None:
    """A short log's unit check imports neither compiled module (nor numba)."""
    code = (
        "import sys, numpy as np\n"
        "from imucal.io.validation import check_units\n"
        "rng = np.random.default_rng(0)\n"
        "a = rng.normal(size=(20000, 3)) * 0.01 + [0, 0, 9.81]\n"
        "g = rng.normal(size=(20000, 3)) * 1e-3\n"
        "assert check_units(a, g, rate_hz=100.0).plausible\n"
        "print(sorted(m for m in sys.modules if m.startswith(('numba', 'imucal.noise'))))\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert done.stdout.strip() == "[]"
