"""``read_reference``'s pyarrow parse against its cell-by-cell parse (the reference):
for well-formed files, odd cells and malformed files alike, the same arrays or the
same error (message and line); the bundled encoders read the same both ways."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from imucal.errors import InputError
from imucal.io import reference

ROOT = Path(__file__).resolve().parents[1]


def _outcome(path: Path) -> tuple[str, object]:
    try:
        ref = reference.read_reference(path)
    except InputError as exc:
        return "error", (str(exc), exc.line)
    return "ok", (ref.t_ns, ref.angles_rad)


def _both(path: Path, monkeypatch: pytest.MonkeyPatch) -> tuple[tuple[str, object], ...]:
    fast = _outcome(path)
    with monkeypatch.context() as patch:
        patch.setattr(reference, "_read_reference_arrow", lambda _path: None)
        slow = _outcome(path)
    return fast, slow


def _same(fast: tuple[str, object], slow: tuple[str, object]) -> bool:
    if fast[0] != slow[0]:
        return False
    if fast[0] == "error":
        return fast[1] == slow[1]
    (t_a, a), (t_b, b) = fast[1], slow[1]  # type: ignore[misc]
    return (
        t_a.dtype == t_b.dtype == np.int64
        and np.array_equal(t_a, t_b)
        and list(a) == list(b)
        and all(a[k].dtype == np.float64 and np.array_equal(a[k], b[k]) for k in a)
    )


TIMESTAMPS = ["+3", "-1", " 3", "3 ", "3.0", "0x3", "3e0", "", "003", "99999999999999999999"]
ANGLES = [
    "1.5", " 1.5", "1.5 ", "+1.5", ".5", "5.", "1e5", "1E-5", "1_0", "inf", "nan", "NaN",
    "-0", "0x1p3", "1.5f", "1e400", "1e-400", "0.1000000000000000055511151231257827",
    "   ", '"1.5"', "",
]  # fmt: skip


@pytest.mark.parametrize("cell", TIMESTAMPS)
def test_odd_timestamp_cells(cell: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    for body in (f"1,0.5\n{cell},0.25\n", f"{cell},0.5\n9,0.25\n"):
        path = tmp_path / "encoders.csv"
        path.write_text("#timestamp [ns],j [rad]\n" + body)
        fast, slow = _both(path, monkeypatch)
        assert _same(fast, slow), (body, fast, slow)


@pytest.mark.parametrize("cell", ANGLES)
def test_odd_angle_cells(cell: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    path = tmp_path / "encoders.csv"
    path.write_text(f"#timestamp [ns],j [rad],k [rad]\n1,{cell},0.5\n2,0.25,{cell}\n")
    fast, slow = _both(path, monkeypatch)
    assert _same(fast, slow), (cell, fast, slow)


@pytest.mark.parametrize(
    "body",
    [
        "1,0.5\r\n2,0.25\r\n",  # CRLF
        "1,0.5\n2,0.25\n\n\n",  # trailing blank lines
        "1,0.5\n\n2,0.25\n",  # a blank line inside
        "1,0.5\n2,0.25",  # no final newline
        "1,0.5,\n2,0.25\n",  # an extra cell
        "1\n2,0.25\n",  # a missing cell
        "",  # no data rows
        "2,0.5\n1,0.25\n",  # backwards
        "1,0.5\n1,0.25\n",  # a repeat
    ],
)
def test_malformed_files(body: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    path = tmp_path / "encoders.csv"
    path.write_text("#timestamp [ns],j [rad]\n" + body)
    fast, slow = _both(path, monkeypatch)
    assert _same(fast, slow), (body, fast, slow)


def test_bad_header_and_gzip(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    for header in ("time,j [rad]", "#timestamp [ns],j [deg]", "#timestamp [ns],j [rad],j [rad]"):
        path = tmp_path / "encoders.csv"
        path.write_text(header + "\n1,0.5\n")
        fast, slow = _both(path, monkeypatch)
        assert fast[0] == "error" and _same(fast, slow)
    broken = tmp_path / "encoders.csv.gz"
    broken.write_bytes(b"\x1f\x8b not really gzip")
    fast, slow = _both(broken, monkeypatch)
    assert fast[0] == "error" and _same(fast, slow)


def test_shortest_repr_and_long_decimals_round_alike(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Both parsers round a decimal to the nearest float64: repr, 25 and 12 digits."""
    rng = np.random.default_rng(0)
    values = (rng.normal(size=3000) * 10.0 ** rng.integers(-30, 30, 3000)).tolist()
    for fmt in ("{!r}", "{:.25g}", "{:.12g}"):
        rows = "".join(f"{k + 1},{fmt.format(v)}\n" for k, v in enumerate(values))
        path = tmp_path / "encoders.csv"
        path.write_text("#timestamp [ns],j [rad]\n" + rows)
        assert reference._read_reference_arrow(path) is not None  # the fast parse took it
        fast, slow = _both(path, monkeypatch)
        assert fast[0] == "ok" and _same(fast, slow)


def test_bundled_encoders_read_alike(monkeypatch: pytest.MonkeyPatch) -> None:
    path = ROOT / "sample_logs" / "mechanism" / "run" / "encoders.csv.gz"
    assert reference._read_reference_arrow(path) is not None
    fast, slow = _both(path, monkeypatch)
    assert fast[0] == "ok" and _same(fast, slow)
