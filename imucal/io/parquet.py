"""Parquet logs read into a :class:`~imucal.io.raw.RawLog`, batch by batch.

The columns are those of the text layouts (:func:`imucal.io.columns.resolve_columns` on
the schema's names); numbers may be any integer or floating type, timestamps integer
ticks, Arrow timestamps or (with a time unit other than ns) floating seconds. Problems
are reported by row (1-based), as Parquet has no lines.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Protocol

import numpy as np

from imucal.errors import LogError
from imucal.io.arrow import arrow_to_numpy
from imucal.io.columns import ColumnPlan, ColumnSink, resolve_columns
from imucal.io.layout import LogLayout
from imucal.io.logs import FloatArray, IntArray
from imucal.io.raw import RawLog, RowLocator, check_increasing

__all__ = ["BATCH_ROWS", "ColumnListener", "read_parquet"]

#: Rows per decoded batch (64 k: larger batches cost no less CPU).
BATCH_ROWS = 1 << 16


class ColumnListener(Protocol):
    """Told of each column of a Parquet log as soon as it is read and checked (the file is
    then read column by column, not batch by batch), so that work on the arrived columns
    can overlap the reading of the others (:class:`imucal.noise.stream.CurveStream`).

    The arrays are those of the log being read, in the file's units; only sensors whose
    values the reader will not convert (deg/s, g) are reported. Nothing read may be
    trusted before :meth:`complete`: a file with a bad cell is read again batch by batch
    (for the error of the first bad row) and :meth:`complete` is then never called.
    """

    def time_read(self, t_ns: IntArray) -> None:
        """All the timestamps, shape (N,), int64 ns, checked to strictly increase."""

    def channel_read(self, sensor: str, axis: int, values: FloatArray) -> None:
        """Column ``axis`` (0, 1, 2) of ``sensor`` ("gyroscope" or "accelerometer") is
        read: ``values`` is the sensor's whole (N, 3) array, its earlier axes read too."""

    def complete(self) -> None:
        """Every column is read and checked: what was reported is the log's data."""


def read_parquet(
    path: Path, layout: LogLayout | None, listener: ColumnListener | None = None
) -> RawLog:
    """Read a Parquet log of the given layout (only its columns, time unit and units)
    into a :class:`RawLog` in the file's units, timestamps int64 ns checked to strictly
    increase.

    With a ``listener`` (an IMU log, not one series) the columns are read one after the
    other, the timestamps first, and the listener told of each; the log, and any error,
    is the same as without.

    Raises
    ------
    LogError
        Not a Parquet file, missing columns, nulls, non-numeric or non-finite values,
        timestamps that overflow or do not increase, naming the file and row.
    """
    import pyarrow as pa
    import pyarrow.parquet as pq

    try:
        # pre_buffer=False: with read-ahead pyarrow buffers most of the file at once
        # (about 1.8x the arrays of a 24-h log), which its allocator then keeps.
        parquet = pq.ParquetFile(path, pre_buffer=False)
    except (pa.ArrowException, OSError) as exc:
        raise LogError(f"not a readable Parquet file: {exc}", path=path) from exc
    names = list(parquet.schema_arrow.names)
    plan = resolve_columns(names, layout, path, None)
    raw: RawLog | None = None
    values = plan.value_columns
    if listener is not None and len(set(values)) == len(values) and parquet.metadata.num_rows:
        try:
            raw = _read_by_column(parquet, plan, path, listener)
        except LogError:
            raw = None  # read again by batches below, for the error of the first bad row
    if raw is None:
        raw = _read_by_batch(parquet, plan, path)
    elif listener is not None:
        listener.complete()
    # the decoded batches' memory back to the system: pyarrow's allocator keeps it
    # otherwise (about 160 MB after a 24-h log), held through the whole analysis
    pa.default_memory_pool().release_unused()
    return raw


