"""``imucal align`` and the unit checks on real-shaped data: a counts session under SI
column names (the Xsens case), the initial rest found from the data, a calibration far
above its noise refused, and no false alarm on the real TCMA trials or the sample logs.

Truths: the simulator's known rest length and calibration (``simulate multipos``), the
unit-option run with the true rest given, and the real recordings' known units (rad/s
and m/s², EuRoC, moving units).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import yaml
from real_data import REAL_TCMA

from commands.main import cli
from imucal.calibration.static import find_initial_rest
from imucal.errors import CalibrationError, LogError
from imucal.io.readers import read_log
from imucal.io.validation import check_units, require_plausible_units
from imucal.simulate.multipos import MultiposConfig, simulate_multipos, write_multipos

REPO = Path(__file__).resolve().parents[1]
REAL = REAL_TCMA
SI_HEADER = (
    "#timestamp [ns],w_RS_S_x [rad s^-1],w_RS_S_y [rad s^-1],w_RS_S_z [rad s^-1],"
    "a_RS_S_x [m s^-2],a_RS_S_y [m s^-2],a_RS_S_z [m s^-2]"
)
REST_S = 20.0


@pytest.fixture(scope="module")
def counts_session(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 16-bit counts session whose header claims SI units (as a converted Xsens file)."""
    folder = tmp_path_factory.mktemp("counts")
    config = MultiposConfig(
        poses=24, seed=7, initial_rest_s=REST_S, pose_s=4.0, move_s=2.5, adc_bits=16
    )
    write_multipos(simulate_multipos(config), folder, force=True)
    for unit in ("imu0", "imu1"):
        body = (folder / f"{unit}.csv").read_text().split("\n", 1)[1]
        (folder / f"{unit}.csv").write_text(SI_HEADER + "\n" + body)
    return folder


def _align(cli_runner, folder: Path, out: Path, *extra: str):  # type: ignore[no-untyped-def]
    args = ["align", str(folder / "imu0.csv"), str(folder / "imu1.csv")]
    args += ["--body", "rod=imu0,imu1", "-o", str(out), *extra]
    return cli_runner.invoke(cli, args)


COUNTS = ("--accel-unit", "counts", "--gyro-unit", "counts")


def test_counts_under_si_names_refused_naming_the_options(
    cli_runner, counts_session: Path, tmp_path: Path
) -> None:  # type: ignore[no-untyped-def]
    out = tmp_path / "cal.yaml"
    result = _align(cli_runner, counts_session, out)
    assert result.exit_code == 1
    assert "--accel-unit counts" in result.stderr and "--gyro-unit counts" in result.stderr
    assert "imu0.csv" in result.stderr and "Traceback" not in result.output
    assert not out.exists()
    info = cli_runner.invoke(cli, ["info", str(counts_session / "imu0.csv")])
    assert "Warning" in info.stderr and "--accel-unit counts" in info.stderr


def test_initial_rest_found_and_default_run_equals_the_given_rest(
    cli_runner, counts_session: Path, tmp_path: Path
) -> None:  # type: ignore[no-untyped-def]
    found = tmp_path / "found.yaml"
    given = tmp_path / "given.yaml"
    auto = _align(cli_runner, counts_session, found, *COUNTS)
    assert auto.exit_code == 0, auto.output
    manual = _align(cli_runner, counts_session, given, *COUNTS, "--initial-rest-s", str(REST_S))
    assert manual.exit_code == 0, manual.output
    a, b = yaml.safe_load(found.read_text()), yaml.safe_load(given.read_text())
    # the rest found ends within a window (1 s) before the true first move
    rest = a["source"]["initial_rest_s"]
    assert a["source"]["initial_rest_found"] is True
    assert REST_S - 1.5 < rest <= REST_S
    for unit in ("imu0", "imu1"):
        for sensor in ("accelerometer", "gyroscope"):
            m_auto = np.array(a["units"][unit][sensor]["matrix"])
            m_given = np.array(b["units"][unit][sensor]["matrix"])
            # same calibration to 0.1 % of the matrix (the rest differs by < 1 s of noise)
            assert np.max(np.abs(m_auto - m_given)) < 1e-3 * np.abs(m_given).max()
    assert a["alignments"][0]["residual_deg"] == pytest.approx(
        b["alignments"][0]["residual_deg"], rel=0.05
    )


