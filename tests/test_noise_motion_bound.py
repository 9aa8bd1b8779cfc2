"""The motion check's shortcut: a proven lower bound of the white noise instead of the
two exact medians per axis, and the same decisions.

:func:`imucal.noise.robust_kernel.diff_mad_floor` must never exceed the exact MAD of the
first differences (numpy's, the reference) on any data, must be close to it on noise
(else the shortcut never fires), and must give up (``None``) where it cannot prove a
bound (NaN, ties at zero, a sample that misrepresents the data). The excess of every
window computed with the bound is at least the exact one (the monotone argument of
:func:`imucal.noise.analysis.find_motion`), and ``find_motion`` finds the same spans as
its exact path on static, knocked, tilted and moving logs, simulated and real.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from real_data import real_imu_logs

from imucal.io.logs import ImuLog
from imucal.noise import analysis, robust_kernel
from imucal.noise.robust_kernel import diff_mad_floor


def _numpy_mad(values: np.ndarray) -> np.ndarray:
    d = np.diff(values, axis=0)
    med = np.median(d, axis=0)
    return np.median(np.abs(d - med), axis=0)


N = 70_001  # past the fewest differences the bound is tried on (65 536)


def _case(kind: str, n: int, rng: np.random.Generator) -> np.ndarray:
    if kind == "normal":
        return rng.normal(size=(n, 3)) * np.array([1.0, 1e-3, 1e3])
    if kind == "offset":  # large mean, small noise: rounding of the differences matters
        return 1e6 + rng.normal(size=(n, 3)) * 1e-4
    if kind == "walk":  # white noise on a random walk (a drifting bias)
        return rng.normal(size=(n, 3)) + np.cumsum(rng.normal(size=(n, 3)) * 0.3, axis=0)
    if kind == "heavy":
        return np.cumsum(rng.standard_t(2.0, size=(n, 3)), axis=0)
    if kind == "quantised":  # few distinct differences, many ties at the median
        return np.round(rng.normal(size=(n, 3)) * 3.0)
    if kind == "skewed":
        return np.cumsum(rng.exponential(size=(n, 3)), axis=0)
    if kind == "strided":
        return rng.normal(size=(n, 6))[:, ::2]
    if kind == "aliased":  # the regular sample sees one kind of difference only
        x = rng.normal(size=(n, 3)) * 1e-3
        x[1::2] += 1.0
        return x
    if kind == "bursts":  # a quiet log with loud stretches the sample may miss
        x = rng.normal(size=(n, 3)) * 1e-3
        for start in range(0, n, 4096):
            x[start : start + 1500] *= 1e3
        return x
    raise AssertionError(kind)


KINDS = ["normal", "offset", "walk", "heavy", "quantised", "skewed", "strided", "aliased", "bursts"]


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("seed", [0, 1])
def test_floor_never_exceeds_the_exact_mad(kind: str, seed: int) -> None:
    values = _case(kind, N + 1000 * seed, np.random.default_rng(seed))
    floor = diff_mad_floor(values)
    exact = _numpy_mad(values)
    if floor is not None:
        assert np.all(floor > 0) and np.all(floor <= exact), (floor, exact)
    if kind in ("normal", "offset", "walk", "strided"):
        # the bound is tight on noise (the shortcut then decides most static logs)
        assert floor is not None and np.all(floor >= 0.85 * exact), floor / exact


def test_floor_gives_up_where_it_cannot_prove() -> None:
    rng = np.random.default_rng(7)
    values = rng.normal(size=(N, 3))
    with_nan = values.copy()
    with_nan[1234, 2] = np.nan
    assert diff_mad_floor(with_nan) is None
    constant = values.copy()
    constant[:, 1] = 0.5  # every difference 0: a MAD of 0 has no positive bound
    assert diff_mad_floor(constant) is None
    assert diff_mad_floor(values[:60_000]) is None  # too short to try


def test_floor_condition_three_is_checked() -> None:
    """A sample that misrepresents the data (the regular step lands on loud differences
    only, the others are quiet) would put the bound a hundred times above the MAD: the
    counting pass must refuse it; the other way round (the sample quiet) the bound
    holds, far below the MAD."""
    n = N
    step = (n - 1) // min(4 * 16384, (n - 1) // 4)
    rng = np.random.default_rng(9)
    for sampled_loud in (True, False):
        loud = ((np.arange(n - 1) % step) == 0) == sampled_loud
        d = np.where(
            loud[:, None], rng.normal(size=(n - 1, 3)) * 100.0, rng.normal(size=(n - 1, 3))
        )
        x = np.zeros((n, 3))
        x[1:] = np.cumsum(d, axis=0)
        floor = diff_mad_floor(x)
        exact = _numpy_mad(x)
        if sampled_loud:
            assert floor is None
        else:
            assert floor is not None and np.all(floor <= exact)


def _log(accel: np.ndarray, gyro: np.ndarray | None, rate_hz: float = 100.0) -> ImuLog:
    n = accel.shape[0]
    t_ns = (np.arange(n, dtype=np.int64) * round(1e9 / rate_hz)).astype(np.int64)
    return ImuLog("u", t_ns, np.ascontiguousarray(accel), gyro)


def _static(n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    accel = rng.normal(size=(n, 3)) * 0.02 + np.array([0.05, -0.1, 9.8])
    accel += np.cumsum(rng.normal(size=(n, 3)) * 2e-5, axis=0)  # bias drift
    gyro = rng.normal(size=(n, 3)) * 2e-3 + np.cumsum(rng.normal(size=(n, 3)) * 1e-6, axis=0)
    return accel, gyro


def _scenario(kind: str, rng: np.random.Generator) -> ImuLog:
    n = 120_000
    accel, gyro = _static(n, rng)
    if kind == "knock":  # a short turn of the rate
        gyro[50_000:50_050, 2] += 0.05
    elif kind == "small-knock":  # near the threshold: the bound may pass it to the exact path
        gyro[50_000:50_100, 1] += 8.5 * 2e-3 / math.sqrt(100) * 1.2
    elif kind == "tilt":  # a lasting change of the gravity direction
        accel[80_000:, 0] += 0.2
    elif kind == "moving":
        t = np.arange(n) / 100.0
        gyro[:, 0] += 0.5 * np.sin(2 * np.pi * 0.3 * t)
        accel[:, 1] += 2.0 * np.sin(2 * np.pi * 0.3 * t)
    elif kind == "no-gyro":
        return _log(accel, None)
    return _log(accel, gyro)


def _exact_motion(log: ImuLog, monkeypatch: pytest.MonkeyPatch) -> list[analysis.MotionSpan]:
    with monkeypatch.context() as patch:  # the bound never proven: the exact path
        patch.setattr(robust_kernel, "diff_mad_floor", lambda values: None)
        return analysis.find_motion(log)


@pytest.mark.parametrize("kind", ["static", "knock", "small-knock", "tilt", "moving", "no-gyro"])
def test_find_motion_same_spans_as_the_exact_path(
    kind: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    log = _scenario(kind, np.random.default_rng(11))
    fast = analysis.find_motion(log)
    assert fast == _exact_motion(log, monkeypatch)
    assert (not fast) == (kind in ("static", "no-gyro"))


@pytest.mark.parametrize("kind", ["static", "knock", "tilt", "moving"])
def test_excess_from_the_bound_is_never_below_the_exact(kind: str) -> None:
    """The monotone argument, checked window by window: with σ from the lower bound,
    every window's excess (rate and tilt) is at least its excess with the exact σ."""
    log = _scenario(kind, np.random.default_rng(12))
    window = analysis.motion_window(log.rate_hz)
    assert log.gyro is not None
    for values, tilt in ((log.gyro, False), (log.accel, True)):
        means = analysis._window_means(values, window)
        floor = diff_mad_floor(values)
        assert floor is not None
        low = analysis._white_from_mad(floor)
        exact = analysis._white_sd(values)
        assert np.all(low <= exact)
        if tilt:
            bound = analysis._tilt_motion(means, low, window)
            ref = analysis._tilt_motion(means, exact, window)
            assert bound is not None and ref is not None
            assert np.all(bound[0] >= ref[0])
        else:
            local = analysis._local_median(means)
            bound_x = analysis._rate_excess(means, local, low, window)
            ref_x = analysis._rate_excess(means, local, exact, window)
            assert np.all(bound_x >= ref_x)


