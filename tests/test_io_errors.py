"""Every validation error of SPEC §1, with its file, line and message."""

from __future__ import annotations

import gzip
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import imucal.io.readers as readers
from imucal.errors import LogError
from imucal.io.logs import ImuLog, euroc_header, write_log
from imucal.io.readers import inspect_log, read_log

T0 = 1403636579758555392
DT = 10_000_000


def good_lines(n: int = 40, *, gyro: bool = True) -> list[str]:
    header = ",".join(euroc_header(has_gyro=gyro, has_temperature=False))
    rows = []
    for k in range(n):
        cells = [str(T0 + k * DT)] + [f"{0.1 * k + j:.4f}" for j in range(6 if gyro else 3)]
        rows.append(",".join(cells))
    return [header, *rows]


def write_lines(path: Path, lines: list[str]) -> Path:
    text = "\n".join(lines) + "\n"
    if path.name.endswith(".gz"):
        with gzip.open(path, "wt") as handle:
            handle.write(text)
    else:
        path.write_text(text)
    return path


Edit = Callable[[list[str]], None]


def _set(line: int, text: str) -> Edit:
    def edit(lines: list[str]) -> None:
        lines[line - 1] = text

    return edit


def _cell(line: int, column: int, value: str) -> Edit:
    def edit(lines: list[str]) -> None:
        cells = lines[line - 1].split(",")
        cells[column] = value
        lines[line - 1] = ",".join(cells)

    return edit


def _copy_time(line: int, source: int) -> Edit:
    def edit(lines: list[str]) -> None:
        cells = lines[line - 1].split(",")
        cells[0] = lines[source - 1].split(",")[0]
        lines[line - 1] = ",".join(cells)

    return edit


def _delete(line: int) -> Edit:
    def edit(lines: list[str]) -> None:
        del lines[line - 1]

    return edit


CASES: list[tuple[str, Edit, int, str]] = [
    ("wrong column count", _set(6, "1403636579808555392,1,2,3"), 6, "expected 7 cells"),
    ("too many columns", _set(9, good_lines()[8] + ",4"), 9, "expected 7 cells .*got 8"),
    (
        "nan cell",
        _cell(7, 4, "nan"),
        7,
        r"'a_RS_S_x \[m s\^-2\]': expected a finite number, got 'nan'",
    ),
    ("NaN cell", _cell(7, 2, "NaN"), 7, r"w_RS_S_y.*finite number, got 'NaN'"),
    ("inf cell", _cell(8, 6, "-inf"), 8, r"a_RS_S_z.*finite number, got '-inf'"),
    ("empty cell", _cell(8, 5, ""), 8, r"'a_RS_S_y \[m s\^-2\]': empty cell"),
    ("blank cell", _cell(8, 5, "  "), 8, r"a_RS_S_y.*empty cell"),
    (
        "non-numeric",
        _cell(9, 1, "abc"),
        9,
        r"'w_RS_S_x \[rad s\^-1\]': expected a number, got 'abc'",
    ),
    ("underscore digits", _cell(9, 1, "1_0"), 9, "expected a number, got '1_0'"),
    ("hex", _cell(9, 1, "0x10"), 9, "expected a number, got '0x10'"),
    ("float time", _cell(10, 0, "1403636579.85"), 10, "expected integer nanoseconds.*--time-unit"),
    ("empty time", _cell(10, 0, ""), 10, "empty timestamp"),
    ("repeated time", _copy_time(11, 10), 11, "repeats the previous timestamp .* on line 10"),
    ("backwards time", _copy_time(12, 10), 12, "goes backwards .* on line 11"),
    ("gap", _delete(13), 13, r"gap of 0\.02 s before t = 1403636579878555392 ns.*--allow-gaps"),
    ("empty line", _set(14, ""), 14, "empty line"),
    ("whitespace line", _set(14, "   "), 14, "empty line"),
    ("unbalanced quote", _set(15, '"1403636579898555392,1,2,3,4,5,6'), 15, "expected 7 cells"),
]


@pytest.mark.parametrize("suffix", [".csv", ".csv.gz"])
@pytest.mark.parametrize(("name", "edit", "line", "message"), CASES, ids=[c[0] for c in CASES])
def test_text_errors_name_file_and_line(
    tmp_path: Path, suffix: str, name: str, edit: Edit, line: int, message: str
) -> None:
    lines = good_lines()
    edit(lines)
    path = write_lines(tmp_path / f"imu{suffix}", lines)
    with pytest.raises(LogError, match=message) as info:
        read_log(path)
    assert info.value.path == path
    assert info.value.line == line
    assert str(info.value).startswith(f"{path}, line {line}: ")


@pytest.mark.parametrize(("name", "edit", "line", "message"), CASES, ids=[c[0] for c in CASES])
def test_errors_in_a_later_block_keep_their_line(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, name: str, edit: Edit, line: int, message: str
) -> None:
    monkeypatch.setattr(readers, "BLOCK_BYTES", 97)  # blocks of one or two lines
    lines = good_lines(30)
    edit(lines)
    path = write_lines(tmp_path / "imu.csv", lines)
    with pytest.raises(LogError, match=message) as info:
        read_log(path)
    assert info.value.line == line


def test_gap_allowed_and_noted(tmp_path: Path) -> None:
    lines = good_lines()
    del lines[12]
    path = write_lines(tmp_path / "gap.csv", lines)
    log = read_log(path, allow_gaps=True)
    assert log.n_samples == 39
    assert any("1 gap" in note for note in log.notes)
    inspection = inspect_log(path)
    assert [g.index for g in inspection.gaps] == [10]
    assert inspection.gap_lines == [13]
    assert inspection.gap_error is not None and inspection.gap_error.line == 13
    # a looser threshold accepts the doubled interval
    assert read_log(path, max_interval_factor=2.5).n_samples == 39


