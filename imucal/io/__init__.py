"""Reading and writing of IMU logs and imucal's YAML files.

The log API in one place (the modules hold the details)::

    from imucal.io import ImuLog, LogLayout, LogWriter, read_log, write_log

- :func:`read_log` reads and validates EuRoC CSV / ``.csv.gz`` / Parquet, other text
  layouts described by a :class:`LogLayout`, and ROS bags (SPEC §1).
- :class:`LogWriter` / :func:`write_log` write the EuRoC layout atomically, in chunks.
- :mod:`imucal.io.validation`: gaps, sampling rate and jitter, saturation.
- :mod:`imucal.io.yamlfile`: schema'd YAML with key-path errors.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from imucal.io.layout import LogLayout
    from imucal.io.logs import ImuLog, LogWriter, write_log
    from imucal.io.readers import LogInspection, inspect_log, read_log

# The names above are loaded on first use (PEP 562), so that importing a light module of
# the package (``imucal.io.atomic``, which every command imports before it runs) loads
# neither numpy nor pyarrow: a command can still set their process-wide options first
# (``imucal.runtime``).
_EXPORTS = {
    "LogLayout": "imucal.io.layout",
    "ImuLog": "imucal.io.logs",
    "LogWriter": "imucal.io.logs",
    "write_log": "imucal.io.logs",
    "LogInspection": "imucal.io.readers",
    "inspect_log": "imucal.io.readers",
    "read_log": "imucal.io.readers",
}


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'imucal.io' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


__all__ = [
    "ImuLog",
    "LogInspection",
    "LogLayout",
    "LogWriter",
    "inspect_log",
    "read_log",
    "write_log",
]
