"""Write files whole or not at all: write to a temporary sibling, then rename."""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import IO

from imucal.errors import OutputExistsError


def check_writable(path: Path, *, force: bool) -> None:
    """Refuse to overwrite an existing output unless ``force`` is set.

    Raises
    ------
    OutputExistsError
        If ``path`` exists and ``force`` is false.
    """
    if path.exists() and not force:
        raise OutputExistsError(f"{path}: exists already (use --force to overwrite)")


def _current_umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


@contextlib.contextmanager
def atomic_path(path: Path, *, force: bool = False) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; rename it onto ``path`` on success.

    On any exception the temporary file is removed and ``path`` is left untouched.
    """
    path = Path(path)
    check_writable(path, force=force)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp_name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".part", dir=path.parent)
    os.close(fd)
    tmp = Path(tmp_name)
    # mkstemp creates 0600; outputs should get the user's usual permissions.
    tmp.chmod(0o666 & ~_current_umask())
    try:
        yield tmp
        if path.exists() and not force:
            raise OutputExistsError(f"{path}: appeared while writing (use --force to overwrite)")
        tmp.replace(path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


@contextlib.contextmanager
def atomic_open(
    path: Path, mode: str = "w", *, force: bool = False, encoding: str | None = "utf-8"
) -> Iterator[IO[str]]:
    """Open a text file for writing atomically (see :func:`atomic_path`)."""
    with atomic_path(path, force=force) as tmp, tmp.open(mode, encoding=encoding) as handle:
        yield handle
