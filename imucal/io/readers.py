"""Read IMU logs from files into :class:`~imucal.io.logs.ImuLog` (SPEC §1).

``read_log`` is the one entry point every command uses. It validates what it reads and
reports problems with file and line; nothing is silently dropped, reordered or
interpolated.

Text logs (``.csv``, ``.csv.gz``, ``.txt`` ...) with a one-character delimiter and no
comment marker stream through pyarrow's CSV reader (multi-threaded, correctly rounded
floats) straight into preallocated output arrays, with exact types: timestamps go to
int64 directly, and decimal seconds are converted digit by digit, never through float64.
Row k is line k after the header, so NaN cells and bad timestamps are located exactly
on this path. When pyarrow rejects anything (a wrong column count, a non-numeric cell,
``+5``), the file is read again in blocks of a few MB, each parsed by pyarrow and, if
rejected, line by line in Python, which either reads it or names the first bad line.
Whitespace-delimited and commented files take that block path from the start. Memory
stays bounded by the output arrays plus one block.
"""

from __future__ import annotations

import csv
import decimal
import gzip
import io
import re
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import IO, Any

import numpy as np
import numpy.typing as npt

from imucal.errors import LogError
from imucal.io.layout import DEG_TO_RAD, STANDARD_GRAVITY, Column, LogLayout
from imucal.io.logs import (
    ACCEL_COLUMNS,
    ACCEL_COUNTS_COLUMNS,
    GYRO_COLUMNS,
    GYRO_COUNTS_COLUMNS,
    TEMPERATURE_COLUMN,
    TIMESTAMP_COLUMN,
    FloatArray,
    ImuLog,
    IntArray,
    unit_name_from_path,
)
from imucal.io.raw import (  # shared with io/bags.py, which must not import this module
    LineLocator,
    Locator,
    RawLog,
    RowLocator,
    check_increasing,
)
from imucal.io.validation import Gap, find_gaps, median_interval_ns

BLOCK_BYTES = 8 << 20
"""Size of the text blocks handed to the CSV parser."""

BAG_SUFFIXES = (".bag", ".mcap", ".db3")

