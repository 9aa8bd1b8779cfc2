"""``imucal info LOG...``: validate IMU logs and print their summary."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import click

from commands.log_options import layout_from_options, log_layout_options
from commands.options import Quantity, command, handle_errors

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
@handle_errors
def info(
    logs: tuple[Path, ...],
    accel_range: float | None,
    gyro_range: float | None,
    **options: Any,
) -> None:
    """Validate IMU logs and print their summary.

    For each LOG (EuRoC CSV, .csv.gz, Parquet, another text layout through the options
    below, or a ROS bag): channels and units, rows, duration, sampling rate and jitter,
    gaps, per-channel range and saturation. A log that cannot be used is reported with
    its file and line, and the exit status is 1. A gap is such a problem unless
    --allow-gaps is given (the summary lists the gaps either way).
    """
    from imucal.errors import LogError
    from imucal.io.readers import inspect_log
    from imucal.io.summary import format_summary, summarize

    layout = layout_from_options(**options)
    allow_gaps = bool(options.get("allow_gaps"))
    factor = float(options.get("max_interval_factor") or 1.5)
    failed = 0
    for k, path in enumerate(logs):
        if k:
            click.echo("")
        try:
            inspection = inspect_log(path, layout=layout, max_interval_factor=factor)
        except LogError as exc:
            click.echo(f"Error: {exc}", err=True)
            failed += 1
            continue
        if inspection.log.n_samples < MIN_SAMPLES:
            click.echo(
                f"Error: {path}: only {inspection.log.n_samples} sample(s); a log needs at "
                f"least {MIN_SAMPLES} to have a rate",
                err=True,
            )
            failed += 1
            continue
        summary = summarize(
            inspection.log,
            max_interval_factor=factor,
            gap_lines=inspection.gap_lines,
            accel_full_scale=accel_range,
            gyro_full_scale=gyro_range,
        )
        click.echo(format_summary(summary))
        if inspection.gap_error is not None and not allow_gaps:
            click.echo(f"Error: {inspection.gap_error}", err=True)
            failed += 1
    if failed:
        if len(logs) > 1:
            click.echo(f"{failed} of {len(logs)} logs cannot be used", err=True)
        sys.exit(1)
