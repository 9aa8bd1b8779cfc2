"""``imucal simulate static``: units at rest (input of ``imucal allan``) with noise truth."""

from __future__ import annotations

from pathlib import Path

import click

from commands.options import (
    adc_bits_option,
    command,
    force_option,
    handle_errors,
    output_option,
    progress,
    quantity,
    rate_option,
    report_written,
    seed_option,
    unit_names_option,
)


@command("static")
@quantity(
    "--duration-h",
    "h",
    min=0,
    min_open=True,
    max=24.0 * 366,
    default=24.0,
    dest="hours",
    aliases=("--hours",),
    help="Length of each log.",
)
@rate_option("Sampling rate.")
@unit_names_option("imu0", "Comma-separated unit names, one log each.")
@click.option(
    "--preset",
    type=click.Choice(["adxl335", "tactical", "accel-only"]),
    default="adxl335",
    show_default=True,
    help="Sensor class: ADXL335 accelerometer + LY510 gyro, tactical grade, or an "
    "ADXL335 without gyroscope.",
)
@adc_bits_option("Quantise the output over the full range with this many bits (default: none).")
@click.option(
    "--format",
    "log_format",
    type=click.Choice(["csv", "csv.gz", "parquet"]),
    default="csv",
    show_default=True,
    help="Log file format.",
)
@seed_option
@output_option(help="Output folder: <unit>.<format> and <unit>.truth.yaml per unit.")
@force_option
@handle_errors
def static(
    hours: float,
    rate_hz: float,
    units: tuple[str, ...],
    preset: str,
    adc_bits: int | None,
    log_format: str,
    seed: int,
    output: Path,
    force: bool,
) -> None:
    """Simulate units lying still (z up) for --duration-h at --rate-hz, written in chunks.

    Writes OUTPUT/<unit>.<format> (EuRoC layout: m/s², rad/s) and OUTPUT/<unit>.truth.yaml
    (imucal.noise/1: the true white-noise density N, random walk K and Gauss-Markov
    sigma, tau_c of each axis).
    """
    from imucal.simulate.static import preset_unit, write_static

    models = [preset_unit(name, preset, adc_bits=adc_bits) for name in units]  # type: ignore[arg-type]
    progress(f"simulating {hours:g} h at {rate_hz:g} Hz for {', '.join(units)} ...")
    written = write_static(
        models,
        output,
        duration_s=hours * 3600.0,
        rate_hz=rate_hz,
        seed=seed,
        log_format=log_format,  # type: ignore[arg-type]
        force=force,
        progress=progress,
    )
    report_written(written)
