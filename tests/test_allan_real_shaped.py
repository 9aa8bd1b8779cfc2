"""``imucal allan`` on real-shaped data: full-precision curves, 1 Hz series, the physics
of the static check, a single series that is not an IMU channel, units checked.

Truths: the NBS14 1000-point set (NIST SP 1065 pp. 107-108) and ``allantools.oadev``
on the same samples (an independent implementation); simulated static logs with a
known turn or tilt inserted at a known time.
"""

from __future__ import annotations

import math
from pathlib import Path

import allantools
import numpy as np
import pytest
import yaml
from real_data import real_imu_logs

from commands.main import cli
from imucal.io.logs import ImuLog, write_log
from imucal.noise.adev import allan_deviation
from imucal.noise.analysis import find_motion, motion_window
from imucal.simulate.static import preset_unit, simulate_static

NBS14_1000_OADEV = {1: 2.922319e-01, 10: 9.159953e-02, 100: 3.241343e-02}


def nbs14_1000() -> list[float]:
    """NBS14 1000-point frequency set (Lehmer generator n' = 16807 n mod 2^31 - 1)."""
    n = [1234567890]
    for _ in range(999):
        n.append((16807 * n[-1]) % 2147483647)
    return [v / 2147483647.0 for v in n]


def _series_csv(path: Path, values: list[float], rate_hz: float = 1.0) -> Path:
    """A plain text series (time in s, the series repeated in three columns)."""
    lines = ["t_s,y1,y2,y3"]
    lines += [f"{i / rate_hz!r},{v!r},{v!r},{v!r}" for i, v in enumerate(values)]
    path.write_text("\n".join(lines) + "\n")
    return path


SERIES_OPTIONS = [
    "--time-column", "t_s", "--time-unit", "s", "--accel-columns", "y1,y2,y3",
    "--assume-static", "--assume-units",
]  # fmt: skip


def test_series_curve_written_at_full_precision(tmp_path: Path, cli_runner) -> None:  # type: ignore[no-untyped-def]
    """A 1 Hz clock-style series: the written curve reads back to the computed doubles and
    matches allantools and the published NBS14 values."""
    values = nbs14_1000()
    log = _series_csv(tmp_path / "nbs14.csv", values)
    out = tmp_path / "nbs14.yaml"
    taus = "1,2,4,8,10,16,32,64,100,128,250"
    result = cli_runner.invoke(
        cli, ["allan", str(log), "-o", str(out), "--taus", taus, *SERIES_OPTIONS]
    )
    assert result.exit_code == 0, result.output
    data = yaml.safe_load(out.read_text())
    curve = data["accelerometer"]["x"]["allan"]
    tau = np.array(curve["tau_s"])
    written = np.array(curve["adev"])
    # bit-exact round trip of the in-memory computation
    direct = allan_deviation(np.array(values), 1.0, [float(t) for t in taus.split(",")])
    assert np.array_equal(written, direct.adev[:, 0])
    assert np.array_equal(np.array(curve["edf"]), direct.edf[:, 0])
    assert np.array_equal(np.array(curve["ci_low"]), direct.ci_low[:, 0])
    # against an independent implementation, 1e-9 relative
    _, ref, _, _ = allantools.oadev(np.array(values), rate=1.0, data_type="freq", taus=tau)
    assert np.max(np.abs(written / np.asarray(ref) - 1.0)) < 1e-9
    for t, published in NBS14_1000_OADEV.items():
        assert written[list(tau).index(float(t))] == pytest.approx(published, rel=1e-6)
    # the fit numbers too are written unrounded (more than 6 significant digits)
    n = data["accelerometer"]["x"]["white_noise_density"]
    assert isinstance(n, float) and len(repr(n).replace("0.", "").lstrip("0")) > 7
    # both skipped checks are said, in the file and on stderr
    warnings = " ".join(data["warnings"])
    assert "--assume-static" in warnings and "units not checked" in warnings
    assert "static check skipped" in result.stderr


def test_series_refused_without_the_assume_options(tmp_path: Path, cli_runner) -> None:  # type: ignore[no-untyped-def]
    log = _series_csv(tmp_path / "nbs14.csv", nbs14_1000())
    out = tmp_path / "x.yaml"
    base = ["allan", str(log), "-o", str(out), *SERIES_OPTIONS[:6]]
    result = cli_runner.invoke(cli, base)
    assert result.exit_code == 1
    assert "not gravity" in result.stderr and "--assume-units" in result.stderr
    assert not out.exists()


