"""Write files whole or not at all: write to a temporary sibling, then rename.

Besides single files, a *run* (one command) is whole or not at all too:
:func:`output_run` records every file and folder that :func:`atomic_path` creates
while it is active, and removes them again when the run fails (files that existed
before and were replaced with ``force`` cannot be restored and are left). A run that
writes deliberately on failure (a diverged filter's record) calls :func:`keep_outputs`.
:func:`output_lock` serialises runs that write one output folder.
"""

from __future__ import annotations

import contextlib
import errno
import os
import tempfile
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import IO

from imucal.errors import OutputError, OutputExistsError

LOCK_NAME = ".imucal.lock"
"""Lock file that :func:`output_lock` holds in an output folder while a run writes it."""


class _Run:
    def __init__(self) -> None:
        self.created: list[Path] = []

    def note_dirs(self, folder: Path) -> None:
        missing: list[Path] = []
        probe = folder
        while not probe.exists() and probe != probe.parent:
            missing.append(probe)
            probe = probe.parent
        self.created.extend(reversed(missing))


_RUNS: list[_Run] = []


@contextlib.contextmanager
def output_run() -> Iterator[None]:
    """Within the block, files and folders created by :func:`atomic_path` are recorded;
    when the block ends with an exception (``SystemExit`` with a non-zero status
    included) they are removed, newest first. Nested runs join the outer one."""
    if _RUNS:
        yield
        return
    run = _Run()
    _RUNS.append(run)
    try:
        yield
    except SystemExit as exc:
        if exc.code not in (0, None):
            _remove(run.created)
        raise
    except BaseException:
        _remove(run.created)
        raise
    finally:
        _RUNS.remove(run)


def keep_outputs() -> None:
    """Keep what the current run has written so far even if it then fails."""
    for run in _RUNS:
        run.created.clear()


def _remove(paths: list[Path]) -> None:
    for path in reversed(paths):
        with contextlib.suppress(OSError):
            if path.is_dir() and not path.is_symlink():
                path.rmdir()  # only when empty: never a folder with files of others
            else:
                path.unlink(missing_ok=True)


def check_writable(path: Path, *, force: bool) -> None:
    """Refuse to overwrite an existing output unless ``force`` is set; refuse a path that
    cannot be a file (a folder is there, or one of its parents is a regular file).

    Raises
    ------
    OutputExistsError
        If ``path`` exists and ``force`` is false.
    OutputError
        ``path`` is a folder, or a parent of it is not a folder.
    """
    path = Path(path)
    if path.is_dir():
        raise OutputError(f"{path}: is a folder; expected the path of a file to write")
    for parent in path.parents:
        if parent.exists():
            if not parent.is_dir():
                raise OutputError(f"{path}: cannot be created, {parent} is not a folder")
            break
    if path.exists() and not force:
        raise OutputExistsError(f"{path}: exists already (use --force to overwrite)")
    if path.exists() and not path.is_file():
        raise OutputError(f"{path}: is not a regular file; refusing to replace it")


def check_folder_writable(path: Path) -> None:
    """Refuse an output folder that is a file or lies under a regular file.

    Raises
    ------
    OutputError
        ``path`` or one of its parents exists and is not a folder.
    """
    path = Path(path)
    for candidate in (path, *path.parents):
        if candidate.exists():
            if not candidate.is_dir():
                what = "is a file" if candidate == path else f"is under the file {candidate}"
                raise OutputError(f"{path}: {what}; expected an output folder")
            return


def _key(path: Path) -> Path:
    return Path(path).resolve()


def check_paths(
    outputs: Mapping[str, Sequence[Path]],
    inputs: Sequence[Path],
    *,
    output_folders: Mapping[str, Path] | None = None,
) -> None:
    """Refuse outputs that are inputs, two outputs on one path, and an output folder
    that holds an input.

    Paths are resolved once (symbolic links followed, ``..`` removed).

    Parameters
    ----------
    outputs
        What names the outputs (an option, e.g. ``"-o/--output"``) -> the files it writes.
    inputs
        Files read by the run.
    output_folders
        What names them -> folders that the run may fill with files it names itself
        (an input inside one could be overwritten).

    Raises
    ------
    OutputError
        The first clash found, naming both sides.
    """
    read = {_key(p): p for p in inputs}
    seen: dict[Path, str] = {}
    for what, paths in outputs.items():
        for path in paths:
            key = _key(path)
            if key in read:
                raise OutputError(
                    f"{what} {path} is also an input ({read[key]}); refusing to overwrite it"
                )
            if key in seen:
                raise OutputError(f"{what} {path} is also the output of {seen[key]}")
            seen[key] = what
    for key, what in seen.items():
        for parent in key.parents:
            if parent in seen:
                raise OutputError(
                    f"{seen[parent]} names a file that {what} needs as a folder ({parent})"
                )
    for what, folder in (output_folders or {}).items():
        root = _key(folder)
        for key, original in read.items():
            if key.is_relative_to(root):
                raise OutputError(
                    f"{what} {folder} holds the input {original}; write the outputs elsewhere"
                )


@contextlib.contextmanager
def output_lock(folder: Path) -> Iterator[Path]:
    """Hold ``folder/.imucal.lock`` (an advisory lock) while the block runs.

    The lock is released when the process ends, however it ends.

    Raises
    ------
    OutputError
        Another run holds the lock of this folder.
    """
    import fcntl

    folder = Path(folder)
    check_folder_writable(folder)
    for run in _RUNS:
        run.note_dirs(folder)
    folder.mkdir(parents=True, exist_ok=True)
    lock = folder / LOCK_NAME
    if not lock.exists():
        for run in _RUNS:
            run.created.append(lock)
    fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            if exc.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                raise OutputError(
                    f"{folder}: another imucal run is writing this folder (lock {lock}); "
                    "wait for it to finish"
                ) from exc
            raise
        yield lock
    finally:
        os.close(fd)


def _current_umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


@contextlib.contextmanager
def atomic_path(path: Path, *, force: bool = False) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; rename it onto ``path`` on success.

    On any exception the temporary file is removed and ``path`` is left untouched.
    Inside :func:`output_run`, a new ``path`` (and any folder made for it) is recorded
    so that a failed run removes it.
    """
    path = Path(path)
    check_writable(path, force=force)
    existed = path.exists()
    for run in _RUNS:
        run.note_dirs(path.parent)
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
        if not existed:
            for run in _RUNS:
                run.created.append(path)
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
