"""``imucal allan``: outputs, several logs, Kalibr file, every refusal (exit 1, no output)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from commands.main import cli
from imucal.io.logs import ImuLog, write_log
from imucal.noise.files import read_noise, read_noise_folder
from imucal.simulate.static import preset_unit, simulate_static

RATE = 50.0


def _log(path: Path, *, hours: float = 0.5, seed: int = 0, kind: str = "adxl335") -> ImuLog:
    unit = preset_unit(path.stem, kind)  # type: ignore[arg-type]
    sim = simulate_static(unit, duration_s=hours * 3600, rate_hz=RATE, seed=seed)
    return ImuLog(unit=path.stem, t_ns=sim.t_ns, accel=sim.accel, gyro=sim.gyro)


def _write(path: Path, log: ImuLog) -> Path:
    write_log(path, log)
    return path


def _run(cli_runner, args: list[str]):  # type: ignore[no-untyped-def]
    return cli_runner.invoke(cli, ["allan", *[str(a) for a in args]])


def test_one_log_all_outputs(tmp_path: Path, cli_runner) -> None:  # type: ignore[no-untyped-def]
    log = _write(tmp_path / "imu0.parquet", _log(tmp_path / "imu0.parquet"))
    out, png, kal = tmp_path / "noise.yaml", tmp_path / "adev.png", tmp_path / "imu.yaml"
    result = _run(cli_runner, [log, "-o", out, "--plot", png, "--kalibr", kal])
    assert result.exit_code == 0, result.stderr
    assert "imu0" in result.stdout and "wrote" in result.stderr
    noise = read_noise(out)
    assert noise.unit == "imu0" and noise.gyroscope is not None
    true_n = preset_unit("imu0").gyroscope.white_noise_density[0]  # type: ignore[union-attr]
    assert noise.gyroscope["x"].white_noise_density == pytest.approx(true_n, rel=0.03)
    data = yaml.safe_load(out.read_text())
    axis = data["accelerometer"]["z"]
    assert len(axis["allan"]["tau_s"]) == len(axis["allan"]["adev"]) >= 10
    assert axis["uncertainty"]["level"] == "1 sigma"
    assert data["source"]["samples"] == 90_000
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    text = kal.read_text()
    kalibr = yaml.safe_load(text)
    assert set(kalibr) == {
        "accelerometer_noise_density",
        "accelerometer_random_walk",
        "gyroscope_noise_density",
        "gyroscope_random_walk",
        "rostopic",
        "update_rate",
    }
    assert kalibr["update_rate"] == RATE and kalibr["rostopic"] == "/imu0"
    # continuous density: the largest axis (accelerometer z of the ADXL335: 300 ug/sqrt(Hz))
    assert kalibr["accelerometer_noise_density"] == pytest.approx(300e-6 * 9.80665, rel=0.03)
    assert "largest value" in text
    # never the bias instability under a random-walk key
    for sensor in ("accelerometer", "gyroscope"):
        b = [data[sensor][a]["bias_instability"] for a in "xyz"]
        assert all(v is None or v != kalibr[f"{sensor}_random_walk"] for v in b)
    again = _run(cli_runner, [log, "-o", out])
    assert again.exit_code == 1 and "exists already" in again.stderr
    assert (
        _run(
            cli_runner, [log, "-o", out, "--force", "--taus", "dense", "--per-decade", "10"]
        ).exit_code
        == 0
    )


def test_several_logs_into_folder(tmp_path: Path, cli_runner) -> None:  # type: ignore[no-untyped-def]
    logs = [
        _write(tmp_path / f"imu{i}.csv", _log(tmp_path / f"imu{i}.csv", hours=0.2, seed=i))
        for i in range(2)
    ]
    acc = _write(tmp_path / "acc.csv", _log(tmp_path / "acc.csv", hours=0.2, kind="accel-only"))
    out = tmp_path / "noise"
    result = _run(cli_runner, [*logs, acc, "-o", out, "--plot", out])
    assert result.exit_code == 0, result.stderr
    units = read_noise_folder(out)
    assert sorted(units) == ["acc", "imu0", "imu1"]
    assert units["acc"].gyroscope is None
    assert (out / "imu1.png").exists() and (out / "acc.png").exists()
    # Kalibr needs a gyroscope: refused before anything is written
    out2 = tmp_path / "noise2"
    refused = _run(cli_runner, [logs[0], acc, "-o", out2, "--kalibr", out2])
    assert refused.exit_code == 1 and "needs a gyroscope" in refused.stderr
    assert not out2.exists()
    assert _run(cli_runner, [logs[0], logs[1], "--unit", "x", "-o", out2]).exit_code == 2


def test_tau_list_and_too_short(tmp_path: Path, cli_runner) -> None:  # type: ignore[no-untyped-def]
    log = _write(tmp_path / "imu0.csv", _log(tmp_path / "imu0.csv", hours=0.05))  # 180 s
    out = tmp_path / "n.yaml"
    too_long = _run(cli_runner, [log, "-o", out, "--taus", "1,10,100"])
    assert too_long.exit_code == 1
    assert "tau 100 s needs a record of at least 400 s" in too_long.stderr
    assert not out.exists()
    ok = _run(cli_runner, [log, "-o", out, "--taus", "0.02,0.1,0.5,1,2,5,10,20,40"])
    assert ok.exit_code == 0, ok.stderr
    assert yaml.safe_load(out.read_text())["gyroscope"]["x"]["allan"]["tau_s"][-1] == 40.0
    short = _write(tmp_path / "short.csv", _log(tmp_path / "short.csv", hours=0.0005))
    refused = _run(cli_runner, [short, "-o", tmp_path / "s.yaml"])
    assert refused.exit_code == 1 and "need at least" in refused.stderr
    assert _run(cli_runner, [log, "-o", out, "--taus", "fast"]).exit_code == 2


def test_gaps_refused_or_pooled(tmp_path: Path, cli_runner) -> None:  # type: ignore[no-untyped-def]
    log = _log(tmp_path / "imu0.csv", hours=0.3)
    keep = np.ones(log.n_samples, dtype=bool)
    keep[20_000:20_500] = False  # a 10-s hole
    gappy = ImuLog("imu0", log.t_ns[keep], log.accel[keep], log.gyro[keep])  # type: ignore[index]
    path = _write(tmp_path / "imu0.csv", gappy)
    out = tmp_path / "n.yaml"
    refused = _run(cli_runner, [path, "-o", out])
    assert refused.exit_code == 1 and "gap" in refused.stderr and "imu0.csv" in refused.stderr
    assert not out.exists()
    pooled = _run(cli_runner, [path, "-o", out, "--allow-gaps"])
    assert pooled.exit_code == 0, pooled.stderr
    assert "2 segments pooled" in pooled.stderr
    assert yaml.safe_load(out.read_text())["source"]["segments"] == 2


def test_nan_refused(tmp_path: Path, cli_runner) -> None:  # type: ignore[no-untyped-def]
    path = _write(tmp_path / "imu0.csv", _log(tmp_path / "imu0.csv", hours=0.05))
    lines = path.read_text().splitlines()
    cells = lines[100].split(",")
    cells[3] = "nan"
    lines[100] = ",".join(cells)
    path.write_text("\n".join(lines) + "\n")
    result = _run(cli_runner, [path, "-o", tmp_path / "n.yaml"])
    assert result.exit_code == 1 and "line 101" in result.stderr
    assert not (tmp_path / "n.yaml").exists()


def test_motion_refused_with_time_span(tmp_path: Path, cli_runner) -> None:  # type: ignore[no-untyped-def]
    log = _log(tmp_path / "imu0.csv", hours=0.3)
    gyro = log.gyro.copy()  # type: ignore[union-attr]
    accel = log.accel.copy()
    t = log.t_s
    turn = (t >= 600.0) & (t < 604.0)  # a 90-degree turn about x in 4 s
    rate = math.radians(90.0) / 4.0
    gyro[turn, 0] += rate
    angle = np.clip((t - 600.0) / 4.0, 0.0, 1.0) * math.radians(90.0)
    g = 9.80665
    accel[:, 1] += g * np.sin(angle)
    accel[:, 2] += g * (np.cos(angle) - 1.0)
    moved = ImuLog("imu0", log.t_ns, accel, gyro)
    path = _write(tmp_path / "imu0.parquet", moved)
    result = _run(cli_runner, [path, "-o", tmp_path / "n.yaml"])
    assert result.exit_code == 1
    assert "not static" in result.stderr and "600.0 s" in result.stderr
    assert not (tmp_path / "n.yaml").exists()


def test_saturation_refused(tmp_path: Path, cli_runner) -> None:  # type: ignore[no-untyped-def]
    log = _log(tmp_path / "imu0.csv", hours=0.1)
    accel = log.accel.copy()
    top = 3 * 9.80665
    accel[5000:5010, 2] = top  # clipped at +3 g for 10 samples (a knock)
    path = _write(tmp_path / "imu0.parquet", ImuLog("imu0", log.t_ns, accel, log.gyro))
    result = _run(cli_runner, [path, "-o", tmp_path / "n.yaml"])
    assert result.exit_code == 1
    assert "accelerometer saturates" in result.stderr and "100.000 s" in result.stderr
    assert not (tmp_path / "n.yaml").exists()


def test_numpy_arrays_without_huge_pages(tmp_path: Path, cli_runner, monkeypatch) -> None:  # type: ignore[no-untyped-def]
    """The command keeps numpy's large arrays off transparent huge pages, in its process
    and, through the environment numpy reads at import, in its --jobs workers."""
    import os

    try:
        from numpy._core import multiarray
    except ImportError:  # numpy < 2
        from numpy.core import multiarray  # type: ignore[no-redef]

    log = _write(tmp_path / "imu0.csv", _log(tmp_path, hours=0.2))
    monkeypatch.delenv("NUMPY_MADVISE_HUGEPAGE", raising=False)  # restored afterwards
    was = multiarray._get_madvise_hugepage()
    try:
        multiarray._set_madvise_hugepage(True)
        result = _run(cli_runner, [str(log), "-o", str(tmp_path / "a.yaml")])
        assert result.exit_code == 0, result.output
        assert not multiarray._get_madvise_hugepage()
        assert os.environ["NUMPY_MADVISE_HUGEPAGE"] == "0"
    finally:
        multiarray._set_madvise_hugepage(was)


def test_a_users_huge_page_setting_is_kept(monkeypatch) -> None:  # type: ignore[no-untyped-def]
    import os

    from imucal.runtime import without_huge_pages

    monkeypatch.setenv("NUMPY_MADVISE_HUGEPAGE", "1")
    assert without_huge_pages() is False
    assert os.environ["NUMPY_MADVISE_HUGEPAGE"] == "1"