def _read_by_batch(parquet: Any, plan: ColumnPlan, path: Path) -> RawLog:
    """The log read in batches of rows (all its columns at once)."""
    names = list(parquet.schema_arrow.names)
    wanted = [plan.time, *plan.value_columns]
    locator = RowLocator("row")
    sink = ColumnSink(plan, parquet.metadata.num_rows)
    previous: int | None = None
    notes: list[str] = []
    wanted = list(dict.fromkeys(wanted))  # a series (--column) fills three slots from one
    # use_threads=False: a 64 k-row batch is decoded no faster on pyarrow's threads (wall
    # time the same on a 24-h log) and costs 5-15 % more CPU
    batches = parquet.iter_batches(
        batch_size=BATCH_ROWS, columns=[names[c] for c in wanted], use_threads=False
    )
    for batch in batches:
        t_col = batch.column(0)
        if t_col.null_count:
            raise LogError(f"row {sink.rows + _first_null(t_col) + 1}: empty timestamp", path=path)
        t_ns = _parquet_time(t_col, plan.layout.tick_ns, plan.names[plan.time], path, notes)
        values = _batch_values(batch, plan, sink.rows, path)
        check_increasing(t_ns, previous, sink.rows, locator, path)
        if t_ns.size:
            previous = int(t_ns[-1])
            sink.append(t_ns, values)
    raw = sink.finish(plan, locator)
    raw.notes.extend(notes)
    return raw


def _read_by_column(parquet: Any, plan: ColumnPlan, path: Path, listener: ColumnListener) -> RawLog:
    """The log read one column after the other (the timestamps first), each column in
    batches checked as :func:`_read_by_batch` checks them, ``listener`` told of each.
    Any problem is a :class:`LogError` (whose message the caller does not use)."""
    names = list(parquet.schema_arrow.names)
    n_rows = int(parquet.metadata.num_rows)
    locator = RowLocator("row")
    sink = ColumnSink(plan, n_rows)
    notes: list[str] = []
    previous: int | None = None
    rows = 0
    for batch in parquet.iter_batches(
        batch_size=BATCH_ROWS, columns=[names[plan.time]], use_threads=False
    ):
        t_col = batch.column(0)
        if t_col.null_count:
            raise LogError("empty timestamp", path=path)
        t_ns = _parquet_time(t_col, plan.layout.tick_ns, plan.names[plan.time], path, notes)
        check_increasing(t_ns, previous, rows, locator, path)
        if t_ns.size:
            if rows + t_ns.size > n_rows:
                raise LogError("more rows than the file's metadata says", path=path)
            previous = int(t_ns[-1])
            sink.t_ns[rows : rows + t_ns.size] = t_ns
            rows += t_ns.size
    if rows != n_rows:
        raise LogError("fewer rows than the file's metadata says", path=path)
    listener.time_read(sink.t_ns[:n_rows])
    slots = sink.slots()
    for file_column, (sensor, axis, target) in zip(plan.value_columns, slots, strict=True):
        name = plan.names[file_column]
        start = 0
        for batch in parquet.iter_batches(
            batch_size=BATCH_ROWS, columns=[names[file_column]], use_threads=False
        ):
            values = _column_values(batch.column(0), name, start, path)
            if start + values.size > n_rows:
                raise LogError("more rows than the file's metadata says", path=path)
            target[start : start + values.size] = values
            start += values.size
        if start != n_rows:
            raise LogError(f"column {name!r}: fewer rows than the timestamps", path=path)
        converted = (
            plan.layout.gyro_unit == "deg/s"
            if sensor == "gyroscope"
            else (plan.layout.accel_unit == "g")
        )
        if sensor != "temperature" and not converted:
            listener.channel_read(sensor, axis, sink.sensor(sensor)[:n_rows])
    sink.rows = n_rows
    raw = sink.finish(plan, locator)
    raw.notes.extend(notes)
    return raw


def _first_null(column: Any) -> int:
    """Index of the first null of a pyarrow array that has one."""
    import pyarrow.compute as pc

    return int(arrow_to_numpy(pc.indices_nonzero(column.is_null()), np.uint64)[0])