_FLOAT = re.compile(r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?")
_INT = re.compile(r"[+-]?\d+")
_DECIMAL = re.compile(r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?")
_NONFINITE = re.compile(r"[+-]?(?:nan|inf|infinity)", re.IGNORECASE)
_TRAILING_BLANK_LINES = re.compile(rb"\n(?:[ \t\r]*\n)+\Z")


def read_log(
    path: Path,
    *,
    unit: str | None = None,
    layout: LogLayout | None = None,
    topic: str | None = None,
    allow_gaps: bool = False,
    max_interval_factor: float = 1.5,
) -> ImuLog:
    """Read and validate one IMU log.

    Parameters
    ----------
    path
        A EuRoC-layout ``.csv``, ``.csv.gz`` or ``.parquet`` file (SPEC §1); another text
        layout described by ``layout``; or a ROS1 ``.bag`` / ROS2 bag (a folder, ``.mcap``
        or ``.db3``) of ``sensor_msgs/msg/Imu``.
    unit
        Unit name; default: the file stem.
    layout
        Columns, units, delimiter, header lines of a non-EuRoC file, or topic and time
        source of a bag. ``None``: the EuRoC layout (gyroscope and temperature columns
        optional).
    topic
        ROS bags: the Imu topic (overrides ``layout.topic``).
    allow_gaps
        Accept gaps (the log then notes how many); otherwise the first gap is an error.
    max_interval_factor
        An interval longer than this many median intervals is a gap (> 1).

    Returns
    -------
    ImuLog
        Timestamps int64 ns strictly increasing; gyro (N, 3) rad/s (or counts) or
        ``None``; accel (N, 3) m/s² (or counts); temperature (N,) °C or ``None``.

    Raises
    ------
    LogError
        Missing file or columns, wrong column count, NaN/empty or non-numeric cells,
        timestamps that repeat, go backwards or jump (a gap) — each naming the file and
        line (Parquet: row; bags: message and time).
    """
    inspection = inspect_log(
        path, unit=unit, layout=layout, topic=topic, max_interval_factor=max_interval_factor
    )
    if inspection.gap_error is not None and not allow_gaps:
        raise inspection.gap_error
    return inspection.log


@dataclass(frozen=True)
class LogInspection:
    """A log read with its gaps accepted, and where those gaps are.

    Attributes
    ----------
    log
        The log (its notes count the gaps).
    gaps
        Gaps by :func:`~imucal.io.validation.find_gaps`.
    gap_lines
        Per gap, the line (text logs) of the sample after it, else ``None``.
    gap_error
        The error :func:`read_log` raises for the first gap unless gaps are allowed;
        ``None`` without gaps.
    """

    log: ImuLog
    gaps: list[Gap]
    gap_lines: list[int | None]
    gap_error: LogError | None


def inspect_log(
    path: Path,
    *,
    unit: str | None = None,
    layout: LogLayout | None = None,
    topic: str | None = None,
    max_interval_factor: float = 1.5,
) -> LogInspection:
    """Read and validate a log like :func:`read_log`, but return gaps instead of raising.

    Every other validation error is raised as in :func:`read_log`.
    """
    path = Path(path)
    if not path.exists():
        raise LogError("no such file or folder", path=path)
    if not path.is_dir() and not path.is_file():
        raise LogError("not a regular file (a device, pipe or socket cannot be a log)", path=path)
    if topic is not None:
        layout = replace(layout or LogLayout.euroc(), topic=topic)
    name = path.name.lower()
    if path.is_dir() or name.endswith(BAG_SUFFIXES):
        from imucal.io.bags import read_bag

        raw = read_bag(path, layout=layout)
    elif name.endswith(".parquet"):
        raw = _read_parquet(path, layout)
    else:
        raw = _read_text(path, layout)
    return _finish(raw, path, unit, max_interval_factor)


# --------------------------------------------------------------------------- results


# --------------------------------------------------------------------------- common end


def _finish(raw: RawLog, path: Path, unit: str | None, max_interval_factor: float) -> LogInspection:
    n = raw.t_ns.shape[0]
    if n == 0:
        raise LogError("no samples in the log", path=path)
    notes = list(raw.notes)
    gyro_unit = "rad/s"
    if raw.gyro is not None:
        if raw.gyro_unit == "deg/s":
            raw.gyro *= DEG_TO_RAD
            notes.append("gyroscope converted from deg/s to rad/s")
        elif raw.gyro_unit == "counts":
            gyro_unit = "counts"
    accel_unit = "m/s^2"
    if raw.accel_unit == "g":
        raw.accel *= STANDARD_GRAVITY
        notes.append("accelerometer converted from g to m/s^2 (9.80665 m/s^2 per g)")
    elif raw.accel_unit == "counts":
        accel_unit = "counts"
    gaps = find_gaps(raw.t_ns, max_interval_factor=max_interval_factor)
    gap_lines = [raw.where.line(g.index + 1) for g in gaps]
    gap_error: LogError | None = None
    if gaps:
        gap = gaps[0]
        median_s = median_interval_ns(raw.t_ns) * 1e-9
        where = raw.where.describe(gap.index + 1)
        gap_error = LogError(
            f"{where + ': ' if where else ''}gap of {gap.duration_s:.6g} s before "
            f"t = {gap.end_ns} ns ({(gap.end_ns - raw.t_ns[0]) * 1e-9:.6g} s after the "
            f"start; the previous sample is t = {gap.start_ns} ns), more than "
            f"{max_interval_factor:g} x the median interval {median_s:.6g} s"
            f" ({len(gaps)} gap{'s' if len(gaps) > 1 else ''} in all); allow gaps to "
            "accept them (--allow-gaps)",
            path=path,
            line=gap_lines[0],
        )
        total = sum(g.duration_s for g in gaps)
        notes.append(
            f"{len(gaps)} gap{'s' if len(gaps) > 1 else ''} in the timestamps, {total:.6g} s in all"
        )
    log = ImuLog(
        unit=unit or unit_name_from_path(path),
        t_ns=raw.t_ns,
        accel=raw.accel,
        gyro=raw.gyro,
        temperature=raw.temperature,
        source=path,
        accel_unit=accel_unit,  # type: ignore[arg-type]
        gyro_unit=gyro_unit,  # type: ignore[arg-type]
        notes=tuple(notes),
    )
    return LogInspection(log, gaps, gap_lines, gap_error)


# --------------------------------------------------------------------------- columns


@dataclass(frozen=True)
class _Plan:
    """Resolved columns: file column index of each quantity, and names for messages."""

    n_columns: int
    names: list[str]  # header names (or "column k")
    time: int
    gyro: list[int] | None
    accel: list[int]
    temperature: int | None
    layout: LogLayout

    @property
    def value_columns(self) -> list[int]:
        """File columns of the float values, in the order gyro, accel, temperature."""
        cols = list(self.gyro or []) + list(self.accel)
        if self.temperature is not None:
            cols.append(self.temperature)
        return cols


def _shown(cell: str, limit: int = 40) -> str:
    """A cell for a message: ASCII-escaped (no raw binary on a terminal), cut to ``limit``."""
    return ascii(cell[:limit]) + ("..." if len(cell) > limit else "")


def _binary(cell: str) -> bool:
    """Whether a header cell holds bytes no text log has (undecodable or control)."""
    return any(ch == "\ufffd" or (ord(ch) < 32 and ch not in "\t\r\n") for ch in cell)


def _layout_hint(found: Sequence[str]) -> str:
    shown = ", ".join(_shown(c) for c in found[:12]) + (" ..." if len(found) > 12 else "")
    hint = (
        f"columns found: {shown}. These are not the EuRoC columns of SPEC §1 "
        f"({TIMESTAMP_COLUMN!r}, 'w_RS_S_x [rad s^-1]'..., 'a_RS_S_x [m s^-2]'...); "
        "for another layout name the columns and units explicitly (command options "
        "--time-column, --accel-columns, --gyro-columns, --time-unit, --gyro-unit, "
        "--accel-unit, --delimiter, --comment, --skip-rows)"
    )
    if len(found) == 1 and re.search(r"[\t ;]", found[0]):
        hint += "; the header has one column only: is the delimiter a tab, ';' or whitespace?"
    return hint


def _counts_columns(
    lay: LogLayout, names: list[str], path: Path, header_line: int | None
) -> LogLayout:
    """The layout for EuRoC columns that the header declares in raw counts.

    ``LogWriter`` writes ADC counts under ``w_RS_S_x [counts]`` / ``a_RS_S_x [counts]``;
    where the layout asks for the EuRoC SI columns and the header has the counts ones
    instead, they are read as counts (the header says so: nothing is guessed). A
    conversion asked for explicitly (deg/s, g) contradicts the header and is an error.
    """
    changes: dict[str, Any] = {}
    for sensor, si, counts, unit, converted in (
        ("accel", ACCEL_COLUMNS, ACCEL_COUNTS_COLUMNS, lay.accel_unit, "g"),
        ("gyro", GYRO_COLUMNS, GYRO_COUNTS_COLUMNS, lay.gyro_unit, "deg/s"),
    ):
        columns = getattr(lay, f"{sensor}_columns")
        if columns is None or tuple(columns) != si:
            continue
        if counts[0] not in names or si[0] in names:
            continue
        if unit == converted:
            raise LogError(
                f"the header names {counts[0]!r}: raw counts, but the {sensor} unit "
                f"given is {converted}; drop the unit option or give 'counts'",
                path=path,
                line=header_line,
            )
        changes[f"{sensor}_columns"] = counts
        changes[f"{sensor}_unit"] = "counts"
    return replace(lay, **changes) if changes else lay


def _resolve(
    names: list[str], layout: LogLayout | None, path: Path, header_line: int | None
) -> _Plan:
    """Map the layout's columns onto the file's header ``names``."""
    explicit = layout is not None
    stripped = [n.strip() for n in names]
    lay = _counts_columns(
        layout if layout is not None else LogLayout.euroc(), stripped, path, header_line
    )
    n_columns = len(stripped)

    def index_of(col: Column, what: str, required: bool = True) -> int | None:
        if isinstance(col, int):
            if not 0 <= col < n_columns:
                raise LogError(
                    f"{what} column index {col} is outside the {n_columns} columns "
                    "(indices count from 0)",
                    path=path,
                    line=header_line,
                )
            return col
        if col in stripped:
            return stripped.index(col)
        if not required:
            return None
        if not explicit or lay.is_euroc_columns():
            if any(_binary(c) for c in stripped[:12]):
                raise LogError(
                    "not a text log: the first line is binary data (a corrupt or mis-named file?)",
                    path=path,
                    line=header_line,
                )
            raise LogError(
                f"missing column {col!r}; {_layout_hint(stripped)}", path=path, line=header_line
            )
        shown = ", ".join(_shown(c) for c in stripped[:20])
        raise LogError(
            f"{what} column {col!r} not in the header; columns found: {shown}",
            path=path,
            line=header_line,
        )

    time = index_of(lay.time_column, "time")
    assert time is not None
    accel = [index_of(c, "accelerometer") for c in lay.accel_columns]
    gyro: list[int] | None = None
    if lay.gyro_columns is not None:
        found = [index_of(c, "gyroscope", required=not lay.gyro_optional) for c in lay.gyro_columns]
        present = [f for f in found if f is not None]
        if len(present) == 3:
            gyro = present
        elif present:
            missing = [c for c, f in zip(lay.gyro_columns, found, strict=True) if f is None]
            raise LogError(
                f"gyroscope columns incomplete: missing {', '.join(repr(m) for m in missing)}",
                path=path,
                line=header_line,
            )
    temperature = None
    if lay.temperature_column is not None:
        temperature = index_of(
            lay.temperature_column, "temperature", required=not lay.temperature_optional
        )
    used = [time, *(gyro or []), *accel, *([] if temperature is None else [temperature])]
    if len(set(used)) != len(used):
        raise LogError("the layout names the same column twice", path=path, line=header_line)
    display = [s if s else f"column {k}" for k, s in enumerate(stripped)]
    return _Plan(
        n_columns, display, time, gyro, [int(a) for a in accel if a is not None], temperature, lay
    )


# --------------------------------------------------------------------------- text logs


def _open_binary(path: Path) -> IO[bytes]:
    with path.open("rb") as probe:
        magic = probe.read(2)
    if magic == b"\x1f\x8b":
        return gzip.open(path, "rb")  # type: ignore[return-value]
    return path.open("rb")


def _split_cells(text: str, delimiter: str | None) -> list[str]:
    if delimiter is None:
        return text.split()
    try:
        return next(csv.reader([text], delimiter=delimiter))
    except csv.Error:  # e.g. a cell beyond the csv module's field limit
        return text.split(delimiter)


def _is_comment(text: str, comment: str | None) -> bool:
    return comment is not None and text.lstrip().startswith(comment)


def _read_text(path: Path, layout: LogLayout | None) -> RawLog:
    lay = layout if layout is not None else LogLayout.euroc()
    try:
        with _open_binary(path) as stream:
            plan, data_offset, line_no = _read_header(stream, path, layout, lay)
            size_hint = _uncompressed_size(path)
            size_hint = None if size_hint is None else max(size_hint - data_offset, 0)
            capacity = _estimate_rows(stream, size_hint)
        if lay.delimiter is not None and lay.comment is None:
            raw = _read_stream_fast(path, data_offset, plan, line_no, capacity)
            if raw is not None:
                return raw
        # pyarrow rejected something: read again block by block, exactly
        with _open_binary(path) as stream:
            stream.seek(data_offset)
            return _read_blocks(stream, path, plan, line_no, capacity)
    except (OSError, EOFError, gzip.BadGzipFile) as exc:
        raise LogError(f"cannot read: {exc}", path=path) from exc


def _uncompressed_size(path: Path) -> int | None:
    """Size of the text in bytes: the file size, or for gzip the size its trailer records
    (modulo 4 GiB, so ``None`` when that is implausibly small)."""
    size = path.stat().st_size
    with path.open("rb") as probe:
        if probe.read(2) != b"\x1f\x8b":
            return size
        probe.seek(-4, 2)
        recorded = int.from_bytes(probe.read(4), "little")
    return recorded if recorded >= size else None


def _read_header(
    stream: IO[bytes], path: Path, layout: LogLayout | None, lay: LogLayout
) -> tuple[_Plan, int, int]:
    """Skip rows and comments, read the header; returns the plan, the byte offset of the
    first data line and the number of lines before it."""
    line_no = 0
    offset = 0
    for _ in range(lay.skip_rows):
        raw_line = stream.readline()
        if not raw_line:
            raise LogError(f"file ends within the {lay.skip_rows} skipped rows", path=path)
        line_no += 1
        offset += len(raw_line)
    header_line: int | None = None
    first: str | None = None
    while True:
        raw_line = stream.readline()
        if not raw_line:
            break
        text = raw_line.decode("utf-8", errors="replace").lstrip("\ufeff").rstrip("\r\n")
        if _is_comment(text, lay.comment) or not text.strip():
            line_no += 1
            offset += len(raw_line)
            continue
        first = text
        if lay.header:
            line_no += 1
            offset += len(raw_line)
            header_line = line_no
        break
    if first is None:
        raise LogError("no header and no data: the file is empty", path=path)
    names = _split_cells(first, lay.delimiter)
    if not lay.header:
        names = [""] * len(names)
        stream.seek(offset)
    plan = _resolve(names, layout, path, header_line)
    return plan, offset, line_no


class _Sink:
    """Output arrays that grow by blocks (capacity from an estimate, doubled if short)."""

    def __init__(self, plan: _Plan, capacity: int) -> None:
        self.rows = 0
        self.n_gyro = 3 if plan.gyro is not None else 0
        self.has_temperature = plan.temperature is not None
        self._allocate(max(capacity, 1024))

    def _allocate(self, capacity: int) -> None:
        self.capacity = capacity
        self.t_ns = np.empty(capacity, dtype=np.int64)
        self.gyro = np.empty((capacity, 3)) if self.n_gyro else None
        self.accel = np.empty((capacity, 3))
        self.temperature = np.empty(capacity) if self.has_temperature else None

    def _grow(self, needed: int) -> None:
        old = (self.t_ns, self.gyro, self.accel, self.temperature)
        rows = self.rows
        self._allocate(max(needed, self.capacity + self.capacity // 2))
        self.t_ns[:rows] = old[0][:rows]
        if self.gyro is not None and old[1] is not None:
            self.gyro[:rows] = old[1][:rows]
        self.accel[:rows] = old[2][:rows]
        if self.temperature is not None and old[3] is not None:
            self.temperature[:rows] = old[3][:rows]

    def append(self, t_ns: IntArray, columns: Sequence[FloatArray]) -> None:
        """Add ``n`` rows: times and the value columns in plan order (gyro, accel, temp)."""
        n = t_ns.shape[0]
        stop = self.rows + n
        if stop > self.capacity:
            self._grow(stop)
        sl = slice(self.rows, stop)
        self.t_ns[sl] = t_ns
        if self.gyro is not None:
            for j in range(3):
                self.gyro[sl, j] = columns[j]
        for j in range(3):
            self.accel[sl, j] = columns[self.n_gyro + j]
        if self.temperature is not None:
            self.temperature[sl] = columns[self.n_gyro + 3]
        self.rows = stop

    def finish(self, plan: _Plan, locator: Locator) -> RawLog:
        """The arrays cut to the rows read (copied when much capacity is unused)."""
        rows = self.rows

        def cut(a: Any) -> Any:
            if a is None:
                return None
            return a[:rows].copy() if self.capacity > 1.25 * rows + 4096 else a[:rows]

        return RawLog(
            t_ns=cut(self.t_ns),
            accel=cut(self.accel),
            gyro=cut(self.gyro),
            temperature=cut(self.temperature),
            where=locator,
            gyro_unit=plan.layout.gyro_unit,
            accel_unit=plan.layout.accel_unit,
        )


def _estimate_rows(stream: IO[bytes], size_hint: int | None) -> int:
    """Rows expected in the rest of a file of ``size_hint`` bytes (uncompressed), from
    the length of its first lines."""
    if size_hint is None:
        return 1 << 16
    position = stream.tell()
    sample = stream.read(1 << 16)
    stream.seek(position)
    lines = sample.count(b"\n")
    if lines == 0:
        return 1024
    return int(size_hint / (len(sample) / lines) * 1.05) + 1024


def _arrow_options(plan: _Plan) -> tuple[Any, Any, Any, list[str]]:
    import pyarrow as pa
    import pyarrow.csv as pacsv

    names = [f"c{k}" for k in range(plan.n_columns)]
    tick = plan.layout.tick_ns
    types: dict[str, Any] = {names[plan.time]: pa.int64() if tick == 1 else pa.string()}
    for col in plan.value_columns:
        types[names[col]] = pa.float64()
    include = [names[plan.time]] + [names[c] for c in plan.value_columns]
    return (
        pacsv.ReadOptions(column_names=names, use_threads=True, block_size=2 << 20),
        pacsv.ParseOptions(delimiter=plan.layout.delimiter or ",", ignore_empty_lines=False),
        pacsv.ConvertOptions(
            column_types=types,
            include_columns=include,
            null_values=[],
            strings_can_be_null=False,
            quoted_strings_can_be_null=False,
        ),
        include,
    )


def _batch_arrays(
    batch: Any, plan: _Plan, include: list[str]
) -> tuple[IntArray, list[FloatArray]] | None:
    """Times (int64 ns) and value columns of a pyarrow batch; ``None`` if the time text
    needs the exact path."""
    time_col = batch.column(include[0]) if hasattr(batch, "column") else batch[include[0]]
    tick = plan.layout.tick_ns
    if tick == 1:
        t_ns = arrow_to_numpy(time_col, np.int64)
    else:
        converted = _decimal_ticks_to_ns(time_col, tick)
        if converted is None:
            return None
        t_ns = converted
    columns = [arrow_to_numpy(batch.column(name), np.float64) for name in include[1:]]
    return t_ns, columns


def _first_nonfinite(columns: list[FloatArray]) -> tuple[int, int] | None:
    """(row, column position) of the first non-finite value, or ``None``."""
    best: tuple[int, int] | None = None
    for j, col in enumerate(columns):
        bad = ~np.isfinite(col)
        if bad.any():
            row = int(np.argmax(bad))
            if best is None or row < best[0]:
                best = (row, j)
    return best


def _line_text(path: Path, line: int) -> str:
    with _open_binary(path) as stream:
        for k, raw_line in enumerate(stream, start=1):
            if k == line:
                return raw_line.decode("utf-8", errors="replace").rstrip("\r\n")
    return ""


def _nonfinite_error(path: Path, line: int, plan: _Plan, j: int, count: int) -> LogError:
    col = plan.value_columns[j]
    cells = _split_cells(_line_text(path, line), plan.layout.delimiter)
    cell = cells[col].strip() if col < len(cells) else ""
    return LogError(
        f"column {plan.names[col]!r}: expected a finite number, got {_shown(cell)}"
        + (f" ({count} such cells in this block)" if count > 1 else ""),
        path=path,
        line=line,
    )


def _read_stream_fast(
    path: Path, data_offset: int, plan: _Plan, line_no: int, capacity: int
) -> RawLog | None:
    """Stream the data lines (from byte ``data_offset`` of the text) through pyarrow's
    CSV reader; ``None`` when it rejects any of them (then the exact block reader takes
    over). Row k is line ``line_no + 1 + k``: blank lines are not skipped and cells hold
    no newlines."""
    import pyarrow as pa
    import pyarrow.csv as pacsv

    read_options, parse_options, convert_options, include = _arrow_options(plan)
    sink = _Sink(plan, capacity)
    locator = LineLocator()
    locator.add(0, line_no + 1, None)
    previous: int | None = None
    source: Any
    with path.open("rb") as probe:
        is_gzip = probe.read(2) == b"\x1f\x8b"
    if not is_gzip:
        source = pa.OSFile(str(path))
        source.seek(data_offset)
    else:
        source = pa.input_stream(str(path), compression="gzip")
        source.read(data_offset)
    try:
        reader = pacsv.open_csv(
            source,
            read_options=read_options,
            parse_options=parse_options,
            convert_options=convert_options,
        )
        for batch in reader:
            arrays = _batch_arrays(batch, plan, include)
            if arrays is None:
                return None
            t_ns, columns = arrays
            bad = _first_nonfinite(columns)
            if bad is not None:
                row, j = bad
                count = int(sum((~np.isfinite(c)).sum() for c in columns))
                raise _nonfinite_error(path, line_no + 1 + sink.rows + row, plan, j, count)
            check_increasing(t_ns, previous, sink.rows, locator, path)
            if t_ns.size:
                previous = int(t_ns[-1])
                sink.append(t_ns, columns)
    except pa.ArrowException:  # invalid text, or a conversion arrow does not do
        return None
    finally:
        source.close()
        pa.default_memory_pool().release_unused()  # give the parser's buffers back
    return sink.finish(plan, locator)


def _read_blocks(stream: IO[bytes], path: Path, plan: _Plan, line_no: int, capacity: int) -> RawLog:
    locator = LineLocator()
    sink = _Sink(plan, capacity)
    previous: int | None = None
    carry = b""
    done = False
    while not done:
        chunk = stream.read(BLOCK_BYTES)
        if chunk:
            data = carry + chunk
            cut = data.rfind(b"\n")
            if cut < 0:
                carry = data
                continue
            carry = data[cut + 1 :]
            data = data[: cut + 1]
            last = data.rfind(b"\n", 0, len(data) - 1)
            if not data[last + 1 :].strip():  # blank lines may end the file: decide later
                trailing = _TRAILING_BLANK_LINES.search(data)
                if trailing is not None:
                    carry = data[trailing.start() + 1 :] + carry
                    data = data[: trailing.start() + 1]
        else:
            done = True
            data = carry
            if not data.strip():
                break
            data = data.rstrip(b" \t\r\n") + b"\n"
        if not data:
            continue
        block, kept_lines = _parse_block(data, line_no + 1, plan, path)
        # Without comments every line of a block is a row (blank lines are errors).
        n_lines = data.count(b"\n") if kept_lines is not None else block.t_ns.size
        locator.add(sink.rows, line_no + 1, kept_lines)
        check_increasing(block.t_ns, previous, sink.rows, locator, path)
        if block.t_ns.size:
            previous = int(block.t_ns[-1])
            sink.append(block.t_ns, block.columns)
        line_no += n_lines
    return sink.finish(plan, locator)


@dataclass
class _Block:
    t_ns: IntArray  # (n,)
    columns: list[FloatArray]  # (n,) each, in plan.value_columns order


_WS_EDGES = re.compile(rb"(?m)^[ \t]+|[ \t]+(?=\r?$)")
_WS_RUNS = re.compile(rb"[ \t]+")


def _drop_comment_lines(data: bytes, first_line: int, comment: str) -> tuple[bytes, IntArray]:
    marker = comment.encode("utf-8")
    lines = data.split(b"\n")[:-1]
    kept = [(k, ln) for k, ln in enumerate(lines) if not ln.lstrip().startswith(marker)]
    kept_lines = np.array([first_line + k for k, _ in kept], dtype=np.int64)
    return b"".join(ln + b"\n" for _, ln in kept), kept_lines


def _parse_block(
    data: bytes, first_line: int, plan: _Plan, path: Path
) -> tuple[_Block, IntArray | None]:
    """Parse a block of whole lines; returns the block and, if comments were dropped,
    the line number of each row."""
    lay = plan.layout
    kept_lines: IntArray | None = None
    text = data
    if lay.comment is not None and lay.comment.encode("utf-8") in data:
        text, kept_lines = _drop_comment_lines(data, first_line, lay.comment)
    if lay.delimiter is None:
        text = _WS_RUNS.sub(b",", _WS_EDGES.sub(b"", text))
    block = _parse_fast(text, plan)
    if block is None:
        block = _parse_exact(data, first_line, plan, path)
        return block, kept_lines
    _check_finite(block, first_line, kept_lines, plan, path)
    return block, kept_lines


def _parse_fast(text: bytes, plan: _Plan) -> _Block | None:
    """Parse with pyarrow; ``None`` when pyarrow rejects anything in the block."""
    import pyarrow as pa
    import pyarrow.csv as pacsv

    read_options, parse_options, convert_options, include = _arrow_options(plan)
    try:
        table = pacsv.read_csv(
            io.BytesIO(text),
            read_options=read_options,
            parse_options=parse_options,
            convert_options=convert_options,
        )
    except pa.ArrowException:  # invalid text, or a conversion arrow does not do
        return None
    arrays = _batch_arrays(table, plan, include)
    if arrays is None:
        return None
    return _Block(*arrays)


def _decimal_ticks_to_ns(column: Any, tick: int) -> IntArray | None:
    """Exact int64 ns from decimal text in ticks of ``tick`` ns; ``None`` when some cell
    needs the exact slow path (exponent, blanks, more digits than ns resolve, overflow,
    junk).

    Works on the string array's buffers with numpy (digit by digit, never through
    float64): pyarrow's compute functions with Python scalars would import pandas.
    """
    chunks = column.chunks if hasattr(column, "chunks") else [column]
    parts: list[IntArray] = []
    for chunk in chunks:
        part = _decimal_chunk(chunk, tick)
        if part is None:
            return None
        parts.append(part)
    if not parts:
        return np.empty(0, dtype=np.int64)
    return parts[0] if len(parts) == 1 else np.concatenate(parts)


_POW10 = 10 ** np.arange(19, dtype=np.int64)


def _decimal_chunk(chunk: Any, tick: int) -> IntArray | None:
    n = len(chunk)
    if n == 0:
        return np.empty(0, dtype=np.int64)
    if chunk.null_count:
        return None
    _, offset_buffer, data_buffer = chunk.buffers()
    offsets = np.frombuffer(offset_buffer, dtype=np.int32, count=n + 1, offset=chunk.offset * 4)
    lengths = (offsets[1:] - offsets[:-1]).astype(np.int64)
    width = int(lengths.max())
    if width == 0 or width > 40 or data_buffer is None:
        return None
    data = np.frombuffer(data_buffer, dtype=np.uint8)
    position = np.arange(width)
    inside = position < lengths[:, None]
    index = np.minimum(offsets[:-1, None].astype(np.int64) + position, data.size - 1)
    chars = np.where(inside, data[index], 0).astype(np.int64)
    negative = chars[:, 0] == ord("-")
    body = inside.copy()
    body[:, 0] &= ~(negative | (chars[:, 0] == ord("+")))
    is_dot = body & (chars == ord("."))
    is_digit = body & (chars >= ord("0")) & (chars <= ord("9"))
    dots = is_dot.sum(axis=1)
    if np.any(dots > 1) or np.any(body & ~is_digit & ~is_dot):
        return None  # junk, blanks, an exponent: the exact path decides
    dot_at = np.where(dots == 1, np.argmax(is_dot, axis=1), lengths)[:, None]
    int_digits = is_digit & (position < dot_at)
    frac_digits = is_digit & (position > dot_at)
    n_int = int_digits.sum(axis=1)
    if np.any(n_int + frac_digits.sum(axis=1) == 0) or np.any(n_int > 18):
        return None
    digit = chars - ord("0")
    # integer part: the k-th digit from the dot weighs 10**k
    weight = np.clip(dot_at - 1 - position, 0, 18)
    int_value = np.where(int_digits, digit * _POW10[weight], 0).sum(axis=1)
    frac_value = np.zeros(n, dtype=np.int64)
    if frac_digits.any():
        resolution = len(str(tick)) - 1  # fraction digits one tick resolves
        if tick != 10**resolution:
            return None
        frac_place = position - dot_at - 1  # 0 for the first digit after the dot
        if np.any(frac_digits & (frac_place >= resolution) & (digit != 0)):
            return None  # finer than 1 ns: rounding is the exact path's job
        kept = frac_digits & (frac_place < resolution)
        exponent = np.clip(resolution - 1 - frac_place, 0, 18)
        frac_value = np.where(kept, digit * _POW10[exponent], 0).sum(axis=1)
    if np.any(int_value > (np.iinfo(np.int64).max - frac_value) // tick):
        return None
    total: IntArray = int_value * tick + frac_value
    total[negative] = -total[negative]
    return total


def _check_finite(
    block: _Block,
    first_line: int,
    kept_lines: IntArray | None,
    plan: _Plan,
    path: Path,
) -> None:
    bad = _first_nonfinite(block.columns)
    if bad is None:
        return
    row, j = bad
    line = int(kept_lines[row]) if kept_lines is not None else first_line + row
    count = int(sum((~np.isfinite(c)).sum() for c in block.columns))
    raise _nonfinite_error(path, line, plan, j, count)


def _parse_exact(data: bytes, first_line: int, plan: _Plan, path: Path) -> _Block:
    """Line-by-line parse of a block: reads it or raises on the first bad line."""
    lay = plan.layout
    tick = lay.tick_ns
    lines = data.split(b"\n")
    if lines and lines[-1] == b"":
        lines.pop()
    t_list: list[int] = []
    v_list: list[list[float]] = []
    cols = plan.value_columns
    for k, raw_line in enumerate(lines):
        line = first_line + k
        text = raw_line.decode("utf-8", errors="replace").rstrip("\r")
        if _is_comment(text, lay.comment):
            continue
        if not text.strip():
            raise LogError(f"empty line; expected {plan.n_columns} cells", path=path, line=line)
        try:
            cells = _split_cells(text, lay.delimiter)
        except csv.Error as exc:
            raise LogError(f"cannot split the line: {exc}", path=path, line=line) from exc
        if len(cells) != plan.n_columns:
            raise LogError(
                f"expected {plan.n_columns} cells (as the header), got {len(cells)}",
                path=path,
                line=line,
            )
        t_list.append(_time_cell(cells[plan.time].strip(), tick, plan.names[plan.time], path, line))
        v_list.append([_float_cell(cells[c].strip(), plan.names[c], path, line) for c in cols])
    values = np.array(v_list, dtype=np.float64).reshape(len(v_list), len(cols))
    return _Block(np.array(t_list, dtype=np.int64), [values[:, j] for j in range(len(cols))])


def _float_cell(cell: str, name: str, path: Path, line: int) -> float:
    if _FLOAT.fullmatch(cell):
        value = float(cell)
        if np.isfinite(value):
            return value
    if not cell:
        raise LogError(f"column {name!r}: empty cell, expected a number", path=path, line=line)
    if _NONFINITE.fullmatch(cell):
        raise LogError(
            f"column {name!r}: expected a finite number, got {_shown(cell)}", path=path, line=line
        )
    raise LogError(f"column {name!r}: expected a number, got {_shown(cell)}", path=path, line=line)


def _time_cell(cell: str, tick: int, name: str, path: Path, line: int) -> int:
    if not cell:
        raise LogError(f"column {name!r}: empty timestamp", path=path, line=line)
    if tick == 1:
        if not _INT.fullmatch(cell):
            raise LogError(
                f"column {name!r}: expected integer nanoseconds, got {_shown(cell)} "
                "(for another time unit give it explicitly, e.g. --time-unit s)",
                path=path,
                line=line,
            )
        value = int(cell)
    else:
        if not _DECIMAL.fullmatch(cell):
            raise LogError(
                f"column {name!r}: expected a time in ticks of {tick} ns, got {_shown(cell)}",
                path=path,
                line=line,
            )
        exact = decimal.Decimal(cell) * tick
        value = int(exact.to_integral_value(rounding=decimal.ROUND_HALF_EVEN))
    if not -(2**63) <= value < 2**63:
        raise LogError(
            f"column {name!r}: timestamp {cell!r} does not fit int64 nanoseconds",
            path=path,
            line=line,
        )
    return value


def arrow_to_numpy(array: Any, dtype: Any) -> npt.NDArray[Any]:
    """A pyarrow (chunked) array of fixed-width numbers as a numpy array, without nulls.

    Reads the data buffers directly: pyarrow's own ``to_numpy`` imports pandas (about a
    second), which the log readers avoid. Nulls must have been excluded beforehand.

    Parameters
    ----------
    array
        ``pyarrow.Array`` or ``pyarrow.ChunkedArray`` of an integer or floating type.
    dtype
        The numpy dtype of that type (e.g. ``np.int64`` for ``int64``).
    """
    chunks = array.chunks if hasattr(array, "chunks") else [array]
    parts = []
    for chunk in chunks:
        if chunk.null_count:
            raise ValueError("array holds nulls")
        width = np.dtype(dtype).itemsize
        buffer = chunk.buffers()[1]
        parts.append(
            np.frombuffer(buffer, dtype=dtype, count=len(chunk), offset=chunk.offset * width)
            if len(chunk)
            else np.empty(0, dtype=dtype)
        )
    if len(parts) == 1:
        return parts[0]
    return np.concatenate(parts) if parts else np.empty(0, dtype=dtype)


# --------------------------------------------------------------------------- parquet


def _read_parquet(path: Path, layout: LogLayout | None) -> RawLog:
    import pyarrow as pa
    import pyarrow.compute as pc
    import pyarrow.parquet as pq

    try:
        # pre_buffer=False: with read-ahead pyarrow buffers most of the file at once
        # (about 1.8x the arrays of a 24-h log), which its allocator then keeps.
        parquet = pq.ParquetFile(path, pre_buffer=False)
    except (pa.ArrowException, OSError) as exc:
        raise LogError(f"not a readable Parquet file: {exc}", path=path) from exc
    names = list(parquet.schema_arrow.names)
    plan = _resolve(names, layout, path, None)
    tick = plan.layout.tick_ns
    wanted = [plan.time, *plan.value_columns]
    locator = RowLocator("row")
    sink = _Sink(plan, parquet.metadata.num_rows)
    previous: int | None = None
    notes: list[str] = []
    for batch in parquet.iter_batches(batch_size=1 << 16, columns=[names[c] for c in wanted]):
        t_col = batch.column(0)
        if t_col.null_count:
            first_null = arrow_to_numpy(pc.indices_nonzero(t_col.is_null()), np.uint64)[0]
            index = sink.rows + int(first_null)
            raise LogError(f"row {index + 1}: empty timestamp", path=path)
        t_ns = _parquet_time(t_col, tick, plan.names[plan.time], path, notes)
        k = len(plan.value_columns)
        # the batch's columns as numpy views of arrow's buffers (no copy for float64):
        # the sink copies each once into the log's arrays
        values: list[FloatArray] = []
        for j in range(k):
            col = batch.column(1 + j)
            name = plan.names[plan.value_columns[j]]
            if not (pa.types.is_floating(col.type) or pa.types.is_integer(col.type)):
                raise LogError(
                    f"column {name!r}: expected numbers, found type {col.type}", path=path
                )
            if col.null_count:
                first_null = arrow_to_numpy(pc.indices_nonzero(col.is_null()), np.uint64)[0]
                raise LogError(
                    f"row {sink.rows + int(first_null) + 1}: column {name!r}: empty cell, "
                    "expected a number",
                    path=path,
                )
            values.append(arrow_to_numpy(col.cast(pa.float64()), np.float64))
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
                f"row {sink.rows + row + 1}: column {name!r}: expected a finite number, "
                f"got {float(values[j][row])!r}",
                path=path,
            )
        check_increasing(t_ns, previous, sink.rows, locator, path)
        if t_ns.size:
            previous = int(t_ns[-1])
            sink.append(t_ns, values)
    raw = sink.finish(plan, locator)
    raw.notes.extend(notes)
    return raw


def _parquet_time(column: Any, tick: int, name: str, path: Path, notes: list[str]) -> IntArray:
    import pyarrow as pa

    kind = column.type
    if pa.types.is_timestamp(kind):
        return arrow_to_numpy(column.cast(pa.timestamp("ns")).cast(pa.int64()), np.int64)
    if pa.types.is_integer(kind):
        ticks = arrow_to_numpy(column.cast(pa.int64()), np.int64)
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


__all__ = [
    "ACCEL_COLUMNS",
    "GYRO_COLUMNS",
    "TEMPERATURE_COLUMN",
    "TIMESTAMP_COLUMN",
    "Locator",
    "LogInspection",
    "RawLog",
    "RowLocator",
    "inspect_log",
    "read_log",
]
