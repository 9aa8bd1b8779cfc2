"""What a pipeline folder holds (:class:`PipelineLayout`, :func:`find_layout`): the
layout is described in :mod:`imucal.pipeline`."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from imucal.errors import InputError
from imucal.names import check_name, unit_from_log_path

LOG_SUFFIXES = (".csv.gz", ".csv", ".parquet")
"""File endings of the logs the pipeline picks up (SPEC §1)."""


@dataclass(frozen=True)
class PipelineLayout:
    """What a pipeline folder holds.

    Attributes
    ----------
    root
        The folder.
    static_logs
        Unit -> static log (``root/static``), sorted by unit name.
    multipos
        Body -> unit -> multi-position log (``root/multipos/<body>``), bodies sorted by
        name, units in file-stem order.
    mechanism
        ``root/mechanism/mechanism.yaml``, or ``None``.
    true_vectors
        ``root/mechanism/truth.yaml`` when present (known joint vectors u), or ``None``.
    """

    root: Path
    static_logs: dict[str, Path]
    multipos: dict[str, dict[str, Path]]
    mechanism: Path | None
    true_vectors: Path | None


def _is_log(path: Path) -> bool:
    return path.is_file() and path.name.lower().endswith(LOG_SUFFIXES)


def _logs_in(folder: Path) -> dict[str, Path]:
    logs: dict[str, Path] = {}
    for path in sorted(p for p in folder.iterdir() if _is_log(p)):
        unit = unit_from_log_path(path)
        if unit in logs:
            raise InputError(
                f"two logs for unit {unit!r}: {logs[unit].name} and {path.name}; keep one",
                path=folder,
            )
        logs[unit] = path
    return dict(sorted(logs.items()))


def find_layout(root: Path) -> PipelineLayout:
    """Inspect a pipeline folder (see the module docstring for the layout).

    Raises
    ------
    InputError
        ``root`` is not a folder, a section folder holds no logs (or two logs of one
        unit), or there is nothing to run.
    """
    root = Path(root)
    if not root.is_dir():
        raise InputError("not a folder (expected static/, multipos/, mechanism/)", path=root)
    static: dict[str, Path] = {}
    if (root / "static").is_dir():
        static = _logs_in(root / "static")
        if not static:
            raise InputError(
                f"no logs ({', '.join('*' + s for s in LOG_SUFFIXES)}) for allan",
                path=root / "static",
            )
    multipos: dict[str, dict[str, Path]] = {}
    if (root / "multipos").is_dir():
        for folder in sorted(p for p in (root / "multipos").iterdir() if p.is_dir()):
            check_name(folder.name, "body", path=folder)
            logs = _logs_in(folder)
            if not logs:
                raise InputError("no logs for align in this body folder", path=folder)
            multipos[folder.name] = logs
        loose = [p.name for p in (root / "multipos").iterdir() if _is_log(p)]
        if loose:
            raise InputError(
                f"logs directly in multipos/ ({', '.join(sorted(loose))}): put each body's "
                "logs in multipos/<body>/",
                path=root / "multipos",
            )
        if not multipos:
            raise InputError("no body folders (multipos/<body>/<unit>.csv)", path=root / "multipos")
    units = [u for logs in multipos.values() for u in logs]
    for unit in set(units):
        if units.count(unit) > 1:
            raise InputError(f"unit {unit!r} is in two body folders", path=root / "multipos")
    mechanism = root / "mechanism" / "mechanism.yaml"
    truth = root / "mechanism" / "truth.yaml"
    has_mechanism = mechanism.is_file()
    if not (static or multipos or has_mechanism):
        raise InputError(
            "nothing to run: expected static/<unit>.csv, multipos/<body>/<unit>.csv or "
            "mechanism/mechanism.yaml",
            path=root,
        )
    return PipelineLayout(
        root=root,
        static_logs=static,
        multipos=multipos,
        mechanism=mechanism if has_mechanism else None,
        true_vectors=truth if has_mechanism and truth.is_file() else None,
    )


def default_sample_dir() -> Path:
    """The bundled ``sample_logs/`` folder (beside the ``imucal`` package)."""
    return Path(__file__).resolve().parents[2] / "sample_logs"
