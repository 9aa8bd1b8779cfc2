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
from imucal.names import check_name, short_repr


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


MAX_YAML_BYTES = 64 * 1024 * 1024
"""Largest YAML file read, bytes (imucal's own files are far smaller)."""

MAX_YAML_DEPTH = 64
"""Deepest nesting of lists and mappings accepted in a YAML file."""

MAX_YAML_ALIASES = 1000
"""Most alias references (``*name``) accepted in one YAML file."""

MAX_YAML_NODES = 2_000_000
"""Most nodes (scalars, lists, mappings) a file may expand to, aliases counted each time."""


_HAVE_LIBYAML = hasattr(yaml, "CSafeLoader")
"""Whether PyYAML was built with libyaml (its C parser and composer)."""

_CSafeLoader: Any = yaml.CSafeLoader if _HAVE_LIBYAML else yaml.SafeLoader


class _StrictLoader(yaml.SafeLoader):
    """PyYAML's safe loader, strict and bounded.

    - a key given twice in one mapping is an error (not a silent merge);
    - keys are strings, numbers or booleans (no lists or mappings as keys);
    - nesting is at most :data:`MAX_YAML_DEPTH` deep;
    - at most :data:`MAX_YAML_ALIASES` aliases, and the document may expand to at most
      :data:`MAX_YAML_NODES` nodes (an alias counts its whole subtree each time, so an
      "alias bomb" is refused before it is built).
    """

    def __init__(self, stream: Any) -> None:
        super().__init__(stream)
        self._depth = 0
        self._aliases = 0
        self._expanded = 0
        self._sizes: dict[int, int] = {}

    def compose_node(self, parent: Any, index: Any) -> Any:
        if self.check_event(yaml.AliasEvent):
            self._aliases += 1
            if self._aliases > MAX_YAML_ALIASES:
                event = self.peek_event()
                raise yaml.composer.ComposerError(
                    None, None, f"more than {MAX_YAML_ALIASES} aliases", event.start_mark
                )
            node: Any = super().compose_node(parent, index)
            self._count(self._sizes.get(id(node), 1), node.start_mark)
            return node
        self._depth += 1
        if self._depth > MAX_YAML_DEPTH:
            event = self.peek_event()
            raise yaml.composer.ComposerError(
                None, None, f"nested deeper than {MAX_YAML_DEPTH} levels", event.start_mark
            )
        try:
            before = self._expanded
            node = super().compose_node(parent, index)
            self._count(1, getattr(node, "start_mark", None))
            self._sizes[id(node)] = self._expanded - before
        finally:
            self._depth -= 1
        return node

    def _count(self, n: int, mark: Any) -> None:
        self._expanded += n
        if self._expanded > MAX_YAML_NODES:
            raise yaml.composer.ComposerError(
                None, None, f"expands to more than {MAX_YAML_NODES} values (aliases)", mark
            )

    def construct_mapping(self, node: Any, deep: bool = False) -> dict[Any, Any]:
        if isinstance(node, yaml.MappingNode):
            self.flatten_mapping(node)
            seen: set[Any] = set()
            for key_node, _ in node.value:
                if not isinstance(key_node, yaml.ScalarNode):
                    raise yaml.constructor.ConstructorError(
                        None,
                        None,
                        "a key must be a plain name, not a list or mapping",
                        key_node.start_mark,
                    )
                key = self.construct_object(key_node, deep=deep)
                if key in seen:
                    raise yaml.constructor.ConstructorError(
                        None,
                        None,
                        f"key {short_repr(key)} is given twice in one mapping",
                        key_node.start_mark,
                    )
                seen.add(key)
        return yaml.constructor.SafeConstructor.construct_mapping(self, node, deep=deep)


class _FastStrictLoader(_CSafeLoader):
    """libyaml's safe loader (C parser and composer) with the duplicate-key and key-type
    checks of :class:`_StrictLoader`; the depth and alias bounds are checked on libyaml's
    event stream first (:func:`_check_events`), before anything is composed."""

    construct_mapping = _StrictLoader.construct_mapping