def _static_1hz(hours: float = 6.0, seed: int = 1) -> ImuLog:
    sim = simulate_static(preset_unit("a"), duration_s=hours * 3600, rate_hz=1.0, seed=seed)
    return ImuLog(unit="a", t_ns=sim.t_ns, accel=sim.accel, gyro=sim.gyro)


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_static_check_at_1hz_passes_a_resting_unit(seed: int) -> None:
    """A 1 Hz ADXL335/LY510 log at rest (white noise, Gauss-Markov drift, random walk)."""
    assert motion_window(1.0) == 10 and motion_window(100.0) == 100
    assert find_motion(_static_1hz(seed=seed)) == []


def test_static_check_at_1hz_finds_a_slow_turn_and_a_tilt() -> None:
    """A 5 deg turn over 20 s (0.25 deg/s, beneath the old 0.2 deg/s-per-1 s-window rule's
    reach at 1 Hz) and a lasting 3 deg tilt are found where they are."""
    log = _static_1hz()
    gyro = log.gyro.copy()  # type: ignore[union-attr]
    gyro[10_000:10_020, 2] += math.radians(5.0) / 20.0
    turned = ImuLog(unit="a", t_ns=log.t_ns, accel=log.accel, gyro=gyro)
    spans = find_motion(turned)
    assert len(spans) == 1 and "angular rate" in spans[0].what
    assert spans[0].start_s <= 10_000.0 and spans[0].end_s >= 10_019.0
    assert spans[0].end_s - spans[0].start_s < 40.0
    accel = log.accel.copy()
    accel[15_000:, 0] += 9.80665 * math.sin(math.radians(3.0))
    tilted = ImuLog(unit="a", t_ns=log.t_ns, accel=accel, gyro=log.gyro)
    spans = find_motion(tilted)
    assert spans and "gravity direction" in spans[0].what
    assert any(abs(s.start_s - 15_000.0) < 10.0 and s.end_s > 21_000.0 for s in spans)


def test_assume_static_accepts_a_moving_log_with_a_warning(tmp_path: Path, cli_runner) -> None:  # type: ignore[no-untyped-def]
    log = _static_1hz(hours=3.0)
    gyro = log.gyro.copy()  # type: ignore[union-attr]
    gyro[5_000:5_020, 0] += math.radians(90.0) / 20.0
    path = tmp_path / "imu0.csv"
    write_log(path, ImuLog(unit="imu0", t_ns=log.t_ns, accel=log.accel, gyro=gyro))
    out = tmp_path / "imu0.yaml"
    refused = cli_runner.invoke(cli, ["allan", str(path), "-o", str(out)])
    assert refused.exit_code == 1 and "not static" in refused.stderr
    assert "5000.0 s" in refused.stderr and "--assume-static" in refused.stderr
    assert not out.exists()
    kept = cli_runner.invoke(cli, ["allan", str(path), "-o", str(out), "--assume-static"])
    assert kept.exit_code == 0, kept.output
    assert "static check skipped" in kept.stderr
    assert any("--assume-static" in w for w in yaml.safe_load(out.read_text())["warnings"])
    static = tmp_path / "imu1.csv"
    write_log(static, ImuLog(unit="imu1", t_ns=log.t_ns, accel=log.accel, gyro=log.gyro))
    plain = cli_runner.invoke(cli, ["allan", str(static), "-o", str(tmp_path / "imu1.yaml")])
    assert plain.exit_code == 0, plain.output
    assert "warnings" not in yaml.safe_load((tmp_path / "imu1.yaml").read_text())


REPO = Path(__file__).resolve().parents[1]
REAL_LOGS = real_imu_logs()
STATIC_SAMPLES = sorted((REPO / "sample_logs" / "static").glob("imu*.csv.gz"))


@pytest.mark.parametrize("path", REAL_LOGS, ids=lambda p: f"{p.parent.parent.name}/{p.name}")
def test_real_moving_units_are_not_taken_for_static(path: Path) -> None:
    """The TCMA robot arm moves slowly from its first sample and the pendulum swings: a
    check whose scale came only from the record itself would accept the arm (its rate
    departs everywhere); the drift allowance is capped by the white noise."""
    from imucal.io.readers import read_log

    assert find_motion(read_log(path))


