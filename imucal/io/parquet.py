"""Parquet logs read into a :class:`~imucal.io.raw.RawLog`, batch by batch.

The columns are those of the text layouts (:func:`imucal.io.columns.resolve_columns` on
the schema's names); numbers may be any integer or floating type, timestamps integer
ticks, Arrow timestamps or (with a time unit other than ns) floating seconds. Problems
are reported by row (1-based), as Parquet has no lines.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from imucal.errors import LogError
from imucal.io.arrow import arrow_to_numpy
from imucal.io.columns import ColumnPlan, ColumnSink, resolve_columns
from imucal.io.layout import LogLayout
from imucal.io.logs import FloatArray, IntArray
from imucal.io.raw import RawLog, RowLocator, check_increasing

__all__ = ["read_parquet"]


def read_parquet(path: Path, layout: LogLayout | None) -> RawLog:
    """Read a Parquet log of the given layout (only its columns, time unit and units)
    into a :class:`RawLog` in the file's units, timestamps int64 ns checked to strictly
    increase.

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
    wanted = [plan.time, *plan.value_columns]
    locator = RowLocator("row")
    sink = ColumnSink(plan, parquet.metadata.num_rows)
    previous: int | None = None
    notes: list[str] = []
    wanted = list(dict.fromkeys(wanted))  # a series (--column) fills three slots from one
    # use_threads=False: a 64 k-row batch is decoded no faster on pyarrow's threads (wall
    # time the same on a 24-h log) and costs 5-15 % more CPU
    batches = parquet.iter_batches(
        batch_size=1 << 16, columns=[names[c] for c in wanted], use_threads=False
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
    # the decoded batches' memory back to the system: pyarrow's allocator keeps it
    # otherwise (about 160 MB after a 24-h log), held through the whole analysis
    pa.default_memory_pool().release_unused()
    return raw


def _first_null(column: Any) -> int:
    """Index of the first null of a pyarrow array that has one."""
    import pyarrow.compute as pc

    return int(arrow_to_numpy(pc.indices_nonzero(column.is_null()), np.uint64)[0])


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
