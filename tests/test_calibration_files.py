"""Round trip and validation of imucal.calibration/1 files (SPEC §4)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from imucal.calibration.files import (
    Alignment,
    CalibrationFile,
    SensorCorrection,
    UnitCalibration,
    read_calibration,
    write_calibration,
)
from imucal.errors import OutputExistsError, SchemaError


def _example() -> CalibrationFile:
    rng = np.random.default_rng(3)
    accel = SensorCorrection(
        bias=rng.normal(size=3),
        matrix=np.eye(3) + 0.01 * rng.normal(size=(3, 3)),
        residual_rms=0.002,
        raw_unit="m/s^2",
        extra={"bias_sigma": [1e-4, 1e-4, 2e-4]},
    )
    gyro = SensorCorrection(bias=rng.normal(size=3) * 1e-3, matrix=np.eye(3), raw_unit="rad/s")
    a_mn = Rotation.from_euler("ZYX", [30.0, -10.0, 5.0], degrees=True).as_matrix()
    return CalibrationFile(
        units={
            "imu0": UnitCalibration(accelerometer=accel, gyroscope=gyro),
            "imu1": UnitCalibration(accelerometer=accel, gyroscope=None),
        },
        alignments=[
            Alignment(
                body="rod1",
                reference="imu0",
                unit="imu1",
                matrix=a_mn,
                residual_deg=0.01,
                sigma_deg=np.array([0.01, 0.02, 0.03]),
            )
        ],
        extra={"gravity_m_s2": 9.80665},
    )


def test_round_trip(tmp_path: Path) -> None:
    cal = _example()
    path = tmp_path / "calibration.yaml"
    write_calibration(path, cal)
    text = path.read_text()
    assert text.startswith("#")
    data = yaml.safe_load(text)
    assert data["schema"] == "imucal.calibration/1"
    assert data["alignments"][0]["euler_zyx_deg"] == pytest.approx([30.0, -10.0, 5.0])
    assert data["units"]["imu0"]["accelerometer"]["calibrated_unit"] == "m/s^2"
    assert data["units"]["imu0"]["gyroscope"]["calibrated_unit"] == "rad/s"
    back = read_calibration(path)
    assert list(back.units) == ["imu0", "imu1"]
    a0 = back.units["imu0"].accelerometer
    assert a0 is not None and cal.units["imu0"].accelerometer is not None
    np.testing.assert_array_equal(a0.bias, cal.units["imu0"].accelerometer.bias)
    np.testing.assert_array_equal(a0.matrix, cal.units["imu0"].accelerometer.matrix)
    assert a0.residual_rms == 0.002 and a0.raw_unit == "m/s^2"
    assert a0.extra["bias_sigma"] == [1e-4, 1e-4, 2e-4]
    assert back.units["imu1"].gyroscope is None
    np.testing.assert_allclose(back.alignments[0].matrix, cal.alignments[0].matrix)
    np.testing.assert_allclose(back.alignments[0].sigma_deg, [0.01, 0.02, 0.03])
    assert back.extra["gravity_m_s2"] == 9.80665
    with pytest.raises(OutputExistsError):
        write_calibration(path, cal)
    write_calibration(path, cal, force=True)


@settings(max_examples=30, deadline=None)
@given(
    st.lists(st.floats(-1e3, 1e3), min_size=3, max_size=3),
    st.lists(st.floats(0.1, 10.0), min_size=3, max_size=3),
    st.lists(st.floats(-1e3, 1e3), min_size=3, max_size=3),
)
def test_apply_is_matrix_times_raw_minus_bias(
    bias: list[float], scale: list[float], raw: list[float]
) -> None:
    matrix = np.diag(scale) + 0.01 * np.ones((3, 3))
    sensor = SensorCorrection(bias=np.array(bias), matrix=matrix)
    samples = np.array([raw, raw])
    expected = matrix @ (np.array(raw) - np.array(bias))
    np.testing.assert_allclose(sensor.apply(samples)[1], expected, rtol=1e-12, atol=1e-9)


@pytest.mark.parametrize(
    ("edit", "key"),
    [
        (lambda d: d.update(schema="imucal.noise/1"), "schema"),
        (lambda d: d["units"]["imu0"]["accelerometer"].update(bias=[1, 2]), "bias"),
        (lambda d: d["units"]["imu0"]["accelerometer"].update(matrix=[[1, 0, 0]]), "matrix"),
        (
            lambda d: d["units"]["imu0"]["accelerometer"].update(matrix=[[0] * 3] * 3),
            "units.imu0.accelerometer.matrix",
        ),
        (
            lambda d: d["alignments"][0].update(matrix=[[2, 0, 0], [0, 1, 0], [0, 0, 1]]),
            "alignments[0].matrix",
        ),
        (
            lambda d: d["alignments"][0].update(euler_zyx_deg=[1, 2, 3]),
            "alignments[0].euler_zyx_deg",
        ),
        (lambda d: d["units"].update(imu2={}), "units.imu2"),
        (lambda d: d["alignments"][0].pop("body"), "alignments[0].body"),
    ],
)
def test_bad_files_name_the_key(tmp_path: Path, edit, key: str) -> None:  # type: ignore[no-untyped-def]
    path = tmp_path / "c.yaml"
    write_calibration(path, _example())
    data = yaml.safe_load(path.read_text())
    edit(data)
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(SchemaError) as info:
        read_calibration(path)
    assert key in str(info.value)
    assert str(path) in str(info.value)


def test_written_file_holds_calibration_provenance_and_warnings(tmp_path: Path) -> None:
    """The file imucal align and the pipeline write: provenance of every log and body, the
    poses found, and the warnings only when there are any; it reads back as written."""
    from imucal.calibration.procedure import AlignSettings, calibrate
    from imucal.simulate.multipos import MultiposConfig, simulate_multipos

    run = simulate_multipos(MultiposConfig(poses=14, seed=1))
    result = calibrate(run.logs, {"body": list(run.logs)}, AlignSettings())
    assert any("poses" in w for w in result.warnings)  # 14 < 18 recommended
    logs = {unit: tmp_path / f"{unit}.csv" for unit in run.logs}
    written = result.written_file(
        logs, AlignSettings(), bodies={"body": list(run.logs)}, warnings=result.warnings
    )
    assert written.extra["warnings"] == list(result.warnings)
    source = written.extra["source"]
    assert source["logs"] == {u: str(p) for u, p in logs.items()}  # type: ignore[index]
    assert source["bodies"] == {"body": list(run.logs)}  # type: ignore[index]
    assert written.extra["static_poses"]["body"]["count"] == 14  # type: ignore[index]
    quiet = result.written_file(logs, AlignSettings())
    assert "warnings" not in quiet.extra and "bodies" not in quiet.extra["source"]  # type: ignore[operator]
    path = tmp_path / "calibration.yaml"
    write_calibration(path, written)
    back = read_calibration(path)
    assert back.extra["warnings"] == list(result.warnings)
    np.testing.assert_array_equal(
        back.units["imu1"].accelerometer.matrix, written.units["imu1"].accelerometer.matrix
    )
