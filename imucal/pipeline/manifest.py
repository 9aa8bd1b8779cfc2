"""The manifest ``OUT/manifest.yaml`` (``imucal.pipeline/1``): SHA-256 digests of files and
settings, reading and validating the manifest, writing it, and whether a step's last run
is still valid."""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from imucal import __version__
from imucal.errors import InputError, SchemaError
from imucal.io.yamlfile import read_yaml, write_yaml
from imucal.names import is_valid_name, short_repr
from imucal.pipeline.layout import PipelineLayout
from imucal.pipeline.model import Progress

SCHEMA = "imucal.pipeline/1"
MANIFEST_NAME = "manifest.yaml"


def _parameters_digest(step: str, values: Mapping[str, Any]) -> str:
    text = json.dumps({"step": step, "imucal": __version__, **values}, sort_keys=True, default=str)
    return "sha256:" + hashlib.sha256(text.encode()).hexdigest()


def file_digest(path: Path) -> str:
    """``"sha256:<hex>"`` of a file's content.

    Raises
    ------
    InputError
        The file does not exist or cannot be read.
    """
    if Path(path).exists() and not Path(path).is_file():
        raise InputError("not a regular file (a device or pipe cannot be an input)", path=path)
    try:
        with Path(path).open("rb") as handle:
            return "sha256:" + hashlib.file_digest(handle, "sha256").hexdigest()
    except OSError as exc:
        raise InputError(f"cannot read: {exc.strerror or exc}", path=path) from exc


def read_manifest(path: Path) -> dict[str, Any]:
    """The ``steps`` mapping of an ``imucal.pipeline/1`` manifest ({} when absent).

    Every record is type-checked (see :func:`validate_manifest`).

    Raises
    ------
    SchemaError
        The file exists but is not a valid pipeline manifest (the key path is named).
    """
    if not Path(path).exists():
        return {}
    return validate_manifest(read_yaml(path, schema=SCHEMA), Path(path))["steps"]


_DIGEST_LENGTH = len("sha256:") + 64


def _safe_relative(rel: object) -> bool:
    """Whether ``rel`` is a relative path of names (no ``..``, no absolute path)."""
    if not isinstance(rel, str) or not rel or rel.startswith("/") or "\\" in rel:
        return False
    return all(is_valid_name(part) for part in rel.split("/"))


def _is_digest(value: object) -> bool:
    return (
        isinstance(value, str)
        and len(value) == _DIGEST_LENGTH
        and value.startswith("sha256:")
        and all(c in "0123456789abcdef" for c in value[7:])
    )


def validate_manifest(data: Mapping[str, Any], path: Path) -> dict[str, Any]:
    """Type-check a manifest's mapping: ``steps`` -> step name -> record with ``status``
    (text), ``outputs`` (relative path of names -> ``sha256:<hex>``), ``inputs`` (label ->
    digest), ``notes`` (texts); ``output_dir`` text.

    Returns
    -------
    dict
        ``data`` with ``steps`` ({} when absent).

    Raises
    ------
    SchemaError
        The first value of a wrong type, naming its key path.
    """
    out = dict(data)
    steps = data.get("steps") or {}
    if not isinstance(steps, dict):
        raise SchemaError("expected a mapping of steps", path=path, key="steps")
    for key in ("output_dir", "input_dir", "status"):
        if key in data and not isinstance(data[key], str):
            raise SchemaError(f"expected text, got {short_repr(data[key])}", path=path, key=key)
    for name, record in steps.items():
        where = f"steps.{name}"
        if not isinstance(name, str) or not isinstance(record, dict):
            raise SchemaError("expected a mapping", path=path, key=where)
        if not isinstance(record.get("status"), str):
            raise SchemaError("expected text", path=path, key=f"{where}.status")
        for section in ("outputs", "inputs"):
            entries = record.get(section) or {}
            if not isinstance(entries, dict):
                raise SchemaError("expected a mapping", path=path, key=f"{where}.{section}")
            for rel, digest in entries.items():
                if section == "outputs" and not _safe_relative(rel):
                    raise SchemaError(
                        f"{short_repr(rel)} is not a path inside the output folder",
                        path=path,
                        key=f"{where}.outputs",
                    )
                if not isinstance(rel, str) or not _is_digest(digest):
                    raise SchemaError(
                        f"expected sha256:<64 hex digits>, got {short_repr(digest)}",
                        path=path,
                        key=f"{where}.{section}.{short_repr(rel)}",
                    )
        notes = record.get("notes") or []
        if not isinstance(notes, list) or not all(isinstance(n, str) for n in notes):
            raise SchemaError("expected a list of texts", path=path, key=f"{where}.notes")
    out["steps"] = steps
    return out


def _label(path: Path, root: Path, out_dir: Path) -> str:
    for base, prefix in ((out_dir, "OUT/"), (root, "")):
        try:
            return prefix + Path(path).resolve().relative_to(base.resolve()).as_posix()
        except ValueError:
            continue
    return str(Path(path).resolve())


def _now() -> str:
    return datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%SZ")


def _write_manifest(
    path: Path, layout: PipelineLayout, out_dir: Path, records: Mapping[str, Any], status: str
) -> None:
    data = {
        "schema": SCHEMA,
        "imucal_version": __version__,
        "input_dir": str(layout.root.resolve()),
        "output_dir": str(out_dir.resolve()),
        "status": status,
        "steps": dict(records),
    }
    write_yaml(
        path,
        data,
        force=True,
        header="Written by imucal pipeline: per step the SHA-256 of its inputs (paths "
        "relative to input_dir;\nOUT/ = output_dir) and of its outputs (relative to "
        "output_dir). A step is redone when any of them changes.",
    )


def _previous_records(path: Path, out_dir: Path, force: bool, say: Progress) -> dict[str, Any]:
    """The step records of the output folder's manifest, validated.

    A manifest written for another output folder (copied in) is ignored with a warning:
    the files it lists are then not the pipeline's, so they are not overwritten without
    ``force``. An invalid one is an error unless ``force`` (then it is ignored).
    """
    if not path.exists():
        return {}
    try:
        data = validate_manifest(read_yaml(path, schema=SCHEMA), path)
    except SchemaError as exc:
        if force:
            say(f"warning: {exc}; ignored and replaced (--force)")
            return {}
        raise SchemaError(
            f"{exc.message} (not a manifest this pipeline wrote; move it away or use "
            "--force to replace it)",
            path=exc.path,
            line=exc.line,
            key=exc.key,
        ) from exc
    recorded = data.get("output_dir")
    if recorded is None or Path(recorded) != out_dir.resolve():
        say(
            f"warning: {path} was written for another output folder ({short_repr(recorded)}); "
            "its records are ignored and the files there are not overwritten without --force"
        )
        return {}
    steps: dict[str, Any] = data["steps"]
    return steps


def _unchanged(record: Mapping[str, Any], digests: Mapping[str, str], out_dir: Path) -> bool:
    """Whether a step's last run is still valid: done, same inputs, outputs untouched."""
    if record.get("status") != "done" or dict(record.get("inputs") or {}) != dict(digests):
        return False
    recorded = record.get("outputs") or {}
    if not recorded:
        return False
    for rel, digest in recorded.items():
        path = out_dir / rel
        if not path.is_file() or file_digest(path) != digest:
            return False
    return True