def test_missing_file_and_empty_file(tmp_path: Path) -> None:
    with pytest.raises(LogError, match="no such file"):
        read_log(tmp_path / "nope.csv")
    (tmp_path / "empty.csv").write_text("")
    with pytest.raises(LogError, match="empty"):
        read_log(tmp_path / "empty.csv")
    (tmp_path / "header.csv").write_text(good_lines()[0] + "\n")
    with pytest.raises(LogError, match="no samples"):
        read_log(tmp_path / "header.csv")


def test_missing_and_partial_columns(tmp_path: Path) -> None:
    header = euroc_header(has_gyro=True, has_temperature=False)
    path = tmp_path / "a.csv"
    path.write_text(",".join(header[:2] + header[4:]) + "\n1,2,3,4,5\n")
    with pytest.raises(LogError, match="gyroscope columns incomplete") as info:
        read_log(path)
    assert info.value.line == 1
    path.write_text("time,ax,ay,az\n1,2,3,4\n")
    with pytest.raises(LogError, match=r"columns found: 'time', 'ax', 'ay', 'az'.*--time-column"):
        read_log(path)


def test_trailing_blank_lines_and_crlf_are_fine(tmp_path: Path) -> None:
    lines = good_lines(10)
    path = tmp_path / "crlf.csv"
    path.write_bytes(("\r\n".join(lines) + "\r\n\r\n  \n").encode())
    log = read_log(path)
    assert log.n_samples == 10
    np.testing.assert_array_equal(log.t_ns, T0 + np.arange(10) * DT)
    path.write_bytes(("\n".join(lines)).encode())  # no final newline
    assert read_log(path).n_samples == 10


def test_exact_path_reads_what_pyarrow_rejects(tmp_path: Path) -> None:
    lines = good_lines(10)
    lines[3] = lines[3].replace(f"{T0 + 2 * DT}", f"+{T0 + 2 * DT}")
    path = write_lines(tmp_path / "plus.csv", lines)
    log = read_log(path)
    assert log.t_ns[2] == T0 + 2 * DT


def _parquet(path: Path, frame: pd.DataFrame) -> Path:
    frame.to_parquet(path, index=False)
    return path


def test_parquet_errors_name_the_row(tmp_path: Path) -> None:
    n = 20
    t = T0 + np.arange(n, dtype=np.int64) * DT
    log = ImuLog("p", t, np.ones((n, 3)), np.zeros((n, 3)))
    write_log(tmp_path / "good.parquet", log)
    frame = pd.read_parquet(tmp_path / "good.parquet")

    bad = frame.copy()
    bad.loc[5, "a_RS_S_x [m s^-2]"] = np.nan
    with pytest.raises(LogError, match=r"row 6: column 'a_RS_S_x \[m s\^-2\]': empty cell"):
        read_log(_parquet(tmp_path / "null.parquet", bad))  # pandas stores NaN as null

    table = pa.Table.from_pandas(frame, preserve_index=False)
    column = table.column("a_RS_S_z [m s^-2]").to_numpy().copy()
    column[11] = np.inf
    table = table.set_column(6, "a_RS_S_z [m s^-2]", pa.array(column))
    pq.write_table(table, tmp_path / "inf.parquet")
    with pytest.raises(LogError, match=r"row 12: column 'a_RS_S_z \[m s\^-2\]': expected a finite"):
        read_log(tmp_path / "inf.parquet")

    bad = frame.copy()
    stamps = bad["#timestamp [ns]"].to_numpy().copy()
    stamps[7] = stamps[6]
    bad["#timestamp [ns]"] = stamps
    with pytest.raises(LogError, match=r"row 8: timestamp .* repeats .* row 7"):
        read_log(_parquet(tmp_path / "rep.parquet", bad))

    bad = frame.drop(index=9)
    with pytest.raises(LogError, match=r"row 10: gap of 0\.02 s"):
        read_log(_parquet(tmp_path / "gap.parquet", bad))

    bad = frame.astype({"#timestamp [ns]": "float64"})
    with pytest.raises(LogError, match="expected integer nanoseconds"):
        read_log(_parquet(tmp_path / "float.parquet", bad))

    bad = frame.astype({"a_RS_S_y [m s^-2]": str})
    with pytest.raises(LogError, match="expected numbers"):
        read_log(_parquet(tmp_path / "str.parquet", bad))

    (tmp_path / "junk.parquet").write_text("not parquet")
    with pytest.raises(LogError, match="not a readable Parquet file"):
        read_log(tmp_path / "junk.parquet")


def test_bad_gzip_is_a_log_error(tmp_path: Path) -> None:
    path = tmp_path / "x.csv.gz"
    full = gzip.compress(("\n".join(good_lines()) + "\n").encode())
    path.write_bytes(full[: len(full) // 2])
    with pytest.raises(LogError, match="cannot read"):
        read_log(path)


@settings(
    max_examples=30, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    line=st.integers(2, 41),
    column=st.integers(0, 6),
    junk=st.sampled_from(["x", "", "nan", "1e", "--1"]),
)
def test_any_bad_cell_is_found_at_its_line(
    tmp_path: Path, line: int, column: int, junk: str
) -> None:
    lines = good_lines()
    _cell(line, column, junk)(lines)
    path = write_lines(tmp_path / "h.csv", lines)
    with pytest.raises(LogError) as info:
        read_log(path)
    assert info.value.line == line
