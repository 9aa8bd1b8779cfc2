"""Non-EuRoC layouts through explicit options: Xsens, mavlogdump, plain text, units."""

from __future__ import annotations

import math
from decimal import Decimal
from pathlib import Path

import click
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import imucal.io.readers as readers
from commands.log_options import layout_from_options, read_kwargs
from imucal.errors import LogError
from imucal.io.layout import LogLayout, time_unit_ns
from imucal.io.readers import read_log

G = 9.80665

XSENS = """\
// General information:
//  MT Manager version: 2022.0.0
//  XDA version: 2022.0.0 build 1232 rev 110912
// Device information:
//  DeviceId: 00B44A51
//  ProductCode: MTi-630-8A1G6
// Device settings:
//  Filter Profile: Responsive/NorthReference
// Sample rate: 100.0 Hz
PacketCounter\tSampleTimeFine\tAcc_X\tAcc_Y\tAcc_Z\tGyr_X\tGyr_Y\tGyr_Z\tMag_X\tMag_Y\tMag_Z\tStatus
00000\t40360556\t0.032164\t-0.039612\t9.823471\t0.001652\t-0.002543\t0.000771\t-0.52\t0.21\t0.81\t3
00001\t40360656\t0.031245\t-0.040011\t9.819921\t0.001012\t-0.002211\t0.000512\t-0.52\t0.21\t0.81\t3
00002\t40360756\t0.030877\t-0.038874\t9.821118\t0.001411\t-0.002014\t0.000633\t-0.52\t0.21\t0.81\t3
00003\t40360856\t0.033001\t-0.041002\t9.822003\t0.001523\t-0.002410\t0.000701\t-0.52\t0.21\t0.81\t3
"""

MAVLOGDUMP = """\
timestamp,TimeUS,I,GyrX,GyrY,GyrZ,AccX,AccY,AccZ,EG,EA,T,GH,AH,GHz,AHz
1680000000.123456,45231012,0,0.0012,-0.0031,0.0007,0.112,-0.215,-9.79,0,0,41.5,1,1,400,400
1680000000.125956,45233512,0,0.0011,-0.0030,0.0008,0.118,-0.211,-9.80,0,0,41.5,1,1,400,400
1680000000.128456,45236012,0,0.0013,-0.0029,0.0006,0.109,-0.219,-9.81,0,0,41.6,1,1,400,400
"""

PLAIN = """\
t ax ay az
0.000   0.0012 -0.0031  1.0001
0.010   0.0011 -0.0030  0.9999
0.020\t0.0013  -0.0029  1.0002
"""


def test_xsens_text_export(tmp_path: Path) -> None:
    path = tmp_path / "xsens.txt"
    path.write_text(XSENS)
    layout = layout_from_options(
        comment="//",
        delimiter="tab",
        time_column="SampleTimeFine",
        time_unit="100us",
        accel_columns="Acc_X,Acc_Y,Acc_Z",
        gyro_columns="Gyr_X,Gyr_Y,Gyr_Z",
    )
    log = read_log(path, layout=layout)
    np.testing.assert_array_equal(log.t_ns, 40360556 * 100_000 + np.arange(4) * 10_000_000)
    assert log.rate_hz == pytest.approx(100.0)
    np.testing.assert_array_equal(log.accel[0], [0.032164, -0.039612, 9.823471])
    assert log.gyro is not None
    np.testing.assert_array_equal(log.gyro[3], [0.001523, -0.002410, 0.000701])
    assert log.unit == "xsens"


def test_mavlogdump_csv(tmp_path: Path) -> None:
    path = tmp_path / "imu.csv"
    path.write_text(MAVLOGDUMP)
    options = {
        "time_column": "TimeUS",
        "time_unit": "us",
        "gyro_columns": "GyrX,GyrY,GyrZ",
        "accel_columns": "AccX,AccY,AccZ",
        "temperature_column": "T",
        "unrelated_option": 3,  # a command's own options are ignored
    }
    log = read_log(path, **read_kwargs(**options))
    np.testing.assert_array_equal(log.t_ns, [45231012000, 45233512000, 45236012000])
    assert log.temperature is not None
    np.testing.assert_array_equal(log.temperature, [41.5, 41.5, 41.6])
    np.testing.assert_array_equal(log.accel[:, 2], [-9.79, -9.80, -9.81])
    # the same file by its float seconds column: exact decimal conversion
    log2 = read_log(
        path, **read_kwargs(**{**options, "time_column": "timestamp", "time_unit": "s"})
    )
    np.testing.assert_array_equal(
        log2.t_ns, [1680000000123456000, 1680000000125956000, 1680000000128456000]
    )


