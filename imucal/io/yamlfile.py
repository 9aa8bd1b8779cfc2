"""imucal's YAML files: ``schema:`` checked on read, numpy converted on write.

Errors name the key path, e.g. ``joints.elbow.vectors.imu3: expected 3 numbers, got 2``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from imucal.errors import SchemaError
from imucal.io.atomic import atomic_open


def to_builtin(value: Any) -> Any:
    """Convert numpy scalars/arrays, tuples and paths to plain YAML-safe Python values."""
    if isinstance(value, Mapping):
        return {str(k): to_builtin(v) for k, v in value.items()}
    if isinstance(value, np.ndarray):
        return to_builtin(value.tolist())
    if isinstance(value, (list, tuple)):
        return [to_builtin(v) for v in value]
    if isinstance(value, np.bool_):
        return bool(value)
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, (np.floating, float)):
        return float(value)
    if isinstance(value, (Path, np.str_)):
        return str(value)
    return value


class _Dumper(yaml.SafeDumper):
    """Safe dumper whose top-level mapping is always in block style (one key a line),
    so that every file visibly starts with ``schema:``; inner leaf lists stay in flow
    style (``[x, y, z]``)."""

    def represent(self, data: Any) -> None:
        node = self.represent_data(data)
        if isinstance(node, yaml.MappingNode):
            node.flow_style = False
        self.serialize(node)
        self.represented_objects = {}
        self.object_keeper = []
        self.alias_key = None


def dump_yaml(data: Mapping[str, Any]) -> str:
    """Serialise ``data`` to YAML text, keeping key order (UTF-8 text: σ and ± as such,
    not as escapes)."""
    text: str = yaml.dump(
        to_builtin(data),
        Dumper=_Dumper,
        sort_keys=False,
        default_flow_style=None,
        width=100,
        allow_unicode=True,
    )
    return text


def write_yaml(
    path: Path, data: Mapping[str, Any], *, force: bool = False, header: str | None = None
) -> None:
    """Write ``data`` (which must start with a ``schema`` key) to ``path`` atomically.

    Parameters
    ----------
    header
        Optional comment block written before the data (each line gets ``# ``).
    """
    if next(iter(data), None) != "schema":
        raise ValueError("imucal YAML files start with a 'schema' key")
    text = dump_yaml(data)
    if header:
        text = "".join(f"# {line}\n" for line in header.splitlines()) + text
    with atomic_open(Path(path), force=force) as handle:
        handle.write(text)


def read_yaml(path: Path, *, schema: str | None = None) -> dict[str, Any]:
    """Read a YAML mapping; check its ``schema:`` names ``schema`` (kind and major version).

    ``schema`` is like ``"imucal.noise/1"``; a file of the same kind with the same
    major version and a minor suffix (``imucal.noise/1.2``) is accepted.
    """
    path = Path(path)
    if not path.exists():
        raise SchemaError("no such file", path=path)
    try:
        with path.open(encoding="utf-8") as handle:
            # libyaml's parser when present: the same data, 10x faster than pure Python
            data = yaml.load(handle, Loader=getattr(yaml, "CSafeLoader", yaml.SafeLoader))
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        line = None if mark is None else mark.line + 1
        raise SchemaError(
            f"not valid YAML: {getattr(exc, 'problem', exc)}", path=path, line=line
        ) from exc
    if not isinstance(data, dict):
        raise SchemaError("expected a mapping at the top level", path=path)
    if schema is not None:
        found = data.get("schema")
        if found is None:
            raise SchemaError(f"missing; expected {schema!r}", path=path, key="schema")
        kind, _, major = schema.partition("/")
        f_kind, _, f_version = str(found).partition("/")
        if f_kind != kind or f_version.split(".")[0] != major:
            raise SchemaError(f"expected {schema!r}, got {found!r}", path=path, key="schema")
    return data


class Section:
    """A located view of a YAML mapping for validation with key-path errors.

    Parameters
    ----------
    data
        The mapping.
    path
        File it came from (for messages).
    key
        Dotted key path of this mapping inside the file ("" for the top).
    """

    def __init__(self, data: Mapping[str, Any], path: Path | None, key: str = "") -> None:
        self.data = data
        self.path = path
        self.key = key

    def _sub(self, name: str) -> str:
        return f"{self.key}.{name}" if self.key else name

    def error(self, name: str | None, message: str) -> SchemaError:
        """A :class:`SchemaError` located at ``name`` inside this section."""
        return SchemaError(
            message, path=self.path, key=self.key if name is None else self._sub(name)
        )

    def has(self, name: str) -> bool:
        """Whether the key is present."""
        return name in self.data

    def keys(self) -> list[str]:
        """Keys in file order."""
        return [str(k) for k in self.data]

    def section(self, name: str, *, required: bool = True) -> Section | None:
        """The sub-mapping ``name`` (``None`` when absent and not required)."""
        if name not in self.data:
            if required:
                raise self.error(name, "missing; expected a mapping")
            return None
        value = self.data[name]
        if not isinstance(value, Mapping):
            raise self.error(name, f"expected a mapping, got {type(value).__name__}")
        return Section(value, self.path, self._sub(name))

    def get(self, name: str, default: Any = None, *, required: bool = False) -> Any:
        """The raw value of ``name``."""
        if name not in self.data:
            if required:
                raise self.error(name, "missing")
            return default
        return self.data[name]

    def string(self, name: str, default: str | None = None) -> str:
        """A string value (required unless a default is given)."""
        value = self.get(name, default, required=default is None)
        if not isinstance(value, str):
            raise self.error(name, f"expected a string, got {value!r}")
        return value

    def number(self, name: str, default: float | None = None, *, positive: bool = False) -> float:
        """A finite number (required unless a default is given)."""
        value = self.get(name, default, required=default is None)
        if (
            isinstance(value, bool)
            or not isinstance(value, (int, float))
            or not math.isfinite(value)
        ):
            raise self.error(name, f"expected a number, got {value!r}")
        if positive and value <= 0:
            raise self.error(name, f"expected a positive number, got {value!r}")
        return float(value)

    def vector(
        self, name: str, length: int = 3, default: Sequence[float] | None = None
    ) -> np.ndarray:
        """A list of ``length`` finite numbers as a float64 array of shape (length,)."""
        value = self.get(name, default, required=default is None)
        return as_vector(value, length, self.error(name, "").key or name, self.path)

    def matrix(self, name: str, shape: tuple[int, int] = (3, 3)) -> np.ndarray:
        """A nested list of numbers as a float64 array of ``shape``."""
        value = self.get(name, required=True)
        if not isinstance(value, Sequence) or isinstance(value, str) or len(value) != shape[0]:
            raise self.error(name, f"expected {shape[0]} rows of {shape[1]} numbers, got {value!r}")
        rows = [
            as_vector(row, shape[1], f"{self._sub(name)}[{i}]", self.path)
            for i, row in enumerate(value)
        ]
        return np.vstack(rows)


def as_vector(value: Any, length: int, key: str, path: Path | None) -> np.ndarray:
    """Validate ``value`` as ``length`` finite numbers; errors name ``key``."""
    if not isinstance(value, Sequence) or isinstance(value, str):
        raise SchemaError(f"expected {length} numbers, got {value!r}", path=path, key=key)
    if len(value) != length:
        raise SchemaError(f"expected {length} numbers, got {len(value)}", path=path, key=key)
    out = np.empty(length, dtype=np.float64)
    for i, item in enumerate(value):
        if isinstance(item, bool) or not isinstance(item, (int, float)) or not math.isfinite(item):
            raise SchemaError(
                f"expected {length} numbers, item {i} is {item!r}", path=path, key=key
            )
        out[i] = float(item)
    return out
