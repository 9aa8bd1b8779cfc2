"""Many logs at once (imucal.batch): worker processes and Dask give the serial results."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from commands.main import cli
from imucal.batch import AnalysisJob, analyse_file, run_jobs, run_jobs_dask
from imucal.errors import LogError
from imucal.io.logs import ImuLog, write_log
from imucal.noise.analysis import UnitAnalysis
from imucal.simulate.static import preset_unit, simulate_static

RATE = 20.0


def _logs(folder: Path, count: int = 3, hours: float = 0.25) -> list[Path]:
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for k in range(count):
        unit = preset_unit(f"imu{k}", "adxl335")
        sim = simulate_static(unit, duration_s=hours * 3600, rate_hz=RATE, seed=10 + k)
        path = folder / f"imu{k}.parquet"
        write_log(path, ImuLog(unit=f"imu{k}", t_ns=sim.t_ns, accel=sim.accel, gyro=sim.gyro))
        paths.append(path)
    return paths


def _same_analysis(a: UnitAnalysis | None, b: UnitAnalysis | None) -> None:
    assert a is not None and b is not None
    assert sorted(a.sensors) == sorted(b.sensors) == ["accelerometer", "gyroscope"]
    for name, sensor in a.sensors.items():
        np.testing.assert_array_equal(sensor.allan.adev, b.sensors[name].allan.adev)
        np.testing.assert_array_equal(sensor.allan.ci_low, b.sensors[name].allan.ci_low)
    assert a.noise == b.noise


def test_allan_jobs_writes_the_bytes_of_a_serial_run(tmp_path: Path, cli_runner) -> None:  # type: ignore[no-untyped-def]
    paths = _logs(tmp_path / "logs")
    outputs = {}
    for jobs in (1, 2):
        out = tmp_path / f"jobs{jobs}"
        args = ["allan", *map(str, paths), "-o", str(out), "--kalibr", str(out / "k")]
        result = cli_runner.invoke(cli, [*args, "--jobs", str(jobs)])
        assert result.exit_code == 0, result.output + result.stderr
        outputs[jobs] = {p.relative_to(out): p.read_bytes() for p in out.rglob("*.yaml")}
    assert len(outputs[1]) == 6
    assert outputs[2] == outputs[1]


def test_allan_jobs_refuses_a_bad_log_and_writes_nothing(tmp_path: Path, cli_runner) -> None:  # type: ignore[no-untyped-def]
    paths = _logs(tmp_path / "logs", count=2, hours=0.1)
    bad = tmp_path / "logs" / "imu9.csv"
    bad.write_text("#timestamp [ns],w_RS_S_x [rad s^-1]\n1,abc\n")
    out = tmp_path / "out"
    args = ["allan", *map(str, [*paths, bad]), "-o", str(out), "--jobs", "3"]
    result = cli_runner.invoke(cli, args)
    assert result.exit_code == 1
    assert "imu9.csv" in result.stderr
    assert "Traceback" not in result.output + result.stderr
    assert not out.exists()


def test_info_jobs_prints_what_a_serial_run_prints(tmp_path: Path, cli_runner) -> None:  # type: ignore[no-untyped-def]
    paths = _logs(tmp_path / "logs", count=2, hours=0.05)
    missing = tmp_path / "logs" / "none.csv"
    runs = [
        cli_runner.invoke(cli, ["info", *map(str, [paths[0], missing, paths[1]]), "--jobs", j])
        for j in ("1", "2")
    ]
    assert runs[0].exit_code == runs[1].exit_code == 1
    assert runs[0].output == runs[1].output
    assert runs[0].stderr == runs[1].stderr
    assert "none.csv" in runs[1].stderr


_MULTIPOS = Path(__file__).resolve().parents[1] / "sample_logs" / "multipos"


def _align_args(logs: list[Path]) -> list[str]:
    return [
        "align",
        *map(str, logs),
        "--body",
        "rod1=imu0,imu1",
        "--body",
        "rod2=imu2,imu3",
    ]


def test_align_jobs_writes_the_bytes_of_a_serial_run(tmp_path: Path, cli_runner) -> None:  # type: ignore[no-untyped-def]
    """The sample's two bodies on two processes: the same file, figures and summary."""
    logs = [_MULTIPOS / "rod1" / "imu0.csv.gz", _MULTIPOS / "rod1" / "imu1.csv.gz"]
    logs += [_MULTIPOS / "rod2" / "imu2.csv.gz", _MULTIPOS / "rod2" / "imu3.csv.gz"]
    runs = {}
    for jobs in (1, 2):
        out = tmp_path / f"jobs{jobs}"
        args = [*_align_args(logs), "-o", str(out / "cal.yaml"), "--plot", str(out / "plots")]
        runs[jobs] = cli_runner.invoke(cli, [*args, "--jobs", str(jobs)])
        assert runs[jobs].exit_code == 0, runs[jobs].output + runs[jobs].stderr
    files = {
        jobs: {
            p.relative_to(tmp_path / f"jobs{jobs}"): p.read_bytes()
            for p in (tmp_path / f"jobs{jobs}").rglob("*.*")
        }
        for jobs in (1, 2)
    }
    assert len(files[1]) == 7  # the calibration and six figures
    assert files[2] == files[1]
    assert runs[2].stdout == runs[1].stdout
    assert "calibrating 2 bodies on 2 processes" in runs[2].stderr