REAL = real_imu_logs()


@pytest.mark.skipif(not REAL, reason="real recordings not available")
def test_real_logs_tiled_same_decision_and_bound(monkeypatch: pytest.MonkeyPatch) -> None:
    """The real recordings (robot arm and pendulum, moving) repeated past 65 536 rows:
    the bound stays below the exact MAD and the motion spans are those of the exact
    path."""
    from imucal.io import read_log

    for path in REAL[::2]:
        log = read_log(path)
        reps = 70_000 // log.n_samples + 1
        accel = np.tile(log.accel, (reps, 1))[:70_000]
        gyro = None if log.gyro is None else np.tile(log.gyro, (reps, 1))[:70_000]
        tiled = _log(accel, gyro, log.rate_hz)
        for values in (accel, gyro):
            if values is None:
                continue
            floor = diff_mad_floor(values)
            assert floor is None or np.all(floor <= _numpy_mad(values)), path
        assert analysis.find_motion(tiled) == _exact_motion(tiled, monkeypatch), path


@pytest.mark.parametrize("seed", range(12))
def test_floor_below_the_mad_on_random_mixtures(seed: int) -> None:
    """Random mixtures of what sensor data hold (white noise, coarse quantisation, a
    share of repeated samples, rare outliers, a slow drift, a periodic pattern), each
    column different: the bound, when proven, is never above numpy's MAD."""
    rng = np.random.default_rng(100 + seed)
    n = int(rng.integers(66_000, 90_000))
    x = rng.normal(size=(n, 3)) * 10.0 ** rng.uniform(-4, 2, size=3)
    step = rng.uniform(0, 3, size=3) * np.std(np.diff(x, axis=0), axis=0)
    for c in range(3):
        if step[c] > 0.5 * np.std(np.diff(x[:, c])):
            x[:, c] = np.round(x[:, c] / step[c]) * step[c]
    repeat = rng.random(size=(n, 3)) < rng.uniform(0, 0.6)
    x = np.where(repeat, np.roll(x, 1, axis=0), x)
    outliers = rng.random(size=(n, 3)) < 1e-3
    x = x + outliers * rng.standard_cauchy(size=(n, 3)) * 100.0
    x = x + np.linspace(0, 1, n)[:, None] * rng.normal(size=3)
    x = x + np.sin(np.arange(n) * rng.uniform(0.1, 3))[:, None] * rng.uniform(0, 1, size=3)
    floor = diff_mad_floor(x)
    if floor is not None:
        assert np.all(floor <= _numpy_mad(x))
