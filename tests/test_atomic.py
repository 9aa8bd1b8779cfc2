"""Atomic writes: whole or nothing, no overwrite without force, normal permissions."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from imucal.errors import OutputExistsError
from imucal.io.atomic import atomic_open


def test_written_whole_with_umask_permissions(tmp_path: Path) -> None:
    target = tmp_path / "out.txt"
    with atomic_open(target) as handle:
        handle.write("hello")
    assert target.read_text() == "hello"
    mask = os.umask(0)
    os.umask(mask)
    assert target.stat().st_mode & 0o777 == 0o666 & ~mask


def test_error_leaves_nothing(tmp_path: Path) -> None:
    target = tmp_path / "out.txt"
    with pytest.raises(RuntimeError), atomic_open(target) as handle:
        handle.write("partial")
        raise RuntimeError("boom")
    assert list(tmp_path.iterdir()) == []


def test_existing_output_kept_without_force(tmp_path: Path) -> None:
    target = tmp_path / "out.txt"
    target.write_text("old")
    with pytest.raises(OutputExistsError, match="--force"), atomic_open(target) as handle:
        handle.write("new")
    assert target.read_text() == "old"
    with atomic_open(target, force=True) as handle:
        handle.write("new")
    assert target.read_text() == "new"
