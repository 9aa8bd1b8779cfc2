"""Random logs -> write -> read -> equal, for every format; writer semantics."""

from __future__ import annotations

import gzip
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from imucal.errors import LogError, OutputExistsError
from imucal.io.layout import LogLayout
from imucal.io.logs import (
    ImuLog,
    LogWriter,
    euroc_header,
    round_significant,
    write_log,
)
from imucal.io.readers import read_log

FORMATS = (".csv", ".csv.gz", ".parquet")

finite = st.floats(min_value=-1e12, max_value=1e12, allow_nan=False, allow_infinity=False, width=64)


@st.composite
def logs(draw: st.DrawFn) -> ImuLog:
    n = draw(st.integers(1, 60))
    t0 = draw(st.integers(-(2**62), 2**62))
    steps = draw(hnp.arrays(np.int64, n - 1, elements=st.integers(1, 10**9)))
    dt = int(draw(st.integers(1, 10**8)))
    # regular enough not to hold gaps: a base step with at most +40 % on top
    steps = dt + (steps % max(1, (4 * dt) // 10))
    t_ns = (t0 + np.concatenate(([0], np.cumsum(steps)))).astype(np.int64)
    accel = draw(hnp.arrays(np.float64, (n, 3), elements=finite))
    gyro = draw(st.none() | hnp.arrays(np.float64, (n, 3), elements=finite))
    temp = draw(st.none() | hnp.arrays(np.float64, n, elements=finite))
    return ImuLog("imu", t_ns, accel, gyro, temp)


def _same(a: ImuLog, b: ImuLog, *, rtol: float = 0.0) -> None:
    np.testing.assert_array_equal(a.t_ns, b.t_ns)
    assert b.t_ns.dtype == np.int64
    np.testing.assert_allclose(b.accel, a.accel, rtol=rtol, atol=0)
    assert (a.gyro is None) == (b.gyro is None)
    if a.gyro is not None and b.gyro is not None:
        np.testing.assert_allclose(b.gyro, a.gyro, rtol=rtol, atol=0)
    assert (a.temperature is None) == (b.temperature is None)
    if a.temperature is not None and b.temperature is not None:
        np.testing.assert_allclose(b.temperature, a.temperature, rtol=rtol, atol=0)


@pytest.mark.parametrize("suffix", FORMATS)
@settings(
    max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(log=logs())
def test_round_trip_default_format(tmp_path: Path, suffix: str, log: ImuLog) -> None:
    path = tmp_path / f"imu{suffix}"
    write_log(path, log, force=True)
    back = read_log(path, allow_gaps=True)
    # CSV keeps 10 significant digits by default, Parquet the exact float64
    _same(log, back, rtol=0.0 if suffix == ".parquet" else 5.1e-10)
    assert back.unit == "imu"
    assert back.source == path


@settings(
    max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(log=logs())
def test_round_trip_full_precision_csv_is_exact(tmp_path: Path, log: ImuLog) -> None:
    path = tmp_path / "exact.csv"
    with LogWriter(
        path,
        has_gyro=log.has_gyro,
        has_temperature=log.temperature is not None,
        force=True,
        float_format=None,
    ) as writer:
        writer.append(log.t_ns, log.accel, log.gyro, log.temperature)
    _same(log, read_log(path, allow_gaps=True))
    write_log(tmp_path / "exact.csv.gz", log, force=True, float_format=None)
    _same(log, read_log(tmp_path / "exact.csv.gz", allow_gaps=True))


@given(
    values=hnp.arrays(
        np.float64,
        hnp.array_shapes(max_dims=2, max_side=20),
        elements=st.floats(allow_nan=False, allow_infinity=False, width=64),
    ),
    digits=st.integers(1, 17),
)
def test_round_significant_matches_printf(values: np.ndarray, digits: int) -> None:
    rounded = round_significant(values, digits)
    for x, r in zip(values.ravel(), rounded.ravel(), strict=True):
        expected = float(f"{x:.{digits}g}")
        # rounding ties may fall either way after the scaling multiplication
        assert r == expected or abs(r - expected) <= abs(expected) * 10.0 ** (1 - digits)
        if np.isfinite(r):  # (rounding 1.5e308 to one digit overflows, as printf does)
            assert len(repr(abs(float(r))).split("e")[0].replace(".", "").strip("0")) <= digits


def test_csv_header_and_cells_are_euroc(tmp_path: Path) -> None:
    t = np.array([1403636579758555392, 1403636579763555392], dtype=np.int64)
    log = ImuLog(
        "imu0",
        t,
        np.array([[8.1476, -0.3742, -2.419]] * 2),
        np.array([[-0.0991, 0.1424, 0.0251]] * 2),
    )
    path = tmp_path / "imu0.csv"
    write_log(path, log)
    lines = path.read_text().splitlines()
    assert lines[0] == ",".join(euroc_header(has_gyro=True, has_temperature=False))
    assert lines[1] == "1403636579758555392,-0.0991,0.1424,0.0251,8.1476,-0.3742,-2.419"


def test_gzip_and_parquet_are_what_they_say(tmp_path: Path) -> None:
    log = ImuLog("u", np.arange(5, dtype=np.int64) * 1000, np.ones((5, 3)))
    write_log(tmp_path / "u.csv.gz", log)
    with gzip.open(tmp_path / "u.csv.gz", "rt") as handle:
        assert handle.readline().startswith("#timestamp [ns],a_RS_S_x")
    write_log(tmp_path / "u.parquet", log)
    schema = pq.read_schema(tmp_path / "u.parquet")
    assert schema.names == euroc_header(has_gyro=False, has_temperature=False)
    assert str(schema.field("#timestamp [ns]").type) == "int64"


@pytest.mark.parametrize("suffix", FORMATS)
def test_chunked_writer_equals_whole(tmp_path: Path, suffix: str) -> None:
    rng = np.random.default_rng(4)
    n = 5000
    t = np.arange(n, dtype=np.int64) * 10_000_000
    accel, gyro, temp = rng.normal(size=(n, 3)), rng.normal(size=(n, 3)), rng.normal(size=n)
    with LogWriter(tmp_path / f"c{suffix}", has_temperature=True) as writer:
        for start in range(0, n, 777):
            s = slice(start, start + 777)
            writer.append(t[s], accel[s], gyro[s], temp[s])
    back = read_log(tmp_path / f"c{suffix}")
    _same(ImuLog("c", t, accel, gyro, temp), back, rtol=5.1e-10)


@pytest.mark.parametrize("suffix", FORMATS)
def test_writer_leaves_nothing_on_error(tmp_path: Path, suffix: str) -> None:
    path = tmp_path / f"x{suffix}"
    t = np.arange(4, dtype=np.int64)
    with pytest.raises(ValueError, match="strictly increase"), LogWriter(path) as writer:
        writer.append(t, np.zeros((4, 3)), np.zeros((4, 3)))
        writer.append(t, np.zeros((4, 3)), np.zeros((4, 3)))  # goes back in time
    assert list(tmp_path.iterdir()) == []


def test_writer_refuses_overwrite_without_force(tmp_path: Path) -> None:
    path = tmp_path / "x.csv"
    path.write_text("keep me")
    log = ImuLog("x", np.arange(3, dtype=np.int64), np.zeros((3, 3)))
    with pytest.raises(OutputExistsError, match="--force"):
        write_log(path, log)
    assert path.read_text() == "keep me"
    write_log(path, log, force=True)
    assert read_log(path).n_samples == 3


def test_writer_checks_shapes_and_options(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="float_format"):
        LogWriter(tmp_path / "a.csv", float_format="%.3f")
    with pytest.raises(LogError, match=r"unknown log format"):
        LogWriter(tmp_path / "a.txt")
    with LogWriter(tmp_path / "b.csv", has_gyro=False, force=True) as writer:
        with pytest.raises(ValueError, match="gyro must be given"):
            writer.append(np.arange(2), np.zeros((2, 3)), np.zeros((2, 3)))
        with pytest.raises(ValueError, match=r"accel must have shape \(2, 3\)"):
            writer.append(np.arange(2), np.zeros((2, 2)))
        writer.append(np.arange(2), np.zeros((2, 3)))
    assert read_log(tmp_path / "b.csv").gyro is None


@pytest.mark.parametrize("suffix", FORMATS)
@pytest.mark.parametrize(("accel_unit", "gyro_unit"), [("counts", "counts"), ("counts", "rad/s")])
def test_counts_are_declared_by_the_header_and_read_back_as_counts(
    tmp_path: Path, suffix: str, accel_unit: str, gyro_unit: str
) -> None:
    rng = np.random.default_rng(3)
    t_ns = np.arange(50, dtype=np.int64) * 10_000_000
    counts = rng.integers(0, 4096, size=(50, 3)).astype(np.float64)
    gyro = counts[::-1].copy() if gyro_unit == "counts" else rng.normal(size=(50, 3))
    log = ImuLog("imu0", t_ns, counts, gyro, None, accel_unit=accel_unit, gyro_unit=gyro_unit)  # type: ignore[arg-type]
    path = tmp_path / f"imu0{suffix}"
    write_log(path, log)
    if suffix == ".csv":
        header = path.read_text().splitlines()[0].split(",")
        assert header[4:] == ["a_RS_S_x [counts]", "a_RS_S_y [counts]", "a_RS_S_z [counts]"]
        assert header[1] == (
            "w_RS_S_x [counts]" if gyro_unit == "counts" else "w_RS_S_x [rad s^-1]"
        )
    back = read_log(path)
    assert (back.accel_unit, back.gyro_unit) == (accel_unit, gyro_unit)
    _same(log, back, rtol=1e-9)  # CSV cells carry 10 significant digits
    # naming the unit explicitly reads the same; a conversion contradicts the header
    explicit = read_log(path, layout=LogLayout(accel_unit="counts", gyro_unit=gyro_unit))
    _same(log, explicit, rtol=1e-9)
    with pytest.raises(LogError, match=r"a_RS_S_x \[counts\].*accel unit given is g"):
        read_log(path, layout=LogLayout(accel_unit="g", gyro_unit=gyro_unit))