@pytest.mark.parametrize("path", STATIC_SAMPLES, ids=lambda p: p.name)
def test_static_sample_logs_pass(path: Path) -> None:
    from imucal.io.readers import read_log

    assert find_motion(read_log(path)) == []


def _series_file(path: Path, values: list[float]) -> Path:
    """The series once, beside its time in s (a clock-style two-column file)."""
    if path.suffix == ".parquet":
        import pyarrow as pa
        import pyarrow.parquet as pq

        t = pa.array(np.arange(len(values), dtype=np.int64) * 1_000_000_000)
        pq.write_table(pa.table({"t_ns": t, "freq": pa.array(values)}), path)
        return path
    path.write_text("t_s,freq\n" + "".join(f"{i},{v!r}\n" for i, v in enumerate(values)))
    return path


@pytest.mark.parametrize("suffix", [".csv", ".parquet"])
def test_single_series_by_column(tmp_path: Path, cli_runner, suffix: str) -> None:  # type: ignore[no-untyped-def]
    """--column: the series given once, one curve and one fit under series:, equal to
    allantools and the published NBS14 values; the IMU checks are not made, and said."""
    values = nbs14_1000()
    log = _series_file(tmp_path / f"nbs14{suffix}", values)
    out, png = tmp_path / "nbs14.yaml", tmp_path / "nbs14.png"
    timing = ["--time-column", "t_s", "--time-unit", "s"] if suffix == ".csv" else [
        "--time-column", "t_ns"]  # fmt: skip
    taus = "1,2,4,8,10,16,32,64,100,128,250"
    args = ["allan", str(log), "--column", "freq", *timing, "--taus", taus]
    result = cli_runner.invoke(cli, [*args, "-o", str(out), "--plot", str(png)])
    assert result.exit_code == 0, result.output
    data = yaml.safe_load(out.read_text())
    assert "accelerometer" not in data and "gyroscope" not in data
    series = data["series"]
    assert series["column"] == "freq" and data["source"]["samples"] == 1000
    written = np.array(series["allan"]["adev"])
    tau = np.array(series["allan"]["tau_s"])
    _, ref, _, _ = allantools.oadev(np.array(values), rate=1.0, data_type="freq", taus=tau)
    assert np.max(np.abs(written / np.asarray(ref) - 1.0)) < 1e-9
    for t, published in NBS14_1000_OADEV.items():
        assert written[list(tau).index(float(t))] == pytest.approx(published, rel=1e-6)
    # white frequency noise of a uniform variate: N = sd = 1/sqrt(12) per sqrt(Hz) at 1 Hz
    assert series["white_noise_density"] == pytest.approx(1.0 / math.sqrt(12.0), rel=0.05)
    assert series["fit"]["adequate"] is True
    # what an exactly right model would reach, beside what this one does
    assert 0.5 < series["fit"]["within_10_percent_expected"] < 1.0
    assert any("not an IMU channel" in w for w in data["warnings"])
    assert not any("accelerometer" in w for w in data["warnings"])
    assert "series freq: N 0.28" in result.stdout
    assert png.stat().st_size > 10_000
    # the same as the three-column workaround, number for number
    three = tmp_path / "three.yaml"
    old = cli_runner.invoke(
        cli,
        ["allan", str(_series_csv(tmp_path / "nbs3.csv", values)), "-o", str(three),
         "--taus", taus, *SERIES_OPTIONS],
    )  # fmt: skip
    assert old.exit_code == 0, old.output
    x = yaml.safe_load(three.read_text())["accelerometer"]["x"]
    assert x["allan"] == series["allan"]
    assert x["white_noise_density"] == series["white_noise_density"]


def _three_slot_series(log, column, *, taus, per_decade, allow_gaps, max_interval_factor, progress):  # type: ignore[no-untyped-def]
    """The path ``--column`` took before it had its own: the series in the three
    accelerometer slots analysed as an IMU log (motion check skipped, units not
    refused), then cut to its first channel."""
    from imucal.io.validation import require_plausible_units
    from imucal.noise.analysis import analyse_log
    from imucal.noise.series import single_series

    analysis = analyse_log(
        log, taus=taus, per_decade=per_decade, allow_gaps=allow_gaps,
        max_interval_factor=max_interval_factor, progress=progress, assume_static=True,
        warnings=require_plausible_units(log, assume_units=True),
    )  # fmt: skip
    return single_series(analysis, column)


