"""``imucal simulate multipos``: units on one body in N static poses, with known truth."""

from __future__ import annotations

from pathlib import Path

import click

from commands.options import (
    adc_bits_option,
    command,
    count_option,
    duration_option,
    force_option,
    handle_errors,
    initial_rest_option,
    name_callback,
    output_option,
    progress,
    rate_option,
    report_written,
    seed_option,
    unit_names_option,
)


@command("multipos")
@count_option(
    "--poses",
    min=2,
    max=10000,
    default=24,
    help="Number of static poses, including the initial rest.",
)
@unit_names_option(
    "imu0,imu1", "Comma-separated unit names; the first is the body's reference unit."
)
@click.option(
    "--body",
    default="body",
    show_default=True,
    callback=name_callback("body"),
    help="Body name in the truth.",
)
@click.option(
    "--preset",
    type=click.Choice(["adxl335", "tactical"]),
    default="adxl335",
    show_default=True,
    help="Sensor class: ADXL335 accelerometer + LY510 gyro, or tactical grade.",
)
@adc_bits_option("Write raw ADC counts of this resolution (zero at mid-scale + offset).")
@click.option(
    "--full-errors/--scale-only",
    default=True,
    show_default=True,
    help="Non-orthogonality and misalignment besides scale errors, or scale only.",
)
@click.option(
    "--bias-drift/--no-bias-drift",
    default=False,
    show_default=True,
    help="Keep the preset's Gauss-Markov and random-walk bias drift.",
)
@rate_option("Sampling rate.")
@initial_rest_option(30.0, "Initial rest (Tinit).")
@duration_option("--pose-s", max=1e5, default=5.0, help="Duration of each further static pose.")
@duration_option("--move-s", max=1e5, default=3.0, help="Duration of each move between poses.")
@seed_option
@output_option(help="Output folder: <unit>.csv per unit and truth.yaml.")
@force_option
@handle_errors
def multipos(
    poses: int,
    units: tuple[str, ...],
    body: str,
    preset: str,
    adc_bits: int | None,
    full_errors: bool,
    bias_drift: bool,
    rate_hz: float,
    initial_rest_s: float,
    pose_s: float,
    move_s: float,
    seed: int,
    output: Path,
    force: bool,
) -> None:
    """Simulate units rigidly on one body through N static poses joined by smooth turns.

    Writes OUTPUT/<unit>.csv (EuRoC layout; raw ADC counts with --adc-bits) and
    OUTPUT/truth.yaml (imucal.calibration/1: bias = offset, matrix = inv(S), A_mn).
    """
    from imucal.simulate.multipos import MultiposConfig, simulate_multipos, write_multipos

    config = MultiposConfig(
        poses=poses,
        units=units,
        body=body,
        rate_hz=rate_hz,
        initial_rest_s=initial_rest_s,
        pose_s=pose_s,
        move_s=move_s,
        preset=preset,  # type: ignore[arg-type]
        adc_bits=adc_bits,
        full_errors=full_errors,
        bias_drift=bias_drift,
        seed=seed,
    )
    progress(f"simulating {poses} poses for {', '.join(units)} ...")
    run = simulate_multipos(config)
    written = write_multipos(run, output, force=force)
    report_written(written)