def _column_values(col: Any, name: str, row_start: int, path: Path) -> FloatArray:
    """One value column of a batch as float64 (a view for float64), checked for type,
    nulls and finiteness as :func:`_batch_values` checks it."""
    import pyarrow as pa

    if not (pa.types.is_floating(col.type) or pa.types.is_integer(col.type)):
        raise LogError(f"column {name!r}: expected numbers, found type {col.type}", path=path)
    if col.null_count:
        raise LogError(f"row {row_start + 1}: column {name!r}: empty cell", path=path)
    values = arrow_to_numpy(_as_type(col, pa.float64()), np.float64)
    if not bool(np.isfinite(values).all()):
        raise LogError(f"column {name!r}: a value that is not finite", path=path)
    return values


def _batch_values(batch: Any, plan: ColumnPlan, row_start: int, path: Path) -> list[FloatArray]:
    """The value columns of a batch (after its time column) as float64 numpy arrays:
    views of arrow's buffers (no copy for float64), which the sink copies once into the
    log's arrays. ``row_start``: rows read before the batch, for messages."""
    import pyarrow as pa

    values: list[FloatArray] = []
    unique = list(dict.fromkeys(plan.value_columns))
    for file_column in plan.value_columns:
        col = batch.column(1 + unique.index(file_column))
        name = plan.names[file_column]
        if not (pa.types.is_floating(col.type) or pa.types.is_integer(col.type)):
            raise LogError(f"column {name!r}: expected numbers, found type {col.type}", path=path)
        if col.null_count:
            raise LogError(
                f"row {row_start + _first_null(col) + 1}: column {name!r}: empty cell, "
                "expected a number",
                path=path,
            )
        values.append(arrow_to_numpy(_as_type(col, pa.float64()), np.float64))
    finite = [bool(np.isfinite(x).all()) for x in values]
    if not all(finite):
        # the first bad cell by row, then column (as in the text readers)
        firsts = [
            (int(np.flatnonzero(~np.isfinite(x))[0]), j)
            for j, (x, ok) in enumerate(zip(values, finite, strict=True))
            if not ok
        ]
        row, j = min(firsts)
        name = plan.names[plan.value_columns[j]]
        raise LogError(
            f"row {row_start + row + 1}: column {name!r}: expected a finite number, "
            f"got {float(values[j][row])!r}",
            path=path,
        )
    return values


def _as_type(column: Any, kind: Any) -> Any:
    """``column`` cast to the pyarrow type ``kind``; itself when it has that type already
    (a cast goes through pyarrow.compute, whose import costs about 0.05 s of CPU, and
    copies the batch)."""
    return column if column.type == kind else column.cast(kind)


def _parquet_time(column: Any, tick: int, name: str, path: Path, notes: list[str]) -> IntArray:
    import pyarrow as pa

    kind = column.type
    if pa.types.is_timestamp(kind):
        return arrow_to_numpy(column.cast(pa.timestamp("ns")).cast(pa.int64()), np.int64)
    if pa.types.is_integer(kind):
        ticks = arrow_to_numpy(_as_type(column, pa.int64()), np.int64)
        if tick != 1 and np.any(np.abs(ticks) > (2**63 - 1) // tick):
            raise LogError(f"column {name!r}: timestamps overflow int64 ns", path=path)
        return ticks * tick
    if pa.types.is_floating(kind):
        if tick == 1:
            raise LogError(
                f"column {name!r}: expected integer nanoseconds, found {kind} "
                "(for another time unit give it explicitly, e.g. --time-unit s)",
                path=path,
            )
        seconds = arrow_to_numpy(column.cast(pa.float64()), np.float64)
        if not np.all(np.isfinite(seconds)):
            raise LogError(f"column {name!r}: non-finite timestamps", path=path)
        if "float" not in " ".join(notes):
            notes.append(
                f"timestamps read from {kind} values: resolution limited by float precision"
            )
        return np.rint(seconds.astype(np.float64) * tick).astype(np.int64)
    raise LogError(f"column {name!r}: expected integer timestamps, found type {kind}", path=path)
