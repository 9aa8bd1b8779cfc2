"""Running the planned steps in order under the output folder's lock, recording each in
the manifest, and writing the report."""

from __future__ import annotations

import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from imucal.errors import ImucalError
from imucal.io.atomic import check_folder_writable, output_lock
from imucal.pipeline.layout import PipelineLayout, default_sample_dir, find_layout
from imucal.pipeline.manifest import (
    MANIFEST_NAME,
    _label,
    _now,
    _parameters_digest,
    _previous_records,
    _unchanged,
    _write_manifest,
    file_digest,
)
from imucal.pipeline.model import (
    DEFAULT_SETTINGS,
    PipelineError,
    PipelineResult,
    PipelineSettings,
    Progress,
    StepOutcome,
)
from imucal.pipeline.outputs import _check_folders, _check_foreign, _Outputs, _owned_now
from imucal.pipeline.steps import _Step, plan_steps

REPORT_NAME = "report.html"


def run_pipeline(
    root: Path | None,
    out_dir: Path,
    *,
    settings: PipelineSettings = DEFAULT_SETTINGS,
    force: bool = False,
    report: bool = True,
    progress: Progress | None = None,
    jobs: int = 1,
) -> PipelineResult:
    """Run allan, align and estimate on a pipeline folder and write the report.

    Parameters
    ----------
    root
        The pipeline folder (layout in the module docstring); ``None``: the bundled
        ``sample_logs/``.
    out_dir
        Output folder (created if needed): ``noise/``, ``calibration.yaml``,
        ``calibration/``, ``estimate/``, ``report.html``, ``manifest.yaml``.
    settings
        Options of the steps.
    force
        Redo every step and overwrite outputs that the pipeline did not write.
    report
        Write ``report.html``.
    progress
        Called with progress lines (the command prints them on stderr).
    jobs
        Worker processes for the allan steps, ≥ 1: with more than one, the static logs
        that need their step run are analysed side by side first
        (:func:`imucal.batch.run_jobs`), and each step then writes its files at its
        turn; every output is that of a serial run, byte for byte.

    Returns
    -------
    PipelineResult

    Raises
    ------
    InputError
        The folder's layout is wrong (before anything runs).
    PipelineError
        A step failed (its cause attached); the earlier steps' outputs are intact.
    """
    say: Progress = progress if progress is not None else (lambda _msg: None)
    root = default_sample_dir() if root is None else Path(root)
    out_dir = Path(out_dir)
    layout = find_layout(root)
    check_folder_writable(out_dir)
    _check_folders(root, out_dir)
    if jobs < 1:
        raise ValueError(f"jobs must be at least 1, got {jobs!r}")
    with output_lock(out_dir):
        return _run_locked(layout, root, out_dir, settings, force, report, say, jobs)


@dataclass
class _Run:
    """One run of the pipeline under its lock: where it reads and writes, and the manifest's
    step records as they stand (updated as the steps finish)."""

    layout: PipelineLayout
    root: Path
    out_dir: Path
    outputs: _Outputs
    records: dict[str, Any]
    force: bool
    say: Progress
    #: Step name -> its input digests when they were taken before its turn (``--jobs``).
    digests: dict[str, dict[str, str]] = field(default_factory=dict)

    @property
    def manifest_path(self) -> Path:
        return self.out_dir / MANIFEST_NAME

    def write_manifest(self, status: str) -> None:
        _write_manifest(self.manifest_path, self.layout, self.out_dir, self.records, status)


def _run_locked(
    layout: PipelineLayout,
    root: Path,
    out_dir: Path,
    settings: PipelineSettings,
    force: bool,
    report: bool,
    say: Progress,
    jobs: int = 1,
) -> PipelineResult:
    manifest_path = out_dir / MANIFEST_NAME
    previous = _previous_records(manifest_path, out_dir, force, say)
    outputs = _Outputs(out_dir, _owned_now(previous), force)
    prefetched: dict[str, Any] = {}
    steps = plan_steps(layout, out_dir, settings, progress=say, prefetched=prefetched)
    stale = sorted(set(previous) - {s.name for s in steps} - {"report"})
    for name in stale:
        say(f"note: step {name} is no longer part of {root}; its files are left as they are")
    records: dict[str, Any] = {s.name: previous[s.name] for s in steps if s.name in previous}
    run = _Run(layout, root, out_dir, outputs, records, force, say)
    if jobs > 1:
        _analyse_ahead(run, steps, previous, settings, jobs, prefetched)
    outcomes: list[StepOutcome] = []
    failure: PipelineError | None = None
    for step in steps:
        if failure is not None:
            outcomes.append(StepOutcome(step.name, "not run", [], 0.0))
            continue
        old = previous.get(step.name) if isinstance(previous.get(step.name), dict) else None
        outcome, failure = _run_step(run, step, old)
        outcomes.append(outcome)
    status = "failed" if failure is not None else "complete"
    report_path = out_dir / REPORT_NAME
    if report:
        error = _write_report(run, report_path, outcomes)
        if error is not None and failure is None:
            failure = PipelineError("report", error)
            status = "failed"
    run.write_manifest(status)
    if failure is not None:
        failure.steps = outcomes
        failure.manifest = manifest_path
        failure.report = report_path if report else None
        raise failure
    return PipelineResult(
        out_dir=out_dir, layout=layout, steps=outcomes, manifest=manifest_path, report=report_path
    )


