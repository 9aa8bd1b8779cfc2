"""``imucal simulate multipos``: units on one body in N static poses, with known truth."""

from __future__ import annotations

from pathlib import Path

import click

from commands.options import force_option, handle_errors, output_option, progress


def _units(ctx: click.Context, param: click.Parameter, value: str) -> tuple[str, ...]:
    names = tuple(n.strip() for n in value.split(",") if n.strip())
    if not names or len(set(names)) != len(names):
        raise click.BadParameter(f"expected distinct comma-separated unit names, got {value!r}")
    return names


@click.command("multipos")
@click.option(
    "--poses",
    type=click.IntRange(min=2),
    default=24,
    show_default=True,
    help="Number of static poses, including the initial rest.",
)
@click.option(
    "--units",
    default="imu0,imu1",
    show_default=True,
    callback=_units,
    help="Comma-separated unit names; the first is the body's reference unit.",
)
@click.option("--body", default="body", show_default=True, help="Body name in the truth.")
@click.option(
    "--preset",
    type=click.Choice(["adxl335", "tactical"]),
    default="adxl335",
    show_default=True,
    help="Sensor class: ADXL335 accelerometer + LY510 gyro, or tactical grade.",
)
@click.option(
    "--adc-bits",
    type=click.IntRange(6, 24),
    default=None,
    help="Write raw ADC counts of this resolution (zero at mid-scale + offset).",
)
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
@click.option(
    "--rate",
    "rate_hz",
    type=click.FloatRange(min=0, min_open=True),
    default=100.0,
    show_default=True,
    help="Sampling rate, Hz.",
)
@click.option(
    "--initial-rest-s",
    type=click.FloatRange(min=0, min_open=True),
    default=30.0,
    show_default=True,
    help="Initial rest (Tinit), s.",
)
@click.option(
    "--pose-s",
    type=click.FloatRange(min=0, min_open=True),
    default=5.0,
    show_default=True,
    help="Duration of each further static pose, s.",
)
@click.option(
    "--move-s",
    type=click.FloatRange(min=0, min_open=True),
    default=3.0,
    show_default=True,
    help="Duration of each move between poses, s.",
)
@click.option("--seed", type=int, default=0, show_default=True, help="Random seed.")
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
    for path in written:
        progress(f"wrote {path}")
