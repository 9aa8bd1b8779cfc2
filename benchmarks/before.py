"""Run an ``imucal`` command with the library as it was at an earlier git revision, for
before/after figures in one benchmark run on a shared machine.

Only the Python modules of ``imucal/`` (and ``commands/``) that differ between the
revision and the working tree are swapped in, from ``git show REV:path``, by a
meta-path finder installed before ``imucal`` is imported; unchanged modules (and so the
numba kernels and their disk cache) are the working tree's. Usage::

    python benchmarks/before.py REV [imucal arguments ...]
    prepare(rev) -> the launcher arguments for ``subprocess`` (see ``launcher``)
"""

from __future__ import annotations

import importlib.abc
import importlib.util
import json
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]


def changed_modules(rev: str) -> dict[str, str]:
    """Module name (``pkg.__init__`` for a package) -> source text at ``rev``, for each
    ``imucal``/``commands`` module that differs between ``rev`` and the working tree
    (files that did not exist at ``rev`` are left as they are; the old code does not
    import them)."""
    names = subprocess.run(
        ["git", "diff", "--name-only", rev, "--", "imucal", "commands"],
        cwd=ROOT, capture_output=True, text=True, check=True,
    ).stdout.split()  # fmt: skip
    out: dict[str, str] = {}
    for name in names:
        if not name.endswith(".py"):
            continue
        shown = subprocess.run(
            ["git", "show", f"{rev}:{name}"], cwd=ROOT, capture_output=True, text=True
        )
        if shown.returncode != 0:
            continue
        out[name[: -len(".py")].replace("/", ".")] = shown.stdout
    return out


def prepare(rev: str, folder: Path) -> list[str]:
    """Write ``rev``'s changed modules into ``folder``; the command prefix that runs
    ``imucal`` with them (append the imucal arguments)."""
    table: dict[str, str] = {}
    for module, text in changed_modules(rev).items():
        path = folder / f"{module}.py"
        path.write_text(text, encoding="utf-8")
        table[module] = str(path)
    (folder / "modules.json").write_text(json.dumps(table))
    return [sys.executable, str(Path(__file__).resolve()), "--table", str(folder / "modules.json")]


class _Finder(importlib.abc.MetaPathFinder):
    def __init__(self, table: dict[str, str]) -> None:
        self.table = table

    def find_spec(self, fullname: str, path: Any, target: Any = None) -> Any:
        if fullname in self.table:
            return importlib.util.spec_from_file_location(fullname, self.table[fullname])
        package = f"{fullname}.__init__"
        if package in self.table:
            folder = ROOT.joinpath(*fullname.split("."))
            return importlib.util.spec_from_file_location(
                fullname, self.table[package], submodule_search_locations=[str(folder)]
            )
        return None


def main() -> int:
    if len(sys.argv) > 2 and sys.argv[1] == "--table":
        table = json.loads(Path(sys.argv[2]).read_text())
        args = sys.argv[3:]
    else:
        folder = Path(tempfile.mkdtemp(prefix="imucal-before-"))
        prefix = prepare(sys.argv[1], folder)
        return subprocess.run([*prefix, *sys.argv[2:]], check=False).returncode
    sys.meta_path.insert(0, _Finder(table))
    sys.argv = ["imucal", *args]
    from commands.main import main as imucal_main

    imucal_main()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