def _input_digests(run: _Run, step: _Step) -> dict[str, str]:
    """The step's input digests and its parameters' (what the manifest compares)."""
    digests = {_label(p, run.root, run.out_dir): file_digest(p) for p in step.inputs().values()}
    digests["parameters"] = _parameters_digest(step.name, step.parameters)
    return digests


def _analyse_ahead(
    run: _Run,
    steps: list[_Step],
    previous: Mapping[str, Any],
    settings: PipelineSettings,
    jobs: int,
    prefetched: dict[str, Any],
) -> None:
    """Analyse the static logs whose allan step will run on ``jobs`` processes, before
    the steps run (each step then only writes); a log that fails keeps its error for
    its step, which fails at its turn as in a serial run."""
    from imucal.batch import analyse_timed, run_jobs
    from imucal.pipeline.steps import allan_job

    pending: list[str] = []
    for step in steps:
        unit = step.name.removeprefix("allan:")
        if unit == step.name or unit not in run.layout.static_logs:
            continue
        old = previous.get(step.name) if isinstance(previous.get(step.name), dict) else None
        try:
            run.digests[step.name] = _input_digests(run, step)
        except ImucalError:
            continue  # the step fails at its turn, with this error
        if run.force or old is None or not _unchanged(old, run.digests[step.name], run.out_dir):
            pending.append(unit)
    if not pending:
        return
    batch = [allan_job(u, run.layout.static_logs[u], settings) for u in pending]
    run.say(f"allan: analysing {len(batch)} logs on {min(jobs, len(batch))} processes ...")
    outcomes = run_jobs(
        analyse_timed, batch, jobs=jobs, done=lambda k, _: run.say(f"allan:{pending[k]}: analysed")
    )
    prefetched.update(zip(pending, outcomes, strict=True))


def _run_step(
    run: _Run, step: _Step, old: Mapping[str, Any] | None
) -> tuple[StepOutcome, PipelineError | None]:
    """Skip a step whose last run is still valid, else run it; record it in the manifest.

    Returns
    -------
    outcome, failure
        What happened, and the error when the step failed (``None`` otherwise).
    """
    started = time.perf_counter()
    try:
        digests = run.digests.get(step.name) or _input_digests(run, step)
        if not run.force and old is not None and _unchanged(old, digests, run.out_dir):
            run.say(f"{step.name}: inputs unchanged, skipped")
            outputs = list(old.get("outputs") or {})
            return StepOutcome(
                step.name, "skipped", outputs, 0.0, notes=list(old.get("notes") or [])
            ), None
        run.say(f"{step.name}: running ...")
        written, notes = step.run(run.outputs)
    except (ImucalError, OSError) as exc:
        seconds = time.perf_counter() - started + step.seconds_elsewhere()
        run.records[step.name] = {
            "status": "failed",
            "finished_utc": _now(),
            "seconds": round(seconds, 3),
            "message": str(exc),
            # files of an earlier successful run stay the pipeline's own
            "outputs": dict((old or {}).get("outputs") or {}),
        }
        outcome = StepOutcome(step.name, "failed", [], seconds, message=str(exc))
        run.say(f"{step.name}: FAILED: {exc}")
        run.write_manifest("failed")
        return outcome, PipelineError(step.name, exc)
    seconds = time.perf_counter() - started + step.seconds_elsewhere()
    rels = [run.outputs.rel(p) for p in written]
    run.records[step.name] = {
        "status": "done",
        "finished_utc": _now(),
        "seconds": round(seconds, 3),
        "inputs": digests,
        "outputs": {rel: file_digest(run.out_dir / rel) for rel in rels},
        "notes": list(notes),
    }
    run.say(f"{step.name}: done in {seconds:.1f} s")
    run.write_manifest("running")
    return StepOutcome(step.name, "ran", rels, seconds, notes=list(notes)), None


def _write_report(run: _Run, path: Path, outcomes: list[StepOutcome]) -> Exception | None:
    """Write the report and record it; the error when it could not be written."""
    from imucal.report import write_report

    try:
        run.outputs.plan([path])
        # the report reads what is in the folder: files of this run and the
        # pipeline's own are trusted, anything else is validated like an input
        _check_foreign(run.out_dir, _owned_now(run.records))
        write_report(path, run.out_dir, layout=run.layout, steps=outcomes, force=True)
        run.records["report"] = {
            "status": "done",
            "finished_utc": _now(),
            "outputs": {REPORT_NAME: file_digest(path)},
        }
        run.say(f"wrote {path}")
    except (ImucalError, OSError) as exc:
        run.say(f"report: FAILED: {exc}")
        return exc
    return None
