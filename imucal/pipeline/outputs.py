"""The output folder: where a step may write, and the checks on what is in it (an output
folder that overlaps the input, files the pipeline did not write)."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

from imucal.errors import InputError, OutputExistsError, SchemaError
from imucal.io.yamlfile import read_yaml
from imucal.names import check_name
from imucal.pipeline.manifest import file_digest


class _Outputs:
    """Where a step may write: its own earlier outputs, new files, anything with force."""

    def __init__(self, out_dir: Path, owned: Mapping[str, str], force: bool) -> None:
        self.out_dir = out_dir
        self.owned = owned
        self.force = force

    def rel(self, path: Path) -> str:
        return path.relative_to(self.out_dir).as_posix()

    def may_overwrite(self, path: Path) -> bool:
        """Check ``path`` can be written; True when it exists and may be replaced."""
        if not path.exists():
            return False
        if self.force:
            return True
        recorded = self.owned.get(self.rel(path))
        if recorded is not None and file_digest(path) == recorded:
            return True
        why = "changed since the pipeline wrote it" if recorded else "not written by the pipeline"
        raise OutputExistsError(f"{path}: exists already ({why}); use --force to overwrite")

    def plan(self, paths: list[Path]) -> dict[Path, bool]:
        """Check every target before anything is written: path -> force flag to use."""
        return {p: self.may_overwrite(p) for p in paths}


def _check_folders(root: Path, out_dir: Path) -> None:
    """Refuse an output folder that is the input folder or inside its sections, and an
    input folder inside the output's own subfolders."""
    r, o = root.resolve(), out_dir.resolve()
    if o == r:
        raise InputError("the output folder is the input folder; write elsewhere", path=out_dir)
    for section in ("static", "multipos", "mechanism"):
        if o.is_relative_to(r / section):
            raise InputError(
                f"the output folder is inside the input's {section}/ folder; write elsewhere",
                path=out_dir,
            )
    for section in ("noise", "calibration", "estimate"):
        if r.is_relative_to(o / section):
            raise InputError(
                f"the input folder is inside the output's {section}/ folder",
                path=root,
            )


def _owned_now(records: Mapping[str, Any]) -> dict[str, str]:
    """Output path (relative) -> digest of every file the manifest's records own."""
    return {
        rel: digest
        for record in records.values()
        if isinstance(record, dict)
        for rel, digest in (record.get("outputs") or {}).items()
    }


def _check_foreign(out_dir: Path, owned: Mapping[str, str]) -> None:
    """Validate, like any input, the files in the output folder that the report reads
    but that no record of the manifest owns (and this run did not write); refuse links that
    lead out of the output folder.

    Raises
    ------
    InputError
        A foreign file is not valid (names, types, schema), or is a link out of the folder.
    """
    from imucal.calibration.files import read_calibration
    from imucal.noise.files import read_noise

    base = out_dir.resolve()
    for folder in ("noise", "calibration", "estimate", "estimate/plots"):
        sub = out_dir / folder
        if not sub.is_dir():
            continue
        for path in sub.iterdir():
            if path.is_symlink() and not path.resolve().is_relative_to(base):
                raise InputError(
                    "a link out of the output folder; the report embeds only files inside it",
                    path=path,
                )
            if path.exists() and not (path.is_file() or path.is_dir()):
                raise InputError("not a regular file; the report reads only files", path=path)
    candidates = [
        *sorted((out_dir / "noise").glob("*.yaml")),
        out_dir / "calibration.yaml",
        out_dir / "estimate" / "summary.yaml",
    ]
    for path in candidates:
        if not path.is_file():
            continue
        rel = path.relative_to(out_dir).as_posix()
        if owned.get(rel) is not None and owned[rel] == file_digest(path):
            continue
        try:
            if rel == "calibration.yaml":
                read_calibration(path)
            elif rel.startswith("noise/"):
                read_noise(path)
            else:
                _check_summary(path)
        except InputError as exc:
            raise InputError(
                f"a file the pipeline did not write, and not valid: {exc}; remove it or "
                "use another output folder",
                path=path,
            ) from exc


def _check_summary(path: Path) -> None:
    data = read_yaml(path, schema="imucal.estimate/1")
    for section in ("joint_vectors", "reference_errors", "reference_unit_errors"):
        value = data.get(section)
        if value is None:
            continue
        if not isinstance(value, dict):
            raise SchemaError("expected a mapping", path=path, key=section)
        for name, inner in value.items():
            check_name(name, "joint or unit", path=path, key=section)
            if isinstance(inner, dict):
                for unit in inner:
                    if section == "joint_vectors":
                        check_name(unit, "unit", path=path, key=f"{section}.{name}")
