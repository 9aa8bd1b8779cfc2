"""``imucal simulate static``: chunked generation, determinism, truth file, CLI."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

import imucal.simulate.static as static_module
from imucal.io.readers import read_log
from imucal.noise.files import read_noise
from imucal.simulate.sensors import STANDARD_GRAVITY, SensorErrorModel
from imucal.simulate.static import (
    StaticUnit,
    preset_unit,
    simulate_static,
    static_chunks,
    static_truth,
)


def test_chunks_join_into_one_process(monkeypatch: pytest.MonkeyPatch) -> None:
    """Small chunks give the same statistics as one: the Gauss-Markov state carries over."""
    model = SensorErrorModel(gm_sigma=np.full(3, 1.0), gm_tau_c=np.full(3, 50.0))
    unit = StaticUnit("u", model, None)
    monkeypatch.setattr(static_module, "CHUNK_ROWS", 100)
    log = simulate_static(unit, duration_s=20_000.0, rate_hz=1.0, seed=4)
    b = log.accel[:, :2]  # x, y: Gauss-Markov only
    # the step across each of the 199 chunk joins is like any other step:
    # Var(b[k+1] - b[k]) = 2 sigma^2 (1 - exp(-1/50)) = 0.0396
    steps_at_joins = b[100::100] - b[99:-1:100]
    expected = 2.0 * (1.0 - math.exp(-1 / 50))
    assert np.mean(steps_at_joins**2) == pytest.approx(expected, rel=0.2)
    assert np.mean(np.diff(b, axis=0) ** 2) == pytest.approx(expected, rel=0.05)
    assert np.std(b) == pytest.approx(1.0, rel=0.15)


def test_rest_values_and_determinism() -> None:
    unit = preset_unit("imu0", "adxl335")
    a = simulate_static(unit, duration_s=100.0, rate_hz=50.0, seed=1)
    b = simulate_static(unit, duration_s=100.0, rate_hz=50.0, seed=1)
    c = simulate_static(unit, duration_s=100.0, rate_hz=50.0, seed=2)
    assert a.t_ns.size == 5000 and np.all(np.diff(a.t_ns) == 20_000_000)
    np.testing.assert_array_equal(a.accel, b.accel)
    assert not np.array_equal(a.accel, c.accel)
    assert a.gyro is not None
    assert np.mean(a.accel[:, 2]) == pytest.approx(STANDARD_GRAVITY, abs=0.1)
    assert np.abs(np.mean(a.gyro, axis=0)).max() < 0.01
    # white noise: per-sample sd = N * sqrt(rate) on the gyro (GM is small at this rate)
    n = unit.gyroscope.white_noise_density[0]  # type: ignore[union-attr]
    assert np.std(np.diff(a.gyro[:, 0])) / math.sqrt(2) == pytest.approx(
        n * math.sqrt(50), rel=0.05
    )
    units = [preset_unit(f"u{i}", "accel-only") for i in range(2)]
    first = next(static_chunks(units[0], duration_s=10, rate_hz=10, seed=0, unit_index=0))
    second = next(static_chunks(units[1], duration_s=10, rate_hz=10, seed=0, unit_index=1))
    assert first.gyro is None and not np.array_equal(first.accel, second.accel)


def test_truth_folds_quantization_into_white_noise() -> None:
    unit = preset_unit("q", "adxl335", adc_bits=10)
    truth = static_truth(unit, rate_hz=100.0)
    lsb = unit.accelerometer.lsb
    assert lsb is not None
    n = unit.accelerometer.white_noise_density[0]
    expected = math.sqrt(n**2 + lsb**2 / 1200.0)
    assert truth.accelerometer["x"].white_noise_density == pytest.approx(expected)
    assert truth.accelerometer["x"].bias_instability is None
    assert "bias_instability" in truth.accelerometer["x"].absent


def test_cli_writes_logs_and_truth(tmp_path: Path, cli_runner) -> None:  # type: ignore[no-untyped-def]
    from commands.main import cli

    out = tmp_path / "static"
    args = ["simulate", "static", "--hours", "0.02", "--rate", "20", "--units", "imu0,imu1"]
    args += ["--seed", "3", "-o", str(out), "--format", "parquet"]
    result = cli_runner.invoke(cli, args)
    assert result.exit_code == 0, result.output + result.stderr
    log = read_log(out / "imu1.parquet")
    assert log.n_samples == 1440 and log.has_gyro
    truth = read_noise(out / "imu1.truth.yaml")
    assert truth.unit == "imu1"
    assert truth.gyroscope is not None
    gm = truth.gyroscope["z"].gauss_markov
    assert gm is not None and gm.tau_c == 200.0 and gm.beta == pytest.approx(1 / 200.0)
    assert truth.source is not None and truth.source["samples"] == 1440
    # no overwrite without --force, nothing changed
    again = cli_runner.invoke(cli, args)
    assert again.exit_code == 1 and "exists already" in again.stderr
    assert cli_runner.invoke(cli, [*args, "--force"]).exit_code == 0
    bad = cli_runner.invoke(cli, ["simulate", "static", "--units", "a,a", "-o", str(out)])
    assert bad.exit_code == 2