def _check_events(text: str) -> None:
    """Refuse ``text`` if it nests deeper than :data:`MAX_YAML_DEPTH`, has more than
    :data:`MAX_YAML_ALIASES` aliases or expands to more than :data:`MAX_YAML_NODES` nodes
    (an alias counts the nodes of its anchor's subtree each time), from libyaml's flat
    event stream (no recursion, nothing built).

    Raises
    ------
    yaml.YAMLError
        A bound is exceeded or the text is not valid YAML; the error carries the line.
    """
    parser = _CSafeLoader(text)
    try:
        depth = 0
        aliases = 0
        expanded = 0
        sizes: dict[str, int] = {}
        stack: list[tuple[str | None, int]] = []
        while True:
            try:
                if not parser.check_event():
                    break
                event = parser.get_event()
            except yaml.YAMLError as exc:
                # libyaml's scanner has its own, larger nesting bound (1000 levels)
                if "maximum nesting depth" in str(getattr(exc, "problem", "")):
                    raise yaml.composer.ComposerError(
                        None,
                        None,
                        f"nested deeper than {MAX_YAML_DEPTH} levels",
                        getattr(exc, "problem_mark", None),
                    ) from exc
                raise
            kind = type(event)
            if kind is yaml.ScalarEvent:
                expanded += 1
                if event.anchor is not None:
                    sizes[event.anchor] = 1
            elif kind is yaml.SequenceStartEvent or kind is yaml.MappingStartEvent:
                depth += 1
                if depth > MAX_YAML_DEPTH:
                    raise yaml.composer.ComposerError(
                        None, None, f"nested deeper than {MAX_YAML_DEPTH} levels", event.start_mark
                    )
                stack.append((event.anchor, expanded))
            elif kind is yaml.SequenceEndEvent or kind is yaml.MappingEndEvent:
                depth -= 1
                anchor, start = stack.pop()
                expanded += 1
                if anchor is not None:
                    sizes[anchor] = expanded - start
            elif kind is yaml.AliasEvent:
                aliases += 1
                if aliases > MAX_YAML_ALIASES:
                    raise yaml.composer.ComposerError(
                        None, None, f"more than {MAX_YAML_ALIASES} aliases", event.start_mark
                    )
                expanded += sizes.get(event.anchor, 1)
            else:
                continue
            if expanded > MAX_YAML_NODES:
                raise yaml.composer.ComposerError(
                    None,
                    None,
                    f"expands to more than {MAX_YAML_NODES} values (aliases)",
                    event.start_mark,
                )
    finally:
        parser.dispose()


def load_yaml_text(text: str, *, path: Path | None = None) -> Any:
    """Parse YAML text strictly (see :class:`_StrictLoader`).

    With libyaml (PyYAML's C extension, the usual case) the text is parsed twice in C:
    once as events to check the bounds, then composed and constructed by
    :class:`_FastStrictLoader` (about 8x less CPU than the pure-Python loader for
    imucal's files); without it by the pure-Python :class:`_StrictLoader`. Both refuse
    the same files with the same messages.

    Raises
    ------
    SchemaError
        Not valid YAML, a duplicated key, too deep, too many aliases or too large; the
        message names the line.
    """
    if len(text) > MAX_YAML_BYTES:
        raise SchemaError(f"larger than {MAX_YAML_BYTES} bytes; not an imucal file", path=path)
    try:
        loader: Any
        if _HAVE_LIBYAML:
            _check_events(text)
            loader = _FastStrictLoader(text)
        else:  # pragma: no cover - PyYAML built without libyaml
            loader = _StrictLoader(text)
        try:
            return loader.get_single_data()
        finally:
            loader.dispose()
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        line = None if mark is None else mark.line + 1
        problem = str(getattr(exc, "problem", None) or exc)
        if len(problem) > 200:
            problem = problem[:200] + "..."
        raise SchemaError(f"not valid YAML: {problem}", path=path, line=line) from exc
    except RecursionError as exc:  # pragma: no cover - the depth bound comes first
        raise SchemaError("not valid YAML: nested too deeply", path=path) from exc