def test_initial_rest_finder_against_the_simulated_truth() -> None:
    for rest_s, seed in ((8.0, 1), (30.0, 2)):
        run = simulate_multipos(
            MultiposConfig(poses=14, seed=seed, initial_rest_s=rest_s, pose_s=3.0, move_s=2.0)
        )
        log = run.logs["imu0"]
        found = find_initial_rest(log.t_ns, log.accel, log.gyro, unit="imu0")
        assert rest_s - 1.5 < found <= rest_s + 0.05
        moving = log.accel.copy()
        moving[: len(moving) // 2] += np.sin(np.arange(len(moving) // 2) / 20.0)[:, None]
        with pytest.raises(CalibrationError, match="no initial rest"):
            find_initial_rest(log.t_ns, moving, log.gyro, unit="imu0")


def test_poor_calibration_refused_or_kept_with_a_warning(
    cli_runner, counts_session: Path, tmp_path: Path
) -> None:  # type: ignore[no-untyped-def]
    """Counts taken for rad/s with the unit check skipped: the gyro residual (tens of
    degrees per move) is far above what the noise explains."""
    out = tmp_path / "cal.yaml"
    refused = _align(cli_runner, counts_session, out, "--assume-units")
    assert refused.exit_code == 1
    assert "gyroscope residual RMS" in refused.stderr and "--keep-poor-fit" in refused.stderr
    assert not out.exists()
    kept = _align(cli_runner, counts_session, out, "--assume-units", "--keep-poor-fit")
    assert kept.exit_code == 0, kept.output
    warnings = yaml.safe_load(out.read_text())["warnings"]
    assert any("--keep-poor-fit" in w for w in warnings)
    assert any("units not checked" in w for w in warnings)


def _real_logs() -> list[Path]:
    real = sorted(REAL.glob("*/run/*imu*.csv"))
    sample = sorted((REPO / "sample_logs").glob("*/*.csv.gz"))
    sample += sorted((REPO / "sample_logs").glob("*/*/imu*.csv.gz"))
    return real + [p for p in sample if p.name.startswith("imu")]


@pytest.mark.parametrize("path", _real_logs(), ids=lambda p: f"{p.parent.parent.name}/{p.name}")
def test_no_false_alarm_on_real_and_sample_logs(path: Path) -> None:
    """Moving units on a robot arm and a pendulum, static and multi-position sample logs."""
    log = read_log(path)
    assert require_plausible_units(log) == []


def test_unit_mistakes_named_on_a_real_trial() -> None:
    """The real pendulum trial converted to the wrong units is caught with the option to
    give: g for m/s², counts for rad/s, deg/s for rad/s on the fast-swinging unit."""
    path = REAL / "pend4" / "run" / "lower_imu.csv"
    if not path.exists():
        pytest.skip("real TCMA data not present")
    log = read_log(path)
    kw = {"rate_hz": log.rate_hz}
    as_g = check_units(log.accel / 9.80665, log.gyro, **kw)  # type: ignore[arg-type]
    assert "--accel-unit g" in " ".join(as_g.problems)
    as_deg = check_units(log.accel, np.degrees(log.gyro), **kw)  # type: ignore[arg-type]
    assert "--gyro-unit deg/s" in " ".join(as_deg.problems)
    counts = check_units(
        log.accel * 1000.0 + 32768.0,
        log.gyro * 500.0 + 32768.0,
        **kw,  # type: ignore[operator]
    )
    text = " ".join(counts.problems)
    assert "--gyro-unit counts" in text and "--accel-unit counts" in text
    declared_g = check_units(log.accel * 9.80665, log.gyro, declared_accel_unit="g", **kw)
    assert "not g" in " ".join(declared_g.problems)
    with pytest.raises(LogError, match="--accel-unit g"):
        from dataclasses import replace

        require_plausible_units(replace(log, accel=log.accel / 9.80665))
    rest = check_units(log.accel, log.gyro, **kw).specific_force_at_rest  # type: ignore[arg-type]
    assert math.isclose(rest, 9.80665, rel_tol=0.02)


def test_deg_s_under_rad_s_names_caught_by_the_moves(cli_runner, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    """At rest deg/s and rad/s look alike; the moves tell them apart: integrated over the
    moves, a deg/s gyro read as rad/s turns ~57 x as far as the gravity direction does."""
    from dataclasses import replace

    from imucal.io.logs import write_log

    run = simulate_multipos(
        MultiposConfig(poses=16, seed=3, initial_rest_s=8.0, pose_s=3.0, move_s=2.0)
    )
    for unit, log in run.logs.items():
        write_log(tmp_path / f"{unit}.csv", replace(log, gyro=np.degrees(log.gyro)))
    out = tmp_path / "cal.yaml"
    refused = _align(cli_runner, tmp_path, out)
    assert refused.exit_code == 1 and "--gyro-unit deg/s" in refused.stderr
    assert not out.exists()
    # the moves check alone (the rate magnitude check above also fires on these fast moves)
    from imucal.calibration.procedure import AlignSettings, calibrate

    deg = {u: replace(log, gyro=np.degrees(log.gyro)) for u, log in run.logs.items()}
    with pytest.raises(CalibrationError, match="times as far as the gravity direction"):
        calibrate(deg, {"b": list(deg)}, AlignSettings())
    rad = {u: replace(log, gyro=np.radians(log.gyro)) for u, log in run.logs.items()}
    with pytest.raises(CalibrationError, match="converted as if deg/s"):
        calibrate(rad, {"b": list(rad)}, AlignSettings())
    fixed = _align(cli_runner, tmp_path, out, "--gyro-unit", "deg/s")
    assert fixed.exit_code == 0, fixed.output
    truth = run.truth.units["imu0"].gyroscope
    assert truth is not None
    got = np.array(yaml.safe_load(out.read_text())["units"]["imu0"]["gyroscope"]["matrix"])
    assert np.allclose(got, truth.matrix, atol=3e-3)
