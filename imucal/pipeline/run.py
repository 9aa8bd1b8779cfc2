"""Running the planned steps in order under the output folder's lock, recording each in
the manifest, and writing the report."""

from __future__ import annotations

import time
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
from imucal.pipeline.steps import plan_steps

REPORT_NAME = "report.html"


def run_pipeline(
    root: Path | None,
    out_dir: Path,
    *,
    settings: PipelineSettings = DEFAULT_SETTINGS,
    force: bool = False,
    report: bool = True,
    progress: Progress | None = None,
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
    with output_lock(out_dir):
        return _run_locked(layout, root, out_dir, settings, force, report, say)


def _run_locked(
    layout: PipelineLayout,
    root: Path,
    out_dir: Path,
    settings: PipelineSettings,
    force: bool,
    report: bool,
    say: Progress,
) -> PipelineResult:
    manifest_path = out_dir / MANIFEST_NAME
    previous = _previous_records(manifest_path, out_dir, force, say)
    owned = {
        rel: digest
        for record in previous.values()
        if isinstance(record, dict)
        for rel, digest in (record.get("outputs") or {}).items()
    }
    outputs = _Outputs(out_dir, owned, force)
    steps = plan_steps(layout, out_dir, settings, progress=say)
    stale = sorted(set(previous) - {s.name for s in steps} - {"report"})
    for name in stale:
        say(f"note: step {name} is no longer part of {root}; its files are left as they are")
    records: dict[str, Any] = {s.name: previous[s.name] for s in steps if s.name in previous}
    outcomes: list[StepOutcome] = []
    failure: PipelineError | None = None
    for step in steps:
        if failure is not None:
            outcomes.append(StepOutcome(step.name, "not run", [], 0.0))
            continue
        started = time.perf_counter()
        old = previous.get(step.name) if isinstance(previous.get(step.name), dict) else None
        try:
            digests = {_label(p, root, out_dir): file_digest(p) for p in step.inputs().values()}
            digests["parameters"] = _parameters_digest(step.name, step.parameters)
            if not force and old is not None and _unchanged(old, digests, out_dir):
                say(f"{step.name}: inputs unchanged, skipped")
                outcomes.append(
                    StepOutcome(
                        step.name,
                        "skipped",
                        list(old.get("outputs") or {}),
                        0.0,
                        notes=list(old.get("notes") or []),
                    )
                )
                continue
            say(f"{step.name}: running ...")
            written, notes = step.run(outputs)
        except (ImucalError, OSError) as exc:
            seconds = time.perf_counter() - started
            failure = PipelineError(step.name, exc)
            records[step.name] = {
                "status": "failed",
                "finished_utc": _now(),
                "seconds": round(seconds, 3),
                "message": str(exc),
                # files of an earlier successful run stay the pipeline's own
                "outputs": dict((old or {}).get("outputs") or {}),
            }
            outcomes.append(StepOutcome(step.name, "failed", [], seconds, message=str(exc)))
            say(f"{step.name}: FAILED: {exc}")
            _write_manifest(manifest_path, layout, out_dir, records, "failed")
            continue
        seconds = time.perf_counter() - started
        rels = [outputs.rel(p) for p in written]
        records[step.name] = {
            "status": "done",
            "finished_utc": _now(),
            "seconds": round(seconds, 3),
            "inputs": digests,
            "outputs": {rel: file_digest(out_dir / rel) for rel in rels},
            "notes": list(notes),
        }
        outcomes.append(StepOutcome(step.name, "ran", rels, seconds, notes=list(notes)))
        say(f"{step.name}: done in {seconds:.1f} s")
        _write_manifest(manifest_path, layout, out_dir, records, "running")
    status = "failed" if failure is not None else "complete"
    report_path = out_dir / REPORT_NAME
    if report:
        from imucal.report import write_report

        try:
            outputs.plan([report_path])
            # the report reads what is in the folder: files of this run and the
            # pipeline's own are trusted, anything else is validated like an input
            _check_foreign(out_dir, _owned_now(records))
            write_report(report_path, out_dir, layout=layout, steps=outcomes, force=True)
            records["report"] = {
                "status": "done",
                "finished_utc": _now(),
                "outputs": {REPORT_NAME: file_digest(report_path)},
            }
            say(f"wrote {report_path}")
        except (ImucalError, OSError) as exc:
            if failure is None:
                failure = PipelineError("report", exc)
                status = "failed"
            say(f"report: FAILED: {exc}")
    _write_manifest(manifest_path, layout, out_dir, records, status)
    if failure is not None:
        failure.steps = outcomes
        failure.manifest = manifest_path
        failure.report = report_path if report else None
        raise failure
    return PipelineResult(
        out_dir=out_dir, layout=layout, steps=outcomes, manifest=manifest_path, report=report_path
    )
