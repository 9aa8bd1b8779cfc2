"""``imucal pipeline [DIR] -o OUTDIR``: allan, align and estimate end to end, and a report."""

from __future__ import annotations

from pathlib import Path

import click

from commands.options import handle_errors, output_option, progress


@click.command("pipeline")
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
@click.option(
    "--time-tolerance",
    type=click.IntRange(min=0),
    default=0,
    show_default=True,
    help="Largest accepted timestamp difference between the mechanism's logs, ns.",
)
@handle_errors
def pipeline(
    folder: Path | None,
    output: Path,
    force: bool,
    no_plots: bool,
    no_report: bool,
    time_tolerance: int,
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
    from imucal.pipeline import PipelineSettings, run_pipeline

    settings = PipelineSettings(time_tolerance_ns=time_tolerance, figures=not no_plots)
    watch_compilation(progress)  # a line every few seconds while numba compiles
    result = run_pipeline(
        folder, output, settings=settings, force=force, report=not no_report, progress=progress
    )
    for step in result.steps:
        click.echo(
            f"{step.name}: {step.status}" + (f" ({step.seconds:.1f} s)" if step.seconds else "")
        )
    if not no_report:
        click.echo(f"report: {result.report}")