def test_plain_whitespace_text_accelerometer_only_in_g(tmp_path: Path) -> None:
    path = tmp_path / "plain.txt"
    path.write_text(PLAIN)
    with pytest.raises(LogError, match=r"columns found: 't ax ay az'.*whitespace"):
        read_log(path)
    layout = layout_from_options(
        time_column="t",
        accel_columns="ax,ay,az",
        delimiter="whitespace",
        time_unit="s",
        accel_unit="g",
    )
    assert layout is not None and layout.gyro_columns is None
    log = read_log(path, layout=layout)
    assert log.gyro is None
    np.testing.assert_array_equal(log.t_ns, [0, 10_000_000, 20_000_000])
    np.testing.assert_allclose(log.accel[:, 2], np.array([1.0001, 0.9999, 1.0002]) * G, rtol=1e-15)
    assert any("from g" in note for note in log.notes)


def test_gyro_deg_s_and_counts(tmp_path: Path) -> None:
    path = tmp_path / "u.csv"
    path.write_text("time;gx;gy;gz;ax;ay;az\n0;90;-180;45;100;-200;4096\n5;1;2;3;1;2;3\n")
    base = {
        "time_column": "time",
        "gyro_columns": "gx,gy,gz",
        "accel_columns": "ax,ay,az",
        "delimiter": ";",
        "time_unit": "ms",
    }
    log = read_log(path, layout=layout_from_options(**base, gyro_unit="deg/s", accel_unit="counts"))
    assert log.gyro is not None
    np.testing.assert_allclose(log.gyro[0], [math.pi / 2, -math.pi, math.pi / 4], rtol=1e-15)
    assert log.gyro_unit == "rad/s"
    assert log.accel_unit == "counts"
    np.testing.assert_array_equal(log.accel[0], [100, -200, 4096])
    log = read_log(path, layout=layout_from_options(**base, gyro_unit="counts"))
    assert log.gyro_unit == "counts"
    assert log.gyro is not None
    np.testing.assert_array_equal(log.gyro[0], [90, -180, 45])


def test_columns_by_index_without_header_and_skip_rows(tmp_path: Path) -> None:
    path = tmp_path / "raw.dat"
    path.write_text("garbage line one\nrate=100\n1000 1 2 3 4 5 6\n2000 1 2 3 4 5 6\n")
    layout = layout_from_options(
        skip_rows=2,
        no_header=True,
        delimiter="whitespace",
        time_column="0",
        gyro_columns="4,5,6",
        accel_columns="1,2,3",
    )
    log = read_log(path, layout=layout)
    np.testing.assert_array_equal(log.t_ns, [1000, 2000])
    assert log.gyro is not None
    np.testing.assert_array_equal(log.gyro[1], [4, 5, 6])
    np.testing.assert_array_equal(log.accel[1], [1, 2, 3])
    bad = tmp_path / "bad.dat"
    bad.write_text("x\ny\n1000 1 2 3 4 5 6\n2000 1 2 3 4 5\n")
    with pytest.raises(LogError, match="expected 7 cells") as info:
        read_log(bad, layout=layout)
    assert info.value.line == 4


