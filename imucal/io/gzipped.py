"""Reading gzip files with ISA-L's inflate (the ``isal`` package) when it is installed.

``isal.igzip`` is a drop-in for the standard :mod:`gzip` module: the same bytes, about
a third of the CPU to inflate (the bundled pendulum's four logs and its truth: 0.14 s of
CPU with zlib, 0.05 s with ISA-L). Without ``isal`` the standard module is used.

Either way a corrupt deflate stream, which both modules report with their own
compression library's error type (``zlib.error``, ``isal_zlib.error``, neither an
``OSError``), is raised here as :class:`gzip.BadGzipFile` (an ``OSError``); a truncated
file raises :class:`EOFError`, as the standard module does.
"""

from __future__ import annotations

import gzip
import io
import zlib
from pathlib import Path
from typing import IO, Any, cast


def gzip_module() -> Any:
    """``isal.igzip`` when importable, else :mod:`gzip`."""
    try:
        from isal import igzip
    except ImportError:
        return gzip
    return igzip


def _inflate_errors() -> tuple[type[BaseException], ...]:
    try:
        from isal import isal_zlib
    except ImportError:
        return (zlib.error,)
    # typed as an instance in isal's stubs; it is the exception class
    isal_error = cast("type[BaseException]", isal_zlib.error)
    return (zlib.error, isal_error)


class _Inflated(io.RawIOBase):
    """A decompressing file whose inflate errors are :class:`gzip.BadGzipFile`."""

    def __init__(self, inner: Any, path: Path | str) -> None:
        super().__init__()
        self._inner = inner
        self._path = path
        self._errors = _inflate_errors()

    def readable(self) -> bool:
        return True

    def seekable(self) -> bool:
        return True

    def readinto(self, buffer: Any) -> int:
        try:
            count: int = self._inner.readinto(buffer)
        except self._errors as exc:
            raise gzip.BadGzipFile(f"corrupt gzip data in {self._path}: {exc}") from exc
        return count

    def seek(self, offset: int, whence: int = io.SEEK_SET) -> int:
        try:
            position: int = self._inner.seek(offset, whence)
        except self._errors as exc:
            raise gzip.BadGzipFile(f"corrupt gzip data in {self._path}: {exc}") from exc
        return position

    def tell(self) -> int:
        position: int = self._inner.tell()
        return position

    def close(self) -> None:
        if not self.closed:
            self._inner.close()
        super().close()


def open_gzip(path: Path | str) -> IO[bytes]:
    """The decompressed bytes of the gzip file ``path``, as a buffered binary stream."""
    inner = gzip_module().open(path, "rb")
    return io.BufferedReader(_Inflated(inner, path), buffer_size=1 << 16)


def arrow_gzip_stream(path: Path | str) -> Any:
    """A pyarrow input stream of the decompressed bytes of ``path`` (inflated by
    :func:`open_gzip`, read in the blocks pyarrow asks for, so memory stays flat)."""
    import pyarrow as pa

    return pa.PythonFile(open_gzip(path), mode="r")
