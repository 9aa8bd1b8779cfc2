"""``imucal pipeline [DIR] -o OUTDIR``: allan, align and estimate end to end, and a report."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import click

from commands.options import (
    command,
    handle_errors,
    jobs_option,
    output_option,
    progress,
    time_tolerance_option,
)


@command("pipeline")
@click.argument(
    "folder",
    metavar="[DIR]",
    required=False,
    type=click.Path(path_type=Path, file_okay=False),
)
@output_option(
    help="Output folder: noise/<unit>.yaml (+ .png), calibration.yaml (+ calibration/*.png), "
    "estimate/ (states.csv, summary.yaml, plots/), report.html, manifest.yaml.",
    file_okay=False,
)
@click.option(
    "--force",
    is_flag=True,
    help="Redo every step, even those whose inputs did not change, and overwrite outputs "
    "that the pipeline did not write.",
)
@click.option("--no-plots", is_flag=True, help="Skip the figures (and so the report's images).")
@click.option("--no-report", is_flag=True, help="Do not write report.html.")
@time_tolerance_option("Largest accepted timestamp difference between the mechanism's logs.")
@jobs_option(
    "Analyse the static logs (the allan steps) on this many processes; every output is "
    "that of one process. Each holds one log in memory.",
)
@handle_errors
def pipeline(
    folder: Path | None,
    output: Path,
    force: bool,
    no_plots: bool,
    no_report: bool,
    time_tolerance: int,
    jobs: int,
) -> None:
    """Run the whole lab workflow on DIR [default: the bundled sample_logs/].

    \b
    DIR/static/<unit>.csv            allan   -> OUTDIR/noise/<unit>.yaml
    DIR/multipos/<body>/<unit>.csv   align   -> OUTDIR/calibration.yaml
                                     (--body <body>=<units in file-stem order>)
    DIR/mechanism/mechanism.yaml     estimate (with the noise and calibration above)
                                             -> OUTDIR/estimate/
    DIR/mechanism/truth.yaml         optional known joint vectors (u errors)

    Logs may also be .csv.gz or .parquet; other files are ignored. Each step uses the
    defaults of its own command. A re-run skips the steps whose inputs (by SHA-256, see
    OUTDIR/manifest.yaml) and outputs are unchanged. When a step fails the earlier
    outputs stay as they are, the report and manifest say what failed, and the exit
    status is 1. OUTDIR/report.html is a single self-contained page of every table and
    figure.
    """
    from imucal.compilation import watch_compilation
    from imucal.pipeline import PipelineError, PipelineSettings, run_pipeline
    from imucal.runtime import without_huge_pages

    without_huge_pages()  # the allan step's long logs on ordinary pages, as in `allan`
    settings = PipelineSettings(time_tolerance_ns=time_tolerance, figures=not no_plots)
    watch_compilation(progress)  # a line every few seconds while numba compiles
    try:
        result = run_pipeline(
            folder,
            output,
            settings=settings,
            force=force,
            report=not no_report,
            progress=progress,
            jobs=jobs,
        )
    except PipelineError as exc:
        _echo_steps(exc.steps)
        click.echo(f"FAILED: step {exc.step}: {exc.cause}")
        where = [str(p) for p in (exc.manifest, exc.report) if p is not None and p.exists()]
        if where:
            click.echo(f"details: {', '.join(where)}")
        click.echo(f"Error: {exc}", err=True)
        raise SystemExit(1) from None
    _echo_steps(result.steps)
    if not no_report:
        click.echo(f"report: {result.report}")


def _echo_steps(steps: list[Any]) -> None:
    for step in steps:
        click.echo(
            f"{step.name}: {step.status}" + (f" ({step.seconds:.1f} s)" if step.seconds else "")
        )
