"""The unit check's compiled window statistics against numpy (the reference): the same
floating-point window means, variances, clipping windows, quiet windows and 99.9th
percentile of the rate norm, on noise, clipped and quantised data, NaN columns and the
real recordings (tiled past the compiled selection's small-array path)."""

from __future__ import annotations

import numpy as np
import pytest
from real_data import real_imu_logs

from imucal.io import validation
from imucal.noise.scan_kernel import window_moments


def _numpy_touches(values: np.ndarray, window: int) -> np.ndarray:
    """Windows holding an axis' extreme that at least three samples share (the numpy
    code the unit check used before its compiled scan)."""
    n = (values.shape[0] // window) * window
    v = values[:n].reshape(-1, window, 3)
    flat = v.reshape(-1, 3)
    touches = np.zeros(v.shape[0], dtype=bool)
    for axis in range(3):
        for level in (flat[:, axis].max(), flat[:, axis].min()):
            at = v[:, :, axis] == level
            if int(np.count_nonzero(at)) >= 3:
                touches |= np.any(at, axis=1)
    return touches


def _numpy_quiet_means(
    accel: np.ndarray, gyro: np.ndarray | None, window: int
) -> tuple[np.ndarray, np.ndarray | None]:
    """The quiet-window means as the unit check computed them with numpy."""
    n = (accel.shape[0] // window) * window
    a = accel[:n].reshape(-1, window, 3)
    typical = float(np.median(np.abs(a)))
    score = np.linalg.norm(a.var(axis=1), axis=1) / max(typical, 1e-300)
    g = None
    if gyro is not None:
        g = gyro[:n].reshape(-1, window, 3)
        g_score = np.linalg.norm(g.var(axis=1), axis=1)
        score = score + g_score / max(float(np.median(g_score)), 1e-300) * float(np.median(score))
    for values in (accel, gyro):
        if values is None:
            continue
        touches = _numpy_touches(values, window)
        if not np.all(touches):
            score = np.where(touches, np.inf, score)
    count = max(1, round(0.1 * int(np.count_nonzero(np.isfinite(score)))))
    quiet = np.argsort(score, kind="stable")[:count]
    return a[quiet].mean(axis=1), None if g is None else g[quiet].mean(axis=1)


def _case(kind: str, n: int, rng: np.random.Generator) -> np.ndarray:
    x = rng.normal(size=(n, 3)) * 0.05 + np.array([0.1, -0.2, 9.8])
    if kind == "clipped":
        x[:, 0] = np.clip(x[:, 0], None, 0.15)  # thousands of samples at the limit
    elif kind == "quantised":
        x = np.round(x * 40.0) / 40.0  # extremes shared by a few samples
    elif kind == "constant-axis":
        x[:, 1] = 0.25
    elif kind == "strided":
        x = np.repeat(x, 2, axis=1)[:, ::2]
    return x


@pytest.mark.parametrize("window", [1, 7, 50])
@pytest.mark.parametrize("kind", ["normal", "clipped", "quantised", "constant-axis", "strided"])
def test_window_moments_equal_numpy(kind: str, window: int) -> None:
    values = _case(kind, 10_003, np.random.default_rng(window))
    mean, var, touches = window_moments(values, window)
    n = (values.shape[0] // window) * window
    a = values[:n].reshape(-1, window, 3)
    assert np.array_equal(mean, a.mean(axis=1))
    assert np.array_equal(var, a.var(axis=1))
    assert np.array_equal(touches, _numpy_touches(values, window))
    if kind in ("clipped", "constant-axis"):
        assert touches.any()


def test_window_moments_nan_column_has_no_level() -> None:
    values = _case("clipped", 5000, np.random.default_rng(1))
    values[10, 0] = np.nan  # numpy's maximum is then NaN: no sample equals it
    _, _, touches = window_moments(values, 50)
    assert np.array_equal(touches, _numpy_touches(values, 50))
    assert not touches.any()


@pytest.mark.parametrize("n", [1, 2, 3, 999, 100_001])
@pytest.mark.parametrize("percent", [0.0, 50.0, 99.9, 100.0])
def test_norm_percentile_equals_numpy(n: int, percent: float) -> None:
    values = np.random.default_rng(n).normal(size=(n, 3))
    expected = float(np.percentile(np.linalg.norm(values, axis=1), percent))
    assert validation._norm_percentile(values, percent) == expected


@pytest.mark.parametrize("kind", ["normal", "clipped", "quantised"])
def test_quiet_means_equal_numpy(kind: str) -> None:
    rng = np.random.default_rng(5)
    accel = _case(kind, 100_000, rng)
    gyro = rng.normal(size=(100_000, 3)) * 1e-3
    gyro[40_000:41_000] += 0.5  # a turn: not quiet
    for g in (gyro, None):
        a_quiet, g_quiet, a_all = validation._quiet_means(accel, g, 50)
        ref_a, ref_g = _numpy_quiet_means(accel, g, 50)
        assert np.array_equal(a_quiet, ref_a)
        assert (g_quiet is None and ref_g is None) or np.array_equal(g_quiet, ref_g)
        assert np.array_equal(a_all, accel.reshape(-1, 50, 3).mean(axis=1))


REAL = real_imu_logs()


@pytest.mark.skipif(not REAL, reason="real recordings not available")
def test_real_logs_quiet_means_and_percentile_equal_numpy() -> None:
    """The real recordings (moving units) tiled to 100 000 rows."""
    from imucal.io import read_log

    for path in REAL[::2]:
        log = read_log(path)
        assert log.gyro is not None
        reps = 100_000 // log.n_samples + 1
        accel = np.tile(log.accel, (reps, 1))[:100_000]
        gyro = np.tile(log.gyro, (reps, 1))[:100_000]
        a_quiet, g_quiet, _ = validation._quiet_means(accel, gyro, 50)
        ref_a, ref_g = _numpy_quiet_means(accel, gyro, 50)
        assert np.array_equal(a_quiet, ref_a) and np.array_equal(g_quiet, ref_g), path
        expected = float(np.percentile(np.linalg.norm(gyro, axis=1), 99.9))
        assert validation._norm_percentile(gyro, 99.9) == expected, path


@pytest.mark.parametrize("n", [2, 3, 4, 65_537, 100_000, 100_001])
@pytest.mark.parametrize("kind", ["regular", "jitter", "gaps", "two-rates", "wide"])
def test_median_interval_equals_numpy(kind: str, n: int) -> None:
    """The compiled count of the intervals against numpy's median (odd and even counts,
    ties, gaps; a span too wide to count falls back to numpy)."""
    rng = np.random.default_rng(n)
    steps = np.full(n - 1, 10_000_000, dtype=np.int64)
    if kind == "jitter":
        steps += rng.integers(-20_000, 20_000, size=n - 1)
    elif kind == "gaps":
        steps[:: max(1, n // 7)] += 3_000_000_000
    elif kind == "two-rates":
        steps[: n // 2] = 5_000_000  # the median falls between the two clusters
    elif kind == "wide":
        steps += rng.integers(0, 10**9, size=n - 1)
    t = 1_600_000_000_000_000_000 + np.concatenate(([0], np.cumsum(steps)))
    assert validation.median_interval_ns(t) == float(np.median(np.diff(t)))


# ------------------------------------------------- the shortcut: plausible by ranges


def _unit_case(kind: str, n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray | None]:
    """Accelerometer (m/s² as held) and gyroscope (rad/s as held) of one case."""
    accel = rng.normal(size=(n, 3)) * 0.03 + np.array([0.2, -0.1, 9.78])
    gyro: np.ndarray | None = rng.normal(size=(n, 3)) * 2e-3
    scale = {"low-in": 0.7551, "low-out": 0.7449, "high-in": 1.2449, "high-out": 1.2551}
    if kind in scale:  # the specific force just inside or outside g ± 25 %
        accel = (accel - accel.mean(axis=0)) * 0.01 + np.array([0.0, 0.0, 9.80665 * scale[kind]])
    elif kind == "in-g":  # the accelerometer given in g but held as m/s²
        accel = accel / 9.80665
    elif kind == "deg-rest":  # a gyroscope in deg/s read as rad/s, at rest with a bias
        assert gyro is not None
        gyro = np.degrees(gyro + 0.03)
    elif kind == "fast":  # a rate within a gyroscope's full scale
        t = np.arange(n) / 100.0
        assert gyro is not None
        gyro[:, 0] += 30.0 * np.sin(t)
    elif kind == "too-fast":
        t = np.arange(n) / 100.0
        assert gyro is not None
        gyro[:, 0] += 60.0 * np.sin(t)
    elif kind == "swing":  # a tilting unit: the box of ranges holds norms far from g
        t = np.arange(n) / 100.0
        accel[:, 0] += 9.0 * np.sin(0.2 * t)
    elif kind == "nan":
        accel[777, 1] = np.nan
    elif kind == "no-gyro":
        gyro = None
    return accel, gyro


UNIT_KINDS = [
    "rest",
    "low-in",
    "low-out",
    "high-in",
    "high-out",
    "in-g",
    "deg-rest",
    "fast",
    "too-fast",
    "swing",
    "nan",
    "no-gyro",
]


@pytest.mark.parametrize("kind", UNIT_KINDS)
@pytest.mark.parametrize("units", [("m/s^2", "rad/s"), ("counts", "rad/s"), ("m/s^2", "counts")])
def test_plausible_by_range_implies_check_units_plausible(
    kind: str, units: tuple[str, str]
) -> None:
    """Whenever the ranges prove a log plausible, the full check finds no problem; and
    they do prove it for the cases clearly inside the limits (else the shortcut would
    never act)."""
    accel, gyro = _unit_case(kind, 70_000, np.random.default_rng(len(kind)))
    accel_unit, gyro_unit = units
    proven = validation.units_plausible_by_range(
        accel, gyro, rate_hz=100.0, accel_unit=accel_unit, gyro_unit=gyro_unit
    )
    check = validation.check_units(
        accel, gyro, rate_hz=100.0, accel_unit=accel_unit, gyro_unit=gyro_unit
    )
    if proven:
        assert check.plausible, check.problems
    accel_ok = accel_unit == "counts" or kind not in ("low-out", "high-out", "in-g", "swing", "nan")
    gyro_ok = gyro_unit == "counts" or kind != "too-fast"
    assert proven == (accel_ok and gyro_ok), (proven, check.problems)


@pytest.mark.parametrize("kind", UNIT_KINDS)
@pytest.mark.parametrize("assume_units", [False, True])
def test_require_plausible_units_same_with_and_without_the_shortcut(
    kind: str, assume_units: bool, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A log past ``UNIT_NUMPY_ROWS``: the same warnings, or the same error, whether the
    ranges decide or the full check (the shortcut switched off)."""
    from imucal.errors import LogError
    from imucal.io.logs import ImuLog

    accel, gyro = _unit_case(kind, validation.UNIT_NUMPY_ROWS + 5000, np.random.default_rng(3))
    t_ns = np.arange(accel.shape[0], dtype=np.int64) * 10_000_000
    log = ImuLog("u", t_ns, accel, gyro)

    def outcome() -> object:
        try:
            return validation.require_plausible_units(log, assume_units=assume_units)
        except LogError as exc:
            return str(exc)

    fast = outcome()
    with monkeypatch.context() as patch:
        patch.setattr(validation, "units_plausible_by_range", lambda *a, **k: False)
        full = outcome()
    assert fast == full
