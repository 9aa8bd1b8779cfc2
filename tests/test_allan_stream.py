"""The Allan sums computed while a Parquet log is read (imucal.noise.stream) are those of
the analysis in one go, bit for bit; a refused log is refused with the same message.

The reference is the path without a stream: the same library calls with the Parquet
reader given no listener (batch by batch, the deviation computed after the read)."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import imucal.io.parquet as parquet_module
import imucal.io.readers as readers
from imucal.batch import AnalysisJob, analyse_file
from imucal.errors import ImucalError
from imucal.io.layout import LogLayout
from imucal.io.logs import ImuLog, write_log
from imucal.noise import adev
from imucal.noise.adev import KnownSums, allan_deviation, averaging_factors, channel_sums
from imucal.noise.analysis import UnitAnalysis
from imucal.noise.stream import CurveStream
from imucal.simulate.static import preset_unit, simulate_static

RATE = 20.0
HOURS = 0.2  # 14 400 rows: about a second for the whole file


def _sim(seed: int = 3, hours: float = HOURS) -> ImuLog:
    unit = preset_unit("imu0", "adxl335")
    sim = simulate_static(unit, duration_s=hours * 3600, rate_hz=RATE, seed=seed)
    return ImuLog(unit="imu0", t_ns=sim.t_ns, accel=sim.accel, gyro=sim.gyro)


def _same(a: UnitAnalysis, b: UnitAnalysis) -> None:
    assert sorted(a.sensors) == sorted(b.sensors)
    for name, sensor in a.sensors.items():
        other = b.sensors[name].allan
        for key in ("avar", "adev", "edf", "ci_low", "ci_high", "tau_s"):
            np.testing.assert_array_equal(getattr(sensor.allan, key), getattr(other, key))
    assert a.noise == b.noise


def _without_stream(monkeypatch: pytest.MonkeyPatch) -> None:
    """The reader ignores the listener: the analysis computes everything after the read."""
    plain = parquet_module.read_parquet
    monkeypatch.setattr(
        readers, "read_parquet", lambda path, layout, listener=None: plain(path, layout)
    )


def _count_known(monkeypatch: pytest.MonkeyPatch) -> list[int]:
    """Channels whose sums allan_deviation took from the stream, per call."""
    taken: list[int] = []
    original = adev._sums_of_squares

    def spy(data: Any, pieces: Any, lengths: Any, ms: Any, **kw: Any) -> Any:
        known = kw.get("known")
        ok = known is not None and known.matches(ms, pieces, data.shape[0])
        taken.append(len(known.sums) if ok else 0)
        return original(data, pieces, lengths, ms, **kw)

    monkeypatch.setattr(adev, "_sums_of_squares", spy)
    return taken


# ------------------------------------------------------------------ the kernels' sums


@settings(max_examples=25, deadline=None)
@given(
    n=st.integers(min_value=40, max_value=3000),
    offset=st.sampled_from([0.0, 9.81, -1e4, 3e7]),
    taus=st.sampled_from(["octave", "decade", "dense"]),
    seed=st.integers(0, 2**16),
)
def test_channel_sums_equal_the_batch_sums_bit_for_bit(
    n: int, offset: float, taus: str, seed: int
) -> None:
    rng = np.random.default_rng(seed)
    data = offset + rng.standard_normal((n, 3)) * np.array([1e-3, 1.0, 50.0])
    data[:, 1] += np.cumsum(rng.standard_normal(n)) * 1e-2  # a random walk too
    batch = allan_deviation(data, RATE, taus)  # type: ignore[arg-type]
    ms = averaging_factors(n, RATE, taus)  # type: ignore[arg-type]
    buf = np.empty(n + 1)
    sums = {c: channel_sums(data[:, c : c + 1], ms, buf) for c in range(3)}
    assert all(s is not None for s in sums.values())
    known = KnownSums(ms, n, sums)  # type: ignore[arg-type]
    streamed = allan_deviation(data, RATE, taus, known=known)  # type: ignore[arg-type]
    np.testing.assert_array_equal(streamed.avar, batch.avar)
    np.testing.assert_array_equal(streamed.ci_high, batch.ci_high)
    # the sums themselves against an independent formula (numpy's cumsum, second differences)
    for c in range(3):
        s = np.concatenate(([0.0], np.cumsum(data[:, c] - data[:, c].mean())))
        direct = [np.sum((s[2 * m :] - 2 * s[m:-m] + s[: -2 * m]) ** 2) for m in ms]
        np.testing.assert_allclose(sums[c], direct, rtol=1e-9, atol=0)  # type: ignore[arg-type]


def test_known_sums_of_other_factors_or_pieces_are_not_used() -> None:
    rng = np.random.default_rng(1)
    data = rng.standard_normal((2000, 3))
    ms = averaging_factors(2000, RATE, "octave")
    wrong = {c: np.full(ms.shape, 7.0) for c in range(3)}
    batch = allan_deviation(data, RATE, "octave")
    for known in (
        KnownSums(ms[:-1], 2000, {c: v[:-1] for c, v in wrong.items()}),  # other factors
        KnownSums(ms, 1999, wrong),  # another record
    ):
        np.testing.assert_array_equal(allan_deviation(data, RATE, known=known).avar, batch.avar)
    pieces = [slice(0, 1000), slice(1000, 2000)]  # gaps: never the one-piece sums
    np.testing.assert_array_equal(
        allan_deviation(data, RATE, segments=pieces, known=KnownSums(ms, 2000, wrong)).avar,
        allan_deviation(data, RATE, segments=pieces).avar,
    )
    # and the wrong sums are indeed used when they match (the test can fail)
    used = allan_deviation(data, RATE, known=KnownSums(ms, 2000, wrong))
    assert not np.array_equal(used.avar, batch.avar)


# --------------------------------------------------------------- the whole analysis


@pytest.mark.parametrize("batch_rows", [1000, 4096, 1 << 16])
def test_streamed_analysis_equals_the_batch_one(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, batch_rows: int
) -> None:
    path = tmp_path / "imu0.parquet"
    write_log(path, _sim())
    monkeypatch.setattr(parquet_module, "BATCH_ROWS", batch_rows)
    taken = _count_known(monkeypatch)
    streamed = analyse_file(AnalysisJob(path))
    assert taken == [3, 3]  # every channel came from the stream
    with monkeypatch.context() as m:
        _without_stream(m)
        taken.clear()
        batch = analyse_file(AnalysisJob(path))
        assert taken == [0, 0]
    _same(streamed, batch)


def test_column_reader_gives_the_batch_reader_s_log(tmp_path: Path) -> None:
    # row groups that do not align with the batches, float32 values, a temperature
    log = _sim(hours=0.05)
    n = log.n_samples
    table = pa.table(
        {
            "#timestamp [ns]": log.t_ns,
            **{f"w_RS_S_{a} [rad s^-1]": log.gyro[:, k] for k, a in enumerate("xyz")},  # type: ignore[index]
            **{
                f"a_RS_S_{a} [m s^-2]": log.accel[:, k].astype(np.float32)
                for k, a in enumerate("xyz")
            },
            "temperature [degC]": np.linspace(20.0, 21.0, n),
        }
    )
    path = tmp_path / "imu0.parquet"
    pq.write_table(table, path, row_group_size=777)
    seen: list[tuple[str, int]] = []

    class Listener:
        def time_read(self, t_ns: Any) -> None:
            seen.append(("time", t_ns.shape[0]))

        def channel_read(self, sensor: str, axis: int, values: Any) -> None:
            seen.append((sensor, axis))

        def complete(self) -> None:
            seen.append(("complete", 0))

    by_column = parquet_module.read_parquet(path, None, Listener())
    by_batch = parquet_module.read_parquet(path, None)
    for key in ("t_ns", "accel", "gyro", "temperature"):
        np.testing.assert_array_equal(getattr(by_column, key), getattr(by_batch, key))
    assert by_column.notes == by_batch.notes
    assert seen == [
        ("time", n),
        *[("gyroscope", k) for k in range(3)],
        *[("accelerometer", k) for k in range(3)],
        ("complete", 0),
    ]


def _refusal(path: Path, job: AnalysisJob, monkeypatch: pytest.MonkeyPatch) -> tuple[str, str]:
    """The error of the streamed and of the batch path."""
    with pytest.raises(ImucalError) as streamed:
        analyse_file(job)
    with monkeypatch.context() as m:
        _without_stream(m)
        with pytest.raises(ImucalError) as batch:
            analyse_file(job)
    return str(streamed.value), str(batch.value)


def test_refused_logs_are_refused_with_the_same_message(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    base = _sim(hours=0.1)
    n = base.n_samples
    assert base.gyro is not None
    moving = base.gyro.copy()
    moving[n // 2 : n // 2 + 100, 2] += 0.5  # a turn of 5 s at 0.5 rad/s
    clipped = base.accel.copy()
    clipped[:, 0] = np.minimum(clipped[:, 0], np.quantile(clipped[:, 0], 0.9))
    nan = base.accel.copy()
    nan[n - 5, 1] = np.nan  # the last batch, the middle accelerometer column
    cases = {
        "moving": ImuLog("m", base.t_ns, base.accel, moving),
        "saturated": ImuLog("s", base.t_ns, clipped, base.gyro),
        "gap": ImuLog(
            "g",
            np.delete(base.t_ns, slice(3000, 3100)),
            np.delete(base.accel, slice(3000, 3100), 0),
            np.delete(base.gyro, slice(3000, 3100), 0),
        ),
    }
    messages = {}
    for name, log in cases.items():
        path = tmp_path / f"{name}.parquet"
        write_log(path, log)
        streamed, batch = _refusal(path, AnalysisJob(path), monkeypatch)
        assert streamed == batch
        messages[name] = streamed
    assert "not static" in messages["moving"]
    assert "saturates" in messages["saturated"]
    assert "gap" in messages["gap"]
    # a bad cell: written by pyarrow (write_log refuses NaN)
    table = pq.read_table(tmp_path / "moving.parquet")
    column = table.column_names.index("a_RS_S_y [m s^-2]")
    table = table.set_column(column, table.column_names[column], pa.array(nan[:, 1]))
    path = tmp_path / "nan.parquet"
    pq.write_table(table, path)
    streamed, batch = _refusal(path, AnalysisJob(path), monkeypatch)
    assert streamed == batch and f"row {n - 4}" in streamed


def test_converted_units_are_not_streamed(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A gyroscope in deg/s is converted after the read: its sums are not taken ahead."""
    log = _sim()
    assert log.gyro is not None
    path = tmp_path / "deg.parquet"
    write_log(path, ImuLog("deg", log.t_ns, log.accel, np.degrees(log.gyro)))
    layout = replace(LogLayout.euroc(), gyro_unit="deg/s")
    job = AnalysisJob(path, layout=layout, declared_gyro_unit="deg/s")
    taken = _count_known(monkeypatch)
    streamed = analyse_file(job)
    assert taken == [0, 3]  # the gyroscope computed after the conversion, the accelerometer ahead
    with monkeypatch.context() as m:
        _without_stream(m)
        batch = analyse_file(job)
    _same(streamed, batch)


def test_stream_without_a_complete_read_gives_nothing() -> None:
    stream = CurveStream().start()
    t_ns = np.arange(5000, dtype=np.int64) * 50_000_000
    values = np.random.default_rng(0).standard_normal((5000, 3))
    stream.time_read(t_ns)
    stream.channel_read("gyroscope", 0, values)
    stream.close()  # the reader did not call complete(): a refused file
    stream.join()
    assert stream.known("gyroscope") is None