def test_comment_lines_inside_the_data_keep_line_numbers(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(readers, "BLOCK_BYTES", 64)
    lines = ["% exported", "t,ax,ay,az"]
    for k in range(30):
        lines.append(f"{k * 10},0,0,1")
        if k % 7 == 3:
            lines.append("% marker")
    lines[20] = lines[20].replace(",0,0,1", ",0,zz,1")
    path = tmp_path / "c.csv"
    path.write_text("\n".join(lines) + "\n")
    layout = LogLayout(
        time_column="t",
        accel_columns=("ax", "ay", "az"),
        gyro_columns=None,
        comment="%",
        time_unit="ms",
    )
    with pytest.raises(LogError, match="'ay': expected a number, got 'zz'") as info:
        read_log(path, layout=layout)
    assert info.value.line == 21
    lines[20] = lines[20].replace("zz", "0")
    dup = next(i for i, ln in enumerate(lines) if ln.startswith("150,"))
    lines[dup] = lines[dup].replace("150,", "140,")
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(LogError, match="repeats") as info:
        read_log(path, layout=layout)
    assert info.value.line == dup + 1
    lines[dup] = lines[dup].replace("140,", "150,")
    path.write_text("\n".join(lines) + "\n")
    log = read_log(path, layout=layout)
    np.testing.assert_array_equal(log.t_ns, np.arange(30) * 10_000_000)


def test_explicit_layout_errors_name_the_missing_column(tmp_path: Path) -> None:
    path = tmp_path / "m.csv"
    path.write_text(MAVLOGDUMP)
    layout = layout_from_options(time_column="TimeUS", accel_columns="AccX,AccY,AccQ")
    with pytest.raises(LogError, match="accelerometer column 'AccQ' not in the header") as info:
        read_log(path, layout=layout)
    assert info.value.line == 1
    layout = layout_from_options(time_column="99", accel_columns="AccX,AccY,AccZ")
    with pytest.raises(LogError, match="index 99 is outside the 16 columns"):
        read_log(path, layout=layout)
    layout = layout_from_options(time_column="TimeUS", accel_columns="AccX,AccY,AccZ")
    with pytest.raises(LogError, match="expected integer nanoseconds"):
        read_log(
            path,
            layout=layout_from_options(time_column="timestamp", accel_columns="AccX,AccY,AccZ"),
        )
    assert read_log(path, layout=layout).t_ns[0] == 45231012  # ns as told, no guessing


def test_layout_options_validation() -> None:
    assert layout_from_options() is None
    assert layout_from_options(skip_rows=0, allow_gaps=True, time_source="header") is None
    with pytest.raises(click.BadParameter, match="three comma-separated"):
        layout_from_options(accel_columns="a,b")
    with pytest.raises(click.BadParameter, match="one character"):
        layout_from_options(delimiter="::")
    with pytest.raises(click.BadParameter, match="indices"):
        layout_from_options(no_header=True)
    euroc_units = layout_from_options(gyro_unit="deg/s")
    assert euroc_units is not None and euroc_units.gyro_optional and euroc_units.is_euroc_columns()
    assert layout_from_options(time_source="record") == LogLayout.euroc().__class__(
        **{**LogLayout.euroc().__dict__, "time_source": "record"}
    )
    assert time_unit_ns("100us") == 100_000
    assert time_unit_ns("s") == 1_000_000_000
    with pytest.raises(ValueError):
        time_unit_ns("minutes")


@settings(
    max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    ticks=st.lists(st.integers(-(10**17), 10**17), min_size=1, max_size=30, unique=True),
    unit=st.sampled_from(["s", "ms", "us", "100us", "ns"]),
)
def test_decimal_time_text_is_converted_exactly(
    tmp_path: Path, ticks: list[int], unit: str
) -> None:
    """Integer ns written as decimal text in another unit read back to the same ns."""
    tick_ns = time_unit_ns(unit)
    ns = sorted({t - t % tick_ns if tick_ns > 1 else t for t in ticks})  # representable
    digits = len(str(tick_ns)) - 1
    rows = []
    for t in ns:
        text = str(Decimal(t) / Decimal(tick_ns)) if digits else str(t)
        if "E" in text or "e" in text:
            text = f"{Decimal(t) / Decimal(tick_ns):f}"
        rows.append(f"{text},0,0,9.8")
    path = tmp_path / "dec.csv"
    path.write_text("t,ax,ay,az\n" + "\n".join(rows) + "\n")
    layout = LogLayout(
        time_column="t", accel_columns=("ax", "ay", "az"), gyro_columns=None, time_unit=unit
    )
    log = read_log(path, layout=layout, allow_gaps=True)
    np.testing.assert_array_equal(log.t_ns, np.array(ns, dtype=np.int64))


def test_sub_nanosecond_digits_round_half_even(tmp_path: Path) -> None:
    path = tmp_path / "sub.csv"
    path.write_text("t,ax,ay,az\n1.0000000005,0,0,1\n1.0000000015,0,0,1\n1.0000000026,0,0,1\n")
    layout = LogLayout(
        time_column="t", accel_columns=("ax", "ay", "az"), gyro_columns=None, time_unit="s"
    )
    log = read_log(path, layout=layout)
    np.testing.assert_array_equal(log.t_ns, [1_000_000_000, 1_000_000_002, 1_000_000_003])
