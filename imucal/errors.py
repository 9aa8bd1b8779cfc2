"""Exceptions of imucal: one base type, one subclass per domain.

Every error that a user can cause through bad input derives from :class:`ImucalError`;
the command line turns it into a message and exit status 1. Input errors carry where
the problem is (file, line, key) so the message can name it.
"""

from __future__ import annotations

from pathlib import Path


class ImucalError(Exception):
    """Base class of every error imucal raises on purpose."""


class InputError(ImucalError):
    """Input that cannot be used, located by file, line and/or key path.

    Parameters
    ----------
    message
        What is wrong and what was expected.
    path
        The file the problem is in, if any.
    line
        1-based line number in that file, if known.
    key
        Dotted key path inside a YAML/structured file, e.g. ``joints.elbow.vectors.imu3``.
    """

    def __init__(
        self,
        message: str,
        *,
        path: str | Path | None = None,
        line: int | None = None,
        key: str | None = None,
    ) -> None:
        self.message = message
        self.path = None if path is None else Path(path)
        self.line = line
        self.key = key
        super().__init__(self.__str__())

    def __str__(self) -> str:
        where = ", ".join(
            part
            for part in (
                None if self.path is None else str(self.path),
                None if self.line is None else f"line {self.line}",
            )
            if part is not None
        )
        parts = [p for p in (where, self.key, self.message) if p]
        return ": ".join(parts)


class LogError(InputError):
    """An IMU log that cannot be read or fails validation (SPEC §1)."""


class SchemaError(InputError):
    """A YAML file whose schema, keys or values are not what imucal expects."""


class OutputError(ImucalError):
    """An output that cannot be written where it was asked for (a folder in its place,
    a regular file among its parent folders, an output that is also an input, two
    outputs on one path, another run writing the same folder)."""


class OutputExistsError(OutputError):
    """An output that exists already and was not allowed to be overwritten."""


class NoiseError(ImucalError):
    """Noise characterisation cannot proceed (log too short, not static, ...)."""


class CalibrationError(ImucalError):
    """Calibration cannot proceed (no initial rest, degenerate poses, ...)."""


class MechanismError(InputError):
    """A mechanism description that is inconsistent (unknown unit, unconnected body, ...)."""


class EstimationError(ImucalError):
    """The filter cannot proceed or diverged (the message names the time and constraint)."""


class SimulationError(ImucalError):
    """Simulation parameters that cannot be simulated."""


class IdentifyError(ImucalError):
    """The joint geometry cannot be identified (no motion, no usable samples, ...)."""
