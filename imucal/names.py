"""Names are data, not paths: the one rule for unit, body, joint names and log stems.

A name that imucal reads (a unit named by ``--unit`` or a log's file stem, a body or
joint of a mechanism or calibration file, ``--body NAME=...``) can become part of a file
name (``noise/<unit>.yaml``, ``<body>_poses.png``), a CSV column (``<unit>.r_x [m]``) or
a key of a YAML file written for another tool (Kalibr). So every such name obeys one
rule, checked here and nowhere else:

- letters, digits, ``_``, ``-`` and ``.`` only (ASCII), so no ``/``, no ``\\``, no
  spaces, no newline, no markup;
- not starting with ``.`` (no ``..``, no hidden files) or ``-`` (not an option);
- at most :data:`MAX_NAME_LENGTH` characters.

The whole string must match (:func:`re.fullmatch`; ``$`` would accept a trailing
newline).
"""

from __future__ import annotations

import re
from pathlib import Path

from imucal.errors import InputError

MAX_NAME_LENGTH = 64
"""Longest accepted name, characters."""

NAME_RULE = (
    f"letters, digits, '_', '-' and '.', not starting with '.' or '-', at most "
    f"{MAX_NAME_LENGTH} characters"
)
"""The rule in words (for messages and docs)."""

_NAME = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.\-]*")


def short_repr(value: object, limit: int = 60) -> str:
    """``repr(value)`` cut to about ``limit`` characters (for messages about foreign data).

    Parameters
    ----------
    value
        Any value; a huge one is never rendered whole (lists and mappings are cut
        before :func:`repr` walks them).
    limit
        Largest length of the returned text before the ``...`` marker, characters.
    """
    if isinstance(value, (list, tuple)) and len(value) > 8:
        head = ", ".join(short_repr(v, limit) for v in value[:4])
        text = f"[{head}, ... ({len(value)} items)]"
    elif isinstance(value, dict) and len(value) > 8:
        text = f"{{mapping of {len(value)} keys}}"
    elif isinstance(value, str) and len(value) > limit:
        text = repr(value[:limit])
    else:
        try:
            text = repr(value)
        except RecursionError:  # pragma: no cover - a self-referencing structure
            text = f"<{type(value).__name__}>"
    if len(text) > limit:
        return text[:limit] + "..."
    return text


def is_valid_name(name: object) -> bool:
    """Whether ``name`` is a string that obeys the rule (see the module docstring)."""
    return (
        isinstance(name, str) and len(name) <= MAX_NAME_LENGTH and _NAME.fullmatch(name) is not None
    )


def check_name(
    name: object,
    what: str,
    *,
    path: str | Path | None = None,
    key: str | None = None,
    option: str | None = None,
) -> str:
    """Return ``name`` if it obeys the rule, else raise :class:`InputError`.

    Parameters
    ----------
    name
        The candidate (any value: a number from a YAML file is refused too).
    what
        What it names, for the message: ``"unit"``, ``"body"``, ``"joint"``.
    path, key
        File and key path it was read from, if any (named in the message).
    option
        Command-line option it came from, if any (named in the message).

    Raises
    ------
    InputError
        The name is not a string, is empty, too long, or has a character outside the
        rule.
    """
    if is_valid_name(name):
        assert isinstance(name, str)
        return name
    if not isinstance(name, str):
        problem = f"expected a {what} name (text), got {short_repr(name)}"
    elif not name:
        problem = f"empty {what} name"
    elif len(name) > MAX_NAME_LENGTH:
        problem = f"{what} name {short_repr(name)} is longer than {MAX_NAME_LENGTH} characters"
    else:
        problem = f"{what} name {short_repr(name)} is not allowed"
    where = f"{option}: " if option else ""
    raise InputError(f"{where}{problem} (names use {NAME_RULE})", path=path, key=key)


def unit_from_log_path(path: Path) -> str:
    """The unit name a log stands for (its file stem without format suffixes), checked.

    Raises
    ------
    InputError
        The stem does not obey the name rule (the message names the file).
    """
    from imucal.io.logs import unit_name_from_path

    stem = unit_name_from_path(Path(path))
    if not is_valid_name(stem):
        check_name(stem, "unit", path=path)
    return stem
