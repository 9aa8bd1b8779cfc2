"""Reading and writing of IMU logs and imucal's YAML files.

The log API in one place (the modules hold the details)::

    from imucal.io import ImuLog, LogLayout, LogWriter, read_log, write_log

- :func:`read_log` reads and validates EuRoC CSV / ``.csv.gz`` / Parquet, other text
  layouts described by a :class:`LogLayout`, and ROS bags (SPEC §1).
- :class:`LogWriter` / :func:`write_log` write the EuRoC layout atomically, in chunks.
- :mod:`imucal.io.validation`: gaps, sampling rate and jitter, saturation.
- :mod:`imucal.io.yamlfile`: schema'd YAML with key-path errors.
"""

from imucal.io.layout import LogLayout
from imucal.io.logs import ImuLog, LogWriter, write_log
from imucal.io.readers import LogInspection, inspect_log, read_log

__all__ = [
    "ImuLog",
    "LogInspection",
    "LogLayout",
    "LogWriter",
    "inspect_log",
    "read_log",
    "write_log",
]
