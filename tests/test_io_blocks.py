"""The block-wise exact reader agrees with the streaming fast path, at any block size."""

from __future__ import annotations

import gzip
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import imucal.io.readers as readers
from imucal.errors import LogError
from imucal.io.layout import LogLayout
from imucal.io.logs import ImuLog, write_log
from imucal.io.readers import read_log

N = 400
RNG = np.random.default_rng(11)
T = 1_000_000_000 + np.arange(N, dtype=np.int64) * 2_500_000
GYRO = np.round(RNG.normal(0, 0.1, (N, 3)), 6)
ACCEL = np.round(RNG.normal(0, 1, (N, 3)), 6)


def whitespace_file(path: Path) -> list[int]:
    """A whitespace-delimited log with comment lines; returns the line of each sample."""
    lines = ["# exported by a logger", "# t gx gy gz ax ay az", "t gx gy gz ax ay az"]
    sample_lines = []
    for k in range(N):
        if k % 37 == 5:
            lines.append("# resync")
        row = [f"{T[k] / 1e9:.4f}"] + [f"{v:.6f}" for v in (*GYRO[k], *ACCEL[k])]
        sep = "\t" if k % 3 else "   "
        lines.append(sep.join(row))
        sample_lines.append(len(lines))
    path.write_text("\n".join(lines) + "\n")
    return sample_lines


LAYOUT = LogLayout(
    time_column="t",
    gyro_columns=("gx", "gy", "gz"),
    accel_columns=("ax", "ay", "az"),
    delimiter=None,
    comment="#",
    time_unit="s",
)


@settings(
    max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(block=st.integers(16, 20_000))
def test_block_size_does_not_change_the_result(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, block: int
) -> None:
    monkeypatch.setattr(readers, "BLOCK_BYTES", block)
    path = tmp_path / "ws.txt"
    whitespace_file(path)
    log = read_log(path, layout=LAYOUT)
    np.testing.assert_array_equal(log.t_ns, T)
    assert log.gyro is not None
    np.testing.assert_array_equal(log.gyro, GYRO)
    np.testing.assert_array_equal(log.accel, ACCEL)


@settings(
    max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(block=st.integers(16, 5_000), sample=st.integers(1, N - 1), kind=st.sampled_from("xnr"))
def test_errors_at_any_block_boundary(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, block: int, sample: int, kind: str
) -> None:
    monkeypatch.setattr(readers, "BLOCK_BYTES", block)
    path = tmp_path / "ws.txt"
    sample_lines = whitespace_file(path)
    lines = path.read_text().splitlines()
    line = sample_lines[sample]
    cells = lines[line - 1].split()
    if kind == "x":
        cells[4] = "x1"
    elif kind == "n":
        cells[2] = "nan"
    else:
        cells[0] = lines[sample_lines[sample - 1] - 1].split()[0]
    lines[line - 1] = " ".join(cells)
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(LogError) as info:
        read_log(path, layout=LAYOUT)
    assert info.value.line == line


@pytest.mark.parametrize(("suffix", "n"), [(".csv", 300_000), (".csv.gz", 120_000)])
def test_long_log_with_a_bad_last_line(tmp_path: Path, suffix: str, n: int) -> None:
    """Several real-size blocks (8 MB): the error on the last line is found exactly, and
    the good file reads back the same through the streaming path."""
    rng = np.random.default_rng(3)
    t = 1_403_636_579_758_555_392 + np.arange(n, dtype=np.int64) * 10_000_000
    log = ImuLog("big", t, rng.normal(0, 1, (n, 3)), rng.normal(0, 0.01, (n, 3)))
    path = tmp_path / f"big{suffix}"
    write_log(path, log)
    back = read_log(path)
    np.testing.assert_array_equal(back.t_ns, t)
    np.testing.assert_allclose(back.accel, log.accel, rtol=5.1e-10)
    opener = gzip.open if suffix.endswith(".gz") else open
    with opener(path, "rt") as handle:  # type: ignore[operator]
        text = handle.read()
    text = text[: text.rstrip("\n").rfind("\n") + 1] + f"{t[-1]},1,2,3,4,5\n"
    with opener(path, "wt") as handle:  # type: ignore[operator]
        handle.write(text)
    with pytest.raises(LogError, match=r"expected 7 cells .*got 6") as info:
        read_log(path)
    assert info.value.line == n + 1