def read_yaml(path: Path, *, schema: str | None = None) -> dict[str, Any]:
    """Read a YAML mapping strictly; check its ``schema:`` names ``schema`` (kind and
    major version).

    ``schema`` is like ``"imucal.noise/1"``; a file of the same kind with the same
    major version and a minor suffix (``imucal.noise/1.2``) is accepted. Only regular
    files of at most :data:`MAX_YAML_BYTES` are read; duplicate keys, deep nesting and
    alias bombs are refused (see :func:`load_yaml_text`).
    """
    path = Path(path)
    if not path.exists():
        raise SchemaError("no such file", path=path)
    if not path.is_file():
        raise SchemaError("not a regular file", path=path)
    try:
        if path.stat().st_size > MAX_YAML_BYTES:
            raise SchemaError(f"larger than {MAX_YAML_BYTES} bytes; not an imucal file", path=path)
        with path.open(encoding="utf-8") as handle:
            text = handle.read(MAX_YAML_BYTES + 1)
    except UnicodeDecodeError as exc:
        raise SchemaError(f"not UTF-8 text (byte {exc.start})", path=path) from exc
    except OSError as exc:
        raise SchemaError(f"cannot read: {exc.strerror or exc}", path=path) from exc
    data = load_yaml_text(text, path=path)
    if not isinstance(data, dict):
        raise SchemaError("expected a mapping at the top level", path=path)
    for key in data:
        if not isinstance(key, str):
            raise SchemaError(f"keys are names, got {short_repr(key)}", path=path)
    if schema is not None:
        found = data.get("schema")
        if found is None:
            raise SchemaError(f"missing; expected {schema!r}", path=path, key="schema")
        kind, _, major = schema.partition("/")
        if not isinstance(found, str):
            raise SchemaError(
                f"expected {schema!r}, got {short_repr(found)}", path=path, key="schema"
            )
        f_kind, _, f_version = found.partition("/")
        if f_kind != kind or f_version.split(".")[0] != major:
            raise SchemaError(
                f"expected {schema!r}, got {short_repr(found)}", path=path, key="schema"
            )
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
        """Keys in file order (each must be a string: a number or ``null`` as a key is
        an error naming it)."""
        out: list[str] = []
        for k in self.data:
            if not isinstance(k, str):
                raise self.error(None, f"keys are names, got {short_repr(k)}")
            out.append(k)
        return out

    def name(self, key: str, what: str) -> str:
        """A string value that obeys the name rule of :mod:`imucal.names`."""
        return check_name(self.string(key), what, path=self.path, key=self._sub(key))

    def key_names(self, what: str) -> list[str]:
        """The keys of this mapping, each checked by the name rule (units, bodies ...)."""
        return [check_name(k, what, path=self.path, key=self._sub(k)) for k in self.keys()]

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
            raise self.error(name, f"expected a string, got {short_repr(value)}")
        return value

    def number(self, name: str, default: float | None = None, *, positive: bool = False) -> float:
        """A finite number (required unless a default is given)."""
        value = self.get(name, default, required=default is None)
        if (
            isinstance(value, bool)
            or not isinstance(value, (int, float))
            or not math.isfinite(value)
        ):
            raise self.error(name, f"expected a number, got {short_repr(value)}")
        if positive and value <= 0:
            raise self.error(name, f"expected a positive number, got {short_repr(value)}")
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
            raise self.error(
                name, f"expected {shape[0]} rows of {shape[1]} numbers, got {short_repr(value)}"
            )
        rows = [
            as_vector(row, shape[1], f"{self._sub(name)}[{i}]", self.path)
            for i, row in enumerate(value)
        ]
        return np.vstack(rows)


def as_vector(value: Any, length: int, key: str, path: Path | None) -> np.ndarray:
    """Validate ``value`` as ``length`` finite numbers; errors name ``key``."""
    if not isinstance(value, Sequence) or isinstance(value, str):
        raise SchemaError(f"expected {length} numbers, got {short_repr(value)}", path=path, key=key)
    if len(value) != length:
        raise SchemaError(f"expected {length} numbers, got {len(value)}", path=path, key=key)
    out = np.empty(length, dtype=np.float64)
    for i, item in enumerate(value):
        if isinstance(item, bool) or not isinstance(item, (int, float)) or not math.isfinite(item):
            raise SchemaError(
                f"expected {length} numbers, item {i} is {short_repr(item)}",
                path=path,
                key=key,
            )
        out[i] = float(item)
    return out
