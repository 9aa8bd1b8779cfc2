"""gzip input through ISA-L (:mod:`imucal.io.gzipped`): the same bytes as the standard
module, the same kinds of error for corrupt and truncated files, and the standard module
when ``isal`` cannot be imported; the log and truth readers give the same arrays."""

from __future__ import annotations

import builtins
import gzip
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from imucal.io import gzipped

ROOT = Path(__file__).resolve().parents[1]


def _payload() -> bytes:
    rng = np.random.default_rng(0)
    lines = [f"{k},{v!r}\n" for k, v in enumerate(rng.normal(size=20_000).tolist())]
    return "".join(lines).encode()


def test_isal_is_used_and_gives_the_same_bytes(tmp_path: Path) -> None:
    data = _payload()
    path = tmp_path / "x.csv.gz"
    # two members, as `cat a.gz b.gz` makes
    path.write_bytes(gzip.compress(data[:70_000]) + gzip.compress(data[70_000:]))
    assert gzipped.gzip_module().__name__ == "isal.igzip"
    with gzipped.open_gzip(path) as stream:
        assert stream.read() == data
    with gzipped.arrow_gzip_stream(path) as source:
        assert source.read(1000) + source.read() == data


def test_errors_are_those_of_gzip(tmp_path: Path) -> None:
    full = gzip.compress(_payload())
    truncated = tmp_path / "t.gz"
    truncated.write_bytes(full[: len(full) // 2])
    with pytest.raises(EOFError), gzipped.open_gzip(truncated) as stream:
        stream.read()
    corrupt = tmp_path / "c.gz"
    corrupt.write_bytes(b"\x1f\x8b\x08\x00" + b"\x00" * 6 + b"garbage" * 50)
    for module in (gzipped.gzip_module(), gzip):  # ISA-L's inflate and zlib's
        with pytest.MonkeyPatch.context() as patch:
            patch.setattr(gzipped, "gzip_module", lambda module=module: module)
            # gzip.BadGzipFile is an OSError
            with (
                pytest.raises(gzip.BadGzipFile, match="corrupt gzip data"),
                gzipped.open_gzip(corrupt) as stream,
            ):
                stream.read()
            with pytest.raises(EOFError), gzipped.open_gzip(truncated) as stream:
                stream.read()


def test_a_corrupt_log_is_a_log_error(tmp_path: Path) -> None:
    """A deflate stream broken in the middle: the reader's error names the file."""
    from imucal.errors import LogError
    from imucal.io import read_log

    text = (ROOT / "sample_logs" / "mechanism" / "run" / "imu0.csv.gz").read_bytes()
    broken = bytearray(text[:200_000])
    broken[100_000:100_400] = b"\xff" * 400
    path = tmp_path / "imu0.csv.gz"
    path.write_bytes(bytes(broken))
    with pytest.raises(LogError, match="cannot read"):
        read_log(path)


def test_without_isal_the_standard_module(monkeypatch: pytest.MonkeyPatch) -> None:
    real_import = builtins.__import__

    def no_isal(name: str, *args: Any, **kwargs: Any) -> Any:
        if name == "isal" or name.startswith("isal."):
            raise ImportError(name)
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_isal)
    assert gzipped.gzip_module() is gzip


def test_readers_give_the_same_arrays_with_either_inflate(monkeypatch: pytest.MonkeyPatch) -> None:
    """The bundled pendulum's log and truth through ISA-L and through zlib."""
    from imucal.io import read_log
    from imucal.io.reference import read_reference, read_truth_kinematics

    mech = ROOT / "sample_logs" / "mechanism"
    fast_log = read_log(mech / "run" / "imu0.csv.gz")
    fast_truth = read_truth_kinematics(mech / "truth.csv.gz")
    fast_ref = read_reference(mech / "run" / "encoders.csv.gz")
    monkeypatch.setattr(gzipped, "gzip_module", lambda: gzip)
    slow_log = read_log(mech / "run" / "imu0.csv.gz")
    slow_truth = read_truth_kinematics(mech / "truth.csv.gz")
    slow_ref = read_reference(mech / "run" / "encoders.csv.gz")
    assert np.array_equal(fast_log.t_ns, slow_log.t_ns)
    assert np.array_equal(fast_log.accel, slow_log.accel)
    assert np.array_equal(fast_log.gyro, slow_log.gyro)
    assert np.array_equal(fast_truth.t_ns, slow_truth.t_ns)
    for unit, values in fast_truth.positions_m.items():
        assert np.array_equal(values, slow_truth.positions_m[unit])
    assert np.array_equal(fast_ref.t_ns, slow_ref.t_ns)
    for joint, values in fast_ref.angles_rad.items():
        assert np.array_equal(values, slow_ref.angles_rad[joint])
