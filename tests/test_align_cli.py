"""``imucal align`` end to end on simulated logs: outputs, accuracy, and every refusal."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import yaml
from scipy.spatial.transform import Rotation

from commands.main import cli
from imucal.calibration.accelerometer import normal_gravity
from imucal.calibration.files import read_calibration
from imucal.io.logs import ImuLog, write_log
from imucal.io.readers import read_log
from imucal.simulate.multipos import MultiposConfig, simulate_multipos, write_multipos

SHORT = {"initial_rest_s": 12.0, "pose_s": 4.0, "move_s": 2.5}


def _simulate(folder: Path, **changes: object) -> Path:
    config = MultiposConfig(**{"poses": 24, "seed": 7, **SHORT, **changes})  # type: ignore[arg-type]
    write_multipos(simulate_multipos(config), folder, force=True)
    return folder


@pytest.fixture(scope="module")
def logs(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _simulate(tmp_path_factory.mktemp("multipos"))


def _align(cli_runner, folder: Path, out: Path, *extra: str):  # type: ignore[no-untyped-def]
    args = [
        "align",
        str(folder / "imu0.csv"),
        str(folder / "imu1.csv"),
        "--body",
        "rod1=imu0,imu1",
        "-o",
        str(out),
        *extra,
    ]
    return cli_runner.invoke(cli, args)


def test_end_to_end_with_plots(cli_runner, logs: Path, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    out = tmp_path / "cal" / "calibration.yaml"
    result = _align(cli_runner, logs, out, "--plot", str(tmp_path / "plots"))
    assert result.exit_code == 0, result.output + result.stderr
    assert "rod1: A(imu0,imu1) euler_zyx" in result.stdout
    assert "Warning" not in result.stderr
    cal = read_calibration(out)
    truth = read_calibration(logs / "truth.yaml")
    assert list(cal.units) == ["imu0", "imu1"]
    (alignment,) = cal.alignments
    assert (alignment.body, alignment.reference, alignment.unit) == ("rod1", "imu0", "imu1")
    err = Rotation.from_matrix(alignment.matrix @ truth.alignments[0].matrix.T)
    assert np.max(np.abs(err.as_rotvec(degrees=True))) < 0.03
    for unit in ("imu0", "imu1"):
        got, want = cal.units[unit], truth.units[unit]
        assert got.accelerometer is not None and want.accelerometer is not None
        np.testing.assert_allclose(got.accelerometer.matrix, want.accelerometer.matrix, atol=5e-4)
        assert got.gyroscope is not None and want.gyroscope is not None
        np.testing.assert_allclose(got.gyroscope.matrix, want.gyroscope.matrix, atol=3e-3)
        assert got.accelerometer.raw_unit == "m/s^2"
    data = yaml.safe_load(out.read_text())
    assert data["schema"] == "imucal.calibration/1"
    assert data["alignments"][0]["euler_zyx_deg"] == pytest.approx(
        Rotation.from_matrix(alignment.matrix).as_euler("ZYX", degrees=True).tolist()
    )
    assert data["static_poses"]["rod1"]["count"] == 24
    pngs = sorted(p.name for p in (tmp_path / "plots").iterdir())
    assert pngs == [
        "rod1_move_residuals.png",
        "rod1_pose_residuals.png",
        "rod1_static_intervals.png",
    ]
    assert all((tmp_path / "plots" / p).read_bytes()[:4] == b"\x89PNG" for p in pngs)
    again = _align(cli_runner, logs, out)
    assert again.exit_code == 1 and "exists" in again.stderr
    assert _align(cli_runner, logs, out, "--force").exit_code == 0


def test_counts_latitude_and_bias_only(cli_runner, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    folder = _simulate(tmp_path / "counts", adc_bits=12, units=("imu0",), poses=20)
    out = tmp_path / "c.yaml"
    args = [
        "align",
        str(folder / "imu0.csv"),
        "-o",
        str(out),
        "--accel-unit",
        "counts",
        "--gyro-unit",
        "counts",
        "--latitude",
        "46.05",
        "--height",
        "295",
    ]
    result = cli_runner.invoke(cli, args)
    assert result.exit_code == 0, result.stderr
    cal = read_calibration(out)
    acc = cal.units["imu0"].accelerometer
    assert acc is not None and acc.raw_unit == "counts"
    assert acc.extra["gravity_m_s2"] == pytest.approx(normal_gravity(46.05, 295.0))
    assert cal.alignments == []
    # Bias-only gyro needs rad/s: refused for counts, accepted for SI logs.
    refused = cli_runner.invoke(cli, [*args, "--force", "--gyro", "bias"])
    assert refused.exit_code == 1 and "needs a gyro in rad/s" in refused.stderr


def test_fewer_poses_than_recommended_warns(cli_runner, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    folder = _simulate(tmp_path / "few", poses=14, units=("imu0",))
    result = cli_runner.invoke(
        cli, ["align", str(folder / "imu0.csv"), "-o", str(tmp_path / "c.yaml"), "--gyro", "bias"]
    )
    assert result.exit_code == 0, result.stderr
    assert "Warning: imu0: only 14 static poses; 18 or more are recommended" in result.stderr
    gyro = read_calibration(tmp_path / "c.yaml").units["imu0"].gyroscope
    assert gyro is not None and np.array_equal(gyro.matrix, np.eye(3))


def _rewrite(path: Path, **changes: object) -> None:
    log = read_log(path)
    fields = {"unit": log.unit, "t_ns": log.t_ns, "accel": log.accel, "gyro": log.gyro}
    fields.update(changes)
    write_log(path, ImuLog(**fields), force=True)  # type: ignore[arg-type]


def _bad_no_rest(folder: Path) -> tuple[list[str], str]:
    return ["--initial-rest-s", "20"], "no initial rest"


def _bad_few(folder: Path) -> tuple[list[str], str]:
    _simulate(folder, poses=8)
    return [], "found 8 static poses, need at least 12"


def _bad_plane(folder: Path) -> tuple[list[str], str]:
    angles = np.linspace(0, 2 * math.pi, 24, endpoint=False)
    up = np.column_stack([np.cos(angles), np.sin(angles), 0.05 * np.sin(3 * angles)])
    _simulate(folder, pose_up=up)
    return [], "poorly spread"


def _bad_overlap(folder: Path) -> tuple[list[str], str]:
    log = read_log(folder / "imu1.csv")
    _rewrite(folder / "imu1.csv", t_ns=log.t_ns + 3_600_000_000_000)
    return [], "do not overlap in time"


def _bad_clock(folder: Path) -> tuple[list[str], str]:
    log = read_log(folder / "imu1.csv")
    _rewrite(folder / "imu1.csv", t_ns=log.t_ns + 4_000_000)  # 4 ms off at 100 Hz
    return [], "common clock"


def _bad_saturation(folder: Path) -> tuple[list[str], str]:
    log = read_log(folder / "imu0.csv")
    accel = log.accel.copy()
    level = accel[:, 0].max() - 0.5  # m/s²: flattens the pose where x points up
    accel[:, 0] = np.minimum(accel[:, 0], level)
    _rewrite(folder / "imu0.csv", accel=accel)
    return [], "axis x is saturated during static pose"


def _bad_nan(folder: Path) -> tuple[list[str], str]:
    path = folder / "imu1.csv"
    lines = path.read_text().splitlines()
    cells = lines[500].split(",")
    cells[4] = "nan"
    lines[500] = ",".join(cells)
    path.write_text("\n".join(lines) + "\n")
    return [], "line 501"


def _bad_unit(folder: Path) -> tuple[list[str], str]:
    return ["--body", "rod2=imu0,imu9"], "unit 'imu9' has no log"


@pytest.mark.parametrize(
    "make",
    [
        _bad_no_rest,
        _bad_few,
        _bad_plane,
        _bad_overlap,
        _bad_clock,
        _bad_saturation,
        _bad_nan,
        _bad_unit,
    ],
)
def test_bad_input_exits_1_and_writes_nothing(cli_runner, tmp_path: Path, make) -> None:  # type: ignore[no-untyped-def]
    folder = _simulate(tmp_path / "logs")
    extra, message = make(folder)
    out = tmp_path / "out" / "calibration.yaml"
    args = [
        "align",
        str(folder / "imu0.csv"),
        str(folder / "imu1.csv"),
        "-o",
        str(out),
        "--plot",
        str(tmp_path / "plots"),
        *extra,
    ]
    if "--body" not in extra:
        args += ["--body", "rod1=imu0,imu1"]
    result = cli_runner.invoke(cli, args)
    assert result.exit_code == 1, result.output + result.stderr
    assert message in result.stderr
    assert result.stderr.startswith("Error: ") or "\nError: " in result.stderr
    assert not out.exists() and not (tmp_path / "plots").exists()
    assert not list(tmp_path.glob("out/.*part"))


def test_usage_errors_exit_2(cli_runner, logs: Path, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    out = str(tmp_path / "c.yaml")
    log = str(logs / "imu0.csv")
    for extra in (
        ["--body", "rod1"],
        ["--body", "=imu0"],
        ["--gravity", "12"],
        ["--turntable-rate", "30", "--turntable-angle", "90"],
    ):
        result = cli_runner.invoke(cli, ["align", log, "-o", out, *extra])
        assert result.exit_code == 2, (extra, result.output)
    assert cli_runner.invoke(cli, ["align", "--help"]).exit_code == 0


def test_gap_during_a_move_is_refused(cli_runner, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    folder = _simulate(tmp_path / "gap", units=("imu0",))
    log = read_log(folder / "imu0.csv")
    start = 1200 + 400 * 3 + 250 * 3 + 100  # inside the fourth move
    keep = np.r_[0:start, start + 50 : log.n_samples]
    _rewrite(folder / "imu0.csv", t_ns=log.t_ns[keep], accel=log.accel[keep], gyro=log.gyro[keep])
    out = tmp_path / "c.yaml"
    result = cli_runner.invoke(cli, ["align", str(folder / "imu0.csv"), "-o", str(out)])
    assert result.exit_code == 1 and "gap" in result.stderr  # read_log refuses the gap
    allowed = cli_runner.invoke(
        cli, ["align", str(folder / "imu0.csv"), "-o", str(out), "--allow-gaps"]
    )
    assert allowed.exit_code == 1 and "falls in a move" in allowed.stderr
    bias_only = cli_runner.invoke(
        cli, ["align", str(folder / "imu0.csv"), "-o", str(out), "--allow-gaps", "--gyro", "bias"]
    )
    assert bias_only.exit_code == 0, bias_only.stderr


def test_gyro_saturation_during_a_move_is_refused(cli_runner, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    folder = _simulate(tmp_path / "gsat", units=("imu0",))
    log = read_log(folder / "imu0.csv")
    assert log.gyro is not None
    gyro = log.gyro.copy()
    level = 0.6 * np.abs(gyro[:, 2]).max()  # rad/s: clips the fastest turns about z
    gyro[:, 2] = np.clip(gyro[:, 2], -level, level)
    _rewrite(folder / "imu0.csv", gyro=gyro)
    result = cli_runner.invoke(
        cli, ["align", str(folder / "imu0.csv"), "-o", str(tmp_path / "c.yaml")]
    )
    assert result.exit_code == 1, result.stderr
    assert "gyroscope axis z is saturated during the move" in result.stderr
