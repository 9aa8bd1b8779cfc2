"""``imucal info LOG...``: validate IMU logs and print their summary."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import click

from commands.log_options import layout_from_options, log_layout_options
from commands.options import Quantity, command, handle_errors, jobs_option

MIN_SAMPLES = 2
"""Fewest samples of a usable log (one interval, so a rate)."""


@command(name="info")
@click.argument("logs", nargs=-1, required=True, type=click.Path(path_type=Path, dir_okay=True))
@log_layout_options
@click.option(
    "--accel-range",
    type=Quantity(None, min=0.0, min_open=True),
    default=None,
    help="Accelerometer full scale in the log's units (m/s^2 or counts); samples at or "
    "beyond it count as saturated [default: judge from flat runs at the extremes].",
)
@click.option(
    "--gyro-range",
    type=Quantity(None, min=0.0, min_open=True),
    default=None,
    help="Gyroscope full scale in the log's units (rad/s or counts) [default: judge from "
    "flat runs at the extremes].",
)
@jobs_option(
    "Inspect several logs at once on this many processes (same output, same order).",
)
@handle_errors
def info(
    logs: tuple[Path, ...],
    accel_range: float | None,
    gyro_range: float | None,
    jobs: int,
    **options: Any,
) -> None:
    """Validate IMU logs and print their summary.

    For each LOG (EuRoC CSV, .csv.gz, Parquet, another text layout through the options
    below, or a ROS bag): channels and units, rows, duration, sampling rate and jitter,
    gaps, per-channel range and saturation. A log that cannot be used is reported with
    its file and line, and the exit status is 1. A gap is such a problem unless
    --allow-gaps is given (the summary lists the gaps either way).
    """
    from imucal.batch import Inspection, InspectionJob, JobOutcome, inspect_file, run_jobs

    layout = layout_from_options(**options)
    allow_gaps = bool(options.get("allow_gaps"))
    factor = float(options.get("max_interval_factor") or 1.5)
    batch = [
        InspectionJob(
            path,
            layout,
            factor,
            allow_gaps,
            accel_range,
            gyro_range,
            declared_accel_unit=options.get("accel_unit"),
            declared_gyro_unit=options.get("gyro_unit"),
        )
        for path in logs
    ]
    failed = 0

    def show(k: int, outcome: JobOutcome[Inspection]) -> None:
        nonlocal failed
        if k:
            click.echo("")
        if outcome.error is not None:
            click.echo(f"Error: {outcome.error}", err=True)
            failed += 1
            return
        assert outcome.value is not None
        click.echo(outcome.value.text)
        for warning in outcome.value.unit_warnings:
            click.echo(f"Warning: {warning}", err=True)
        if outcome.value.gap_error is not None:
            click.echo(f"Error: {outcome.value.gap_error}", err=True)
            failed += 1

    # one process: each summary as soon as it is ready; several: in the order given
    outcomes = run_jobs(inspect_file, batch, jobs=jobs, done=show if jobs == 1 else None)
    if jobs > 1:
        for k, outcome in enumerate(outcomes):
            show(k, outcome)
    if failed:
        if len(logs) > 1:
            click.echo(f"{failed} of {len(logs)} logs cannot be used", err=True)
        sys.exit(1)
