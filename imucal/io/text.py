"""Text logs (``.csv``, ``.csv.gz``, ``.txt`` ...) read into a :class:`~imucal.io.raw.RawLog`.

A text log with a one-character delimiter and no comment marker streams through
pyarrow's CSV reader (multi-threaded, correctly rounded floats) straight into
preallocated output arrays, with exact types: timestamps go to int64 directly, and
decimal seconds are converted digit by digit, never through float64
(:func:`imucal.io.arrow.decimal_ticks_to_ns`). Row k is line k after the header, so NaN
cells and bad timestamps are located exactly on this path. When pyarrow rejects anything
(a wrong column count, a non-numeric cell, ``+5``), the file is read again in blocks of a
few MB, each parsed by pyarrow and, if rejected, line by line in Python
(:func:`imucal.io.cells.parse_exact`), which either reads it or names the first bad
line. Whitespace-delimited and commented files take that block path from the start.
Memory stays bounded by the output arrays plus one block.
"""

from __future__ import annotations

import gzip
import io
import re
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any

import numpy as np

from imucal.errors import LogError
from imucal.io.arrow import arrow_to_numpy, decimal_ticks_to_ns
from imucal.io.cells import Block, is_comment, parse_exact, split_cells
from imucal.io.columns import ColumnPlan, ColumnSink, resolve_columns, shown_cell
from imucal.io.gzipped import arrow_gzip_stream, open_gzip
from imucal.io.layout import LogLayout
from imucal.io.logs import FloatArray, IntArray
from imucal.io.raw import LineLocator, RawLog, check_increasing

__all__ = ["BLOCK_BYTES", "read_text"]

BLOCK_BYTES = 8 << 20
"""Size of the text blocks handed to the CSV parser."""

_TRAILING_BLANK_LINES = re.compile(rb"\n(?:[ \t\r]*\n)+\Z")
_WS_EDGES = re.compile(rb"(?m)^[ \t]+|[ \t]+(?=\r?$)")
_WS_RUNS = re.compile(rb"[ \t]+")


def read_text(path: Path, layout: LogLayout | None, *, block_bytes: int = BLOCK_BYTES) -> RawLog:
    """Read a text log (plain or gzip) of the given layout.

    Parameters
    ----------
    path
        The file.
    layout
        Its columns, units, delimiter, comment marker and header lines; ``None``: EuRoC.
    block_bytes
        Size of the blocks of the exact (block by block) path, bytes.

    Returns
    -------
    RawLog
        Columns in the file's units; timestamps int64 ns, checked to strictly increase.

    Raises
    ------
    LogError
        Unreadable file, missing columns, bad cells or timestamps, naming file and line.
    """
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
            return _read_blocks(stream, path, plan, line_no, capacity, block_bytes)
    except (OSError, EOFError, gzip.BadGzipFile) as exc:
        raise LogError(f"cannot read: {exc}", path=path) from exc


def _is_gzip(path: Path) -> bool:
    with path.open("rb") as probe:
        return probe.read(2) == b"\x1f\x8b"


def _open_binary(path: Path) -> IO[bytes]:
    if _is_gzip(path):
        return open_gzip(path)
    return path.open("rb")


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
) -> tuple[ColumnPlan, int, int]:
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
        if is_comment(text, lay.comment) or not text.strip():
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
    names = split_cells(first, lay.delimiter)
    if not lay.header:
        names = [""] * len(names)
        stream.seek(offset)
    plan = resolve_columns(names, layout, path, header_line)
    return plan, offset, line_no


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


# ------------------------------------------------------------------- pyarrow's CSV parser


def _arrow_options(plan: ColumnPlan) -> tuple[Any, Any, Any, list[str]]:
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
            include_columns=list(dict.fromkeys(include)),  # a series may fill 3 slots
            null_values=[],
            strings_can_be_null=False,
            quoted_strings_can_be_null=False,
        ),
        include,
    )


def _batch_arrays(
    batch: Any, plan: ColumnPlan, include: list[str]
) -> tuple[IntArray, list[FloatArray]] | None:
    """Times (int64 ns) and value columns of a pyarrow batch; ``None`` if the time text
    needs the exact path."""
    time_col = batch.column(include[0]) if hasattr(batch, "column") else batch[include[0]]
    tick = plan.layout.tick_ns
    if tick == 1:
        t_ns = arrow_to_numpy(time_col, np.int64)
    else:
        converted = decimal_ticks_to_ns(time_col, tick)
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


