"""``imucal info``: summary content, exit codes, messages."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from commands.main import cli
from imucal.io.logs import ImuLog, write_log

T0 = 1403636579758555392


def make_log(path: Path, *, n: int = 1000, rate_hz: float = 100.0, gyro: bool = True) -> ImuLog:
    rng = np.random.default_rng(5)
    t = T0 + np.arange(n, dtype=np.int64) * round(1e9 / rate_hz)
    accel = rng.normal(0, 0.02, (n, 3)) + np.array([0.0, 0.0, 9.81])
    log = ImuLog(
        path.stem,
        t,
        accel,
        rng.normal(0, 0.01, (n, 3)) if gyro else None,
        np.full(n, 25.0) + rng.normal(0, 0.1, n),
    )
    write_log(path, log)
    return log


def invoke(runner: Any, *args: str) -> Any:
    return runner.invoke(cli, ["info", *args])


def test_summary_of_a_good_log(cli_runner: Any, tmp_path: Path) -> None:
    log = make_log(tmp_path / "imu0.csv")
    result = invoke(cli_runner, str(tmp_path / "imu0.csv"))
    assert result.exit_code == 0, result.output
    out = result.stdout
    assert "gyroscope x,y,z [rad/s]; accelerometer x,y,z [m/s^2]; temperature [degC]" in out
    assert "samples    1 000" in out
    assert "duration   9.990 s (0:00:09.990)" in out
    assert "rate       100 Hz (median interval 10 ms)" in out
    assert "gaps       none" in out
    line = next(ln for ln in out.splitlines() if ln.strip().startswith("accel z"))
    cells = line.split()
    assert float(cells[3]) == pytest.approx(log.accel[:, 2].min(), rel=1e-5)
    assert float(cells[4]) == pytest.approx(log.accel[:, 2].max(), rel=1e-5)
    assert cells[-1] == "-"
    assert result.stderr == ""


def test_several_logs_one_bad(cli_runner: Any, tmp_path: Path) -> None:
    make_log(tmp_path / "a.parquet", gyro=False)
    bad = tmp_path / "b.csv"
    make_log(bad)
    lines = bad.read_text().splitlines()
    lines[42] = lines[42].replace(",", ",x", 1)
    bad.write_text("\n".join(lines) + "\n")
    result = invoke(cli_runner, str(tmp_path / "a.parquet"), str(bad))
    assert result.exit_code == 1
    assert "accelerometer x,y,z [m/s^2]" in result.stdout
    assert "gyroscope" not in result.stdout
    assert (
        f"Error: {bad}, line 43: column 'w_RS_S_x [rad s^-1]': expected a number" in result.stderr
    )
    assert "1 of 2 logs cannot be used" in result.stderr


def test_gaps_are_listed_and_fail_unless_allowed(cli_runner: Any, tmp_path: Path) -> None:
    path = tmp_path / "g.csv"
    make_log(path, n=200)
    lines = path.read_text().splitlines()
    del lines[50:53]  # samples 49..51: a 40 ms interval before line 51
    path.write_text("\n".join(lines) + "\n")
    result = invoke(cli_runner, str(path))
    assert result.exit_code == 1
    assert "gaps       1, 0.04 s in all" in result.stdout
    assert "before line 51" in result.stdout
    assert f"{path}, line 51: gap of 0.04 s" in result.stderr
    ok = invoke(cli_runner, str(path), "--allow-gaps")
    assert ok.exit_code == 0
    assert "before line 51" in ok.stdout
    loose = invoke(cli_runner, str(path), "--max-gap-factor", "5")
    assert loose.exit_code == 0
    assert "gaps       none" in loose.stdout


def test_saturation_is_reported(cli_runner: Any, tmp_path: Path) -> None:
    n = 2000
    t = T0 + np.arange(n, dtype=np.int64) * 10_000_000
    phase = np.linspace(0, 8 * np.pi, n)
    accel = np.column_stack(
        [np.clip(40 * np.sin(phase), -29.43, 29.43), np.zeros(n), np.full(n, 9.8)]
    )
    accel[:, 1] = np.random.default_rng(0).normal(0, 0.1, n)
    write_log(tmp_path / "sat.csv", ImuLog("sat", t, accel))
    result = invoke(cli_runner, str(tmp_path / "sat.csv"))
    assert result.exit_code == 0
    x_line = next(ln for ln in result.stdout.splitlines() if ln.strip().startswith("accel x"))
    expected = 100 * np.mean(np.abs(40 * np.sin(phase)) >= 29.43)
    assert float(x_line.split()[-3]) == pytest.approx(expected, rel=0.02)
    y_line = next(ln for ln in result.stdout.splitlines() if ln.strip().startswith("accel y"))
    assert y_line.split()[-1] == "-"
    assert "accel saturates first at sample" in result.stdout
    ranged = invoke(cli_runner, str(tmp_path / "sat.csv"), "--accel-range", "9.7")
    z_line = next(ln for ln in ranged.stdout.splitlines() if ln.strip().startswith("accel z"))
    assert "100 %" in z_line


def test_layout_options_reach_the_reader(cli_runner: Any, tmp_path: Path) -> None:
    path = tmp_path / "plain.txt"
    path.write_text("# t ax ay az\nt ax ay az\n0 0 0 1\n0.01 0 0 1\n0.02 0 0 1.5\n")
    result = invoke(cli_runner, str(path))
    assert result.exit_code == 1
    assert "columns found" in result.stderr
    assert "--time-column" in result.stderr
    result = invoke(
        cli_runner,
        str(path),
        "--comment", "#",
        "--delimiter", "whitespace",
        "--time-column", "t",
        "--accel-columns", "ax,ay,az",
        "--time-unit", "s",
        "--accel-unit", "g",
    )  # fmt: skip
    assert result.exit_code == 0, result.stderr
    assert "accelerometer x,y,z [m/s^2]" in result.stdout
    assert "14.71" in result.stdout  # 1.5 g
    assert "note: accelerometer converted from g" in result.stdout


def test_usage_errors_exit_2(cli_runner: Any, tmp_path: Path) -> None:
    make_log(tmp_path / "a.csv", n=10)
    assert invoke(cli_runner).exit_code == 2
    assert invoke(cli_runner, str(tmp_path / "a.csv"), "--gyro-unit", "rpm").exit_code == 2
    assert invoke(cli_runner, str(tmp_path / "a.csv"), "--time-unit", "hours").exit_code == 2
    result = invoke(cli_runner, str(tmp_path / "a.csv"), "--accel-columns", "a,b")
    assert result.exit_code == 2
    assert "three comma-separated" in result.output


def test_missing_file_exits_1(cli_runner: Any, tmp_path: Path) -> None:
    result = invoke(cli_runner, str(tmp_path / "none.csv"))
    assert result.exit_code == 1
    assert "none.csv: no such file" in result.stderr


def test_help_lists_the_layout_options(cli_runner: Any) -> None:
    result = invoke(cli_runner, "--help")
    assert result.exit_code == 0
    for option in ("--time-unit", "--gyro-unit", "--accel-unit", "--delimiter", "--comment",
                   "--skip-rows", "--topic", "--time-source", "--allow-gaps"):  # fmt: skip
        assert option in result.output


def test_bag_with_topic_and_record_time(cli_runner: Any, tmp_path: Path) -> None:
    from test_io_bags import write_bag

    folder = tmp_path / "bag"
    write_bag(folder, ros1=False, topics=("/imu0", "/imu1"))
    result = invoke(cli_runner, str(folder))
    assert result.exit_code == 1
    assert "several Imu topics (/imu0, /imu1)" in result.stderr
    result = invoke(cli_runner, str(folder), "--topic", "/imu1", "--time-source", "record")
    assert result.exit_code == 0, result.stderr
    assert "rate       200 Hz" in result.stdout
    assert "note: ROS bag topic /imu1, record time" in result.stdout