@pytest.mark.parametrize(
    ("name", "options"),
    [
        ("nbs14.csv", ["--taus", "1,2,4,8,10,16,32,64,100,128,250"]),
        ("nbs14.parquet", ["--time-column", "t_ns"]),
        ("walk.csv", ["--allow-gaps", "--taus", "dense", "--per-decade", "8"]),
    ],
)
def test_single_series_analysed_once(  # type: ignore[no-untyped-def]
    tmp_path: Path, cli_runner, monkeypatch, name: str, options: list[str]
) -> None:
    """--column analyses the one channel: one deviation of one column, one fit, and the
    file and stdout byte for byte those of the three-slot path it replaced (NBS14 at
    1 Hz, as CSV and Parquet; a white + random-walk series with a gap, pooled)."""
    import imucal.noise.analysis as analysis_module
    import imucal.noise.series as series_module

    if name.startswith("walk"):
        rng = np.random.default_rng(7)
        walk = np.cumsum(rng.normal(size=6000)) * 1e-2 + rng.normal(size=6000)
        values = [float(v) for k, v in enumerate(walk) if not 3000 <= k < 3005]
        log = tmp_path / name
        times = [k for k in range(6000) if not 3000 <= k < 3005]
        log.write_text(
            "t_s,freq\n" + "".join(f"{t},{v!r}\n" for t, v in zip(times, values, strict=True))
        )
    else:
        log = _series_file(tmp_path / name, nbs14_1000())
    timing = ["--time-column", "t_s", "--time-unit", "s"] if name.endswith(".csv") else []
    args = ["allan", str(log), "--column", "freq", *timing, *options]

    with monkeypatch.context() as patch:  # the former path, as the reference
        patch.setattr(series_module, "analyse_series", _three_slot_series)
        before = cli_runner.invoke(cli, [*args, "-o", str(tmp_path / "before.yaml")])
    assert before.exit_code == 0, before.output

    calls: list[tuple[int, ...]] = []
    fits: list[int] = []
    deviation, fit = analysis_module.allan_deviation, analysis_module.fit_noise

    def counted_deviation(samples, *a, **k):  # type: ignore[no-untyped-def]
        calls.append(samples.shape)
        return deviation(samples, *a, **k)

    def counted_fit(*a, **k):  # type: ignore[no-untyped-def]
        fits.append(1)
        return fit(*a, **k)

    monkeypatch.setattr(analysis_module, "allan_deviation", counted_deviation)
    monkeypatch.setattr(analysis_module, "fit_noise", counted_fit)
    after = cli_runner.invoke(cli, [*args, "-o", str(tmp_path / "after.yaml")])
    assert after.exit_code == 0, after.output
    n_rows = 1000 if name.startswith("nbs") else 5995
    assert calls == [(n_rows, 1)] and len(fits) == 1
    assert (tmp_path / "after.yaml").read_bytes() == (tmp_path / "before.yaml").read_bytes()
    assert after.stdout == before.stdout
    assert "series freq" in after.stdout


def test_single_series_refusals(tmp_path: Path, cli_runner) -> None:  # type: ignore[no-untyped-def]
    log = _series_file(tmp_path / "clock.csv", nbs14_1000())
    out = tmp_path / "clock.yaml"
    base = ["allan", str(log), "-o", str(out), "--time-column", "t_s", "--time-unit", "s"]
    both = cli_runner.invoke(cli, [*base, "--column", "freq", "--accel-columns", "a,b,c"])
    assert both.exit_code == 2 and "--column" in both.output
    kalibr = cli_runner.invoke(cli, [*base, "--column", "freq", "--kalibr", str(tmp_path / "k")])
    assert kalibr.exit_code == 2
    missing = cli_runner.invoke(cli, [*base, "--column", "phase"])
    assert missing.exit_code == 1 and "'phase'" in missing.stderr and "freq" in missing.stderr
    assert "Traceback" not in missing.output
    # one column fills the three slots only as a whole: a column named twice is an error
    twice = cli_runner.invoke(cli, [*base, "--accel-columns", "freq,freq,t_s"])
    assert twice.exit_code == 1 and "same column twice" in twice.stderr
    assert not out.exists()