def _nonfinite_error(path: Path, line: int, plan: ColumnPlan, j: int, count: int) -> LogError:
    col = plan.value_columns[j]
    cells = split_cells(_line_text(path, line), plan.layout.delimiter)
    cell = cells[col].strip() if col < len(cells) else ""
    return LogError(
        f"column {plan.names[col]!r}: expected a finite number, got {shown_cell(cell)}"
        + (f" ({count} such cells in this block)" if count > 1 else ""),
        path=path,
        line=line,
    )


def _check_finite(
    columns: list[FloatArray],
    path: Path,
    plan: ColumnPlan,
    first_line: int,
    kept_lines: IntArray | None = None,
) -> None:
    """Raise on the first non-finite value: row k is line ``first_line + k``, or
    ``kept_lines[k]`` when given."""
    bad = _first_nonfinite(columns)
    if bad is None:
        return
    row, j = bad
    line = int(kept_lines[row]) if kept_lines is not None else first_line + row
    count = int(sum((~np.isfinite(c)).sum() for c in columns))
    raise _nonfinite_error(path, line, plan, j, count)


# ------------------------------------------------------------------- the fast stream


def _arrow_source(path: Path, data_offset: int) -> Any:
    """A pyarrow input stream of the text (gzip decompressed) from byte ``data_offset``."""
    import pyarrow as pa

    source: Any
    if not _is_gzip(path):
        source = pa.OSFile(str(path))
        source.seek(data_offset)
    else:
        source = arrow_gzip_stream(path)  # ISA-L's inflate when installed
        source.read(data_offset)
    return source


def _read_stream_fast(
    path: Path, data_offset: int, plan: ColumnPlan, line_no: int, capacity: int
) -> RawLog | None:
    """Stream the data lines (from byte ``data_offset`` of the text) through pyarrow's
    CSV reader; ``None`` when it rejects any of them (then the exact block reader takes
    over). Row k is line ``line_no + 1 + k``: blank lines are not skipped and cells hold
    no newlines."""
    import pyarrow as pa
    import pyarrow.csv as pacsv

    read_options, parse_options, convert_options, include = _arrow_options(plan)
    sink = ColumnSink(plan, capacity)
    locator = LineLocator()
    locator.add(0, line_no + 1, None)
    previous: int | None = None
    source = _arrow_source(path, data_offset)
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
            _check_finite(columns, path, plan, line_no + 1 + sink.rows)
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


# ------------------------------------------------------------------- block by block


def _read_blocks(
    stream: IO[bytes], path: Path, plan: ColumnPlan, line_no: int, capacity: int, block_bytes: int
) -> RawLog:
    locator = LineLocator()
    sink = ColumnSink(plan, capacity)
    previous: int | None = None
    for data in _whole_line_blocks(stream, block_bytes):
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


def _whole_line_blocks(stream: IO[bytes], block_bytes: int) -> Iterator[bytes]:
    """The rest of the stream in blocks of about ``block_bytes`` of whole lines; blank
    lines that end the file are dropped (they are errors anywhere else)."""
    carry = b""
    while chunk := stream.read(block_bytes):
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
        if data:
            yield data
    if carry.strip():
        yield carry.rstrip(b" \t\r\n") + b"\n"


def _drop_comment_lines(data: bytes, first_line: int, comment: str) -> tuple[bytes, IntArray]:
    marker = comment.encode("utf-8")
    lines = data.split(b"\n")[:-1]
    kept = [(k, ln) for k, ln in enumerate(lines) if not ln.lstrip().startswith(marker)]
    kept_lines = np.array([first_line + k for k, _ in kept], dtype=np.int64)
    return b"".join(ln + b"\n" for _, ln in kept), kept_lines


def _parse_block(
    data: bytes, first_line: int, plan: ColumnPlan, path: Path
) -> tuple[Block, IntArray | None]:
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
        return parse_exact(data, first_line, plan, path), kept_lines
    _check_finite(block.columns, path, plan, first_line, kept_lines)
    return block, kept_lines


def _parse_fast(text: bytes, plan: ColumnPlan) -> Block | None:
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
    return Block(*arrays)