def test_align_jobs_refuses_a_body_as_a_serial_run_does(tmp_path: Path, cli_runner) -> None:  # type: ignore[no-untyped-def]
    """A body whose log holds no poses stops both runs with the same message, and
    nothing is written."""
    import gzip

    with gzip.open(_MULTIPOS / "rod2" / "imu3.csv.gz", "rt") as fh:
        lines = fh.read().splitlines()
    short = tmp_path / "imu3.csv"
    short.write_text("\n".join(lines[:1500]) + "\n")  # the initial rest only
    logs = [_MULTIPOS / "rod1" / "imu0.csv.gz", _MULTIPOS / "rod1" / "imu1.csv.gz"]
    logs += [_MULTIPOS / "rod2" / "imu2.csv.gz", short]
    messages = []
    for jobs in (1, 2):
        out = tmp_path / f"cal{jobs}.yaml"
        result = cli_runner.invoke(cli, [*_align_args(logs), "-o", str(out), "--jobs", str(jobs)])
        assert result.exit_code == 1, result.output + result.stderr
        assert "Traceback" not in result.output + result.stderr
        assert not out.exists()
        messages.append([line for line in result.stderr.splitlines() if "Error" in line])
    assert messages[0] == messages[1] != []
    assert "imu2: found 1 static poses" in messages[1][0]


def test_run_jobs_keeps_input_order_and_returns_errors(tmp_path: Path) -> None:
    paths = _logs(tmp_path, count=2, hours=0.1)
    items = [AnalysisJob(paths[1]), AnalysisJob(tmp_path / "absent.csv"), AnalysisJob(paths[0])]
    seen: list[int] = []
    outcomes = run_jobs(analyse_file, items, jobs=2, done=lambda k, _: seen.append(k))
    assert sorted(seen) == [0, 1, 2]
    assert outcomes[0].value is not None and outcomes[0].value.unit == "imu1"
    assert outcomes[2].value is not None and outcomes[2].value.unit == "imu0"
    assert outcomes[1].value is None and isinstance(outcomes[1].error, LogError)
    assert "absent.csv" in str(outcomes[1].error)
    with pytest.raises(ValueError, match="jobs"):
        run_jobs(analyse_file, items, jobs=0)


@pytest.mark.parametrize("scheduler", ["threads", "sync"])
def test_dask_local_scheduler_gives_the_serial_analyses(tmp_path: Path, scheduler: str) -> None:
    pytest.importorskip("dask")
    paths = _logs(tmp_path, count=2, hours=0.1)
    serial = run_jobs(analyse_file, paths, jobs=1)
    on_dask = run_jobs_dask(analyse_file, paths, scheduler=scheduler)
    assert len(on_dask) == 2
    for a, b in zip(serial, on_dask, strict=True):
        assert a.error is None and b.error is None
        _same_analysis(a.value, b.value)


def test_dask_calibrates_bodies_as_the_serial_run() -> None:
    """``calibrate_body_files`` on dask's local scheduler: the serial calibration."""
    pytest.importorskip("dask")
    from imucal.batch import BodyCalibrationJob, calibrate_body_files
    from imucal.calibration.settings import AlignSettings

    jobs = [
        BodyCalibrationJob(
            body,
            tuple(_MULTIPOS / body / f"{u}.csv.gz" for u in units),
            units,
            AlignSettings(),
        )
        for body, units in (("rod1", ("imu0", "imu1")), ("rod2", ("imu2", "imu3")))
    ]
    serial = run_jobs(calibrate_body_files, jobs, jobs=1)
    on_dask = run_jobs_dask(calibrate_body_files, jobs, scheduler="threads")
    for a, b in zip(serial, on_dask, strict=True):
        assert a.value is not None and b.value is not None
        for unit, result in a.value.units.items():
            other = b.value.units[unit]
            np.testing.assert_array_equal(
                result.accel.correction.matrix, other.accel.correction.matrix
            )
            np.testing.assert_array_equal(result.accel.correction.bias, other.accel.correction.bias)
        for unit, fit in a.value.body.alignments.items():
            np.testing.assert_array_equal(fit.matrix, b.value.body.alignments[unit].matrix)
