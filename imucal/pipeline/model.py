"""The pipeline's settings, its step outcomes and result, and its error."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from imucal.calibration.procedure import AlignSettings
from imucal.errors import ImucalError
from imucal.pipeline.layout import PipelineLayout

Progress = Callable[[str], None]


StepStatus = Literal["ran", "skipped", "failed", "not run"]


class PipelineError(ImucalError):
    """A step of the pipeline failed; ``step`` names it, ``cause`` is the original error.

    The outputs of the steps before it are intact.
    """

    def __init__(self, step: str, cause: BaseException) -> None:
        self.step = step
        self.cause = cause
        self.steps: list[StepOutcome] = []
        self.manifest: Path | None = None
        self.report: Path | None = None
        super().__init__(
            f"pipeline step '{step}' failed: {cause}\n"
            "(the outputs of the earlier steps are intact; the manifest and the report "
            "record the failure)"
        )


@dataclass(frozen=True)
class PipelineSettings:
    """Options of the steps (their defaults are those of the single commands).

    Attributes
    ----------
    taus
        Allan averaging times (``"octave"``, ``"decade"``, ``"dense"`` or seconds).
    align
        Options of the calibration.
    time_tolerance_ns
        Largest accepted timestamp difference between the mechanism's logs, ns.
    figures
        Write the figures (PNG) of every step.
    """

    taus: str | tuple[float, ...] = "octave"
    align: AlignSettings = field(default_factory=AlignSettings)
    time_tolerance_ns: int = 0
    figures: bool = True


@dataclass(frozen=True)
class StepOutcome:
    """What happened to one step in this run.

    Attributes
    ----------
    name
        ``allan:<unit>``, ``align``, ``estimate`` or ``report``.
    status
        ``ran``, ``skipped`` (inputs and outputs unchanged), ``failed`` or ``not run``
        (an earlier step failed).
    outputs
        The step's files (relative to the output folder), written now or before.
    seconds
        Wall time of this run of the step, s (0 when skipped).
    notes
        Warnings and notes of the step (from its last run when skipped).
    message
        Why it failed, or ``None``.
    """

    name: str
    status: StepStatus
    outputs: list[str]
    seconds: float
    notes: list[str] = field(default_factory=list)
    message: str | None = None


@dataclass(frozen=True)
class PipelineResult:
    """Result of :func:`run_pipeline` (when no step failed)."""

    out_dir: Path
    layout: PipelineLayout
    steps: list[StepOutcome]
    manifest: Path
    report: Path

    def status_of(self, step: str) -> StepStatus:
        """The status of the step named ``step``."""
        for outcome in self.steps:
            if outcome.name == step:
                return outcome.status
        raise KeyError(step)


DEFAULT_SETTINGS = PipelineSettings()
"""The settings of the single commands' defaults (a frozen instance, shared)."""
