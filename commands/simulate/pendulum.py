"""``imucal simulate pendulum``: the paper's 2-DoF pendulum with known truth."""

from __future__ import annotations

from pathlib import Path

import click

from commands.options import (
    command,
    count_option,
    duration_option,
    force_option,
    handle_errors,
    output_option,
    progress,
    quantity,
    rate_option,
    seed_option,
)


@command("pendulum")
@output_option(
    help="Output directory: mechanism.yaml, run/imu0..3.csv, run/encoders.csv, "
    "noise/imu0..3.yaml (true noise), truth.yaml, truth.csv (and calibration.truth.yaml "
    "with --sensors-from).",
    file_okay=False,
)
@duration_option(
    "--duration-s",
    max=1e6,
    default=360.0,
    dest="duration",
    aliases=("--duration",),
    help="Length of the run (rest, drive, then free swing).",
)
@rate_option("Sampling rate of the units and encoders.", dest="rate")
@duration_option(
    "--rest-s",
    min_open=False,
    max=1e6,
    default=10.0,
    dest="rest",
    aliases=("--rest",),
    help="Initial hanging rest before the drive.",
)
@duration_option(
    "--drive-s",
    min_open=False,
    max=1e6,
    default=140.0,
    dest="drive_s",
    aliases=("--drive",),
    help="Length of the driven phase after the rest (the amplitude schedule is "
    "stretched to it; 0 for no drive).",
)
@quantity(
    "--amplitude-deg",
    "deg",
    min=0.0,
    max=180.0,
    min_open=True,
    max_open=True,
    default=45.0,
    dest="amplitude_deg",
    aliases=("--amplitude",),
    help="Peak target swing amplitude of the drive schedule (from about 48 deg the "
    "outermost unit's +-3 g accelerometer saturates; a warning says so).",
)
@seed_option
@quantity(
    "--u-error-sigma-m",
    "m",
    min=0.0,
    max=10.0,
    default=0.025,
    dest="u_error_sigma",
    aliases=("--u-error-sigma",),
    help="1-sigma error per component of the initial joint vectors in mechanism.yaml.",
)
@count_option(
    "--encoder-bits",
    min=1,
    max=32,
    default=12,
    help="Resolution of the joint encoders, bits (step 2*pi/2^bits rad).",
)
@click.option(
    "--accel-only-second",
    is_flag=True,
    help="Give the second unit of each body (imu1, imu3) no gyroscope.",
)
@click.option(
    "--sensors-from",
    "sensors_from",
    multiple=True,
    type=click.Path(exists=True, dir_okay=False, path_type=Path),
    help="imucal.calibration/1 truth of `imucal simulate multipos` (repeatable): each unit "
    "it names gets S = inv(matrix), offset = bias and its alignment A_mn as mounting; the "
    "output then has calibration.truth.yaml, named by mechanism.yaml.",
)
@click.option(
    "--gzip",
    "compress",
    is_flag=True,
    help="Write the CSV files (logs, encoders, truth) gzip-compressed as .csv.gz.",
)
@force_option
@handle_errors
def pendulum(
    output: Path,
    duration: float,
    rate: float,
    rest: float,
    drive_s: float,
    amplitude_deg: float,
    seed: int,
    u_error_sigma: float,
    encoder_bits: int,
    accel_only_second: bool,
    sensors_from: tuple[Path, ...],
    compress: bool,
    force: bool,
) -> None:
    """Simulate the paper's 2-DoF pendulum: 4 IMU logs, encoders, mechanism, truth.

    Two 0.8 m rods, units 0.15 m and 0.65 m below each joint (y up, revolute joints
    about z); a hanging rest, a base-torque drive, then a lightly damped free swing.
    With --sensors-from the units get the sensors (scale, misalignment, offset) and
    mountings of multi-position truth files; their logs are then raw and need the
    calibration (written as calibration.truth.yaml).
    """
    from imucal.io.atomic import check_writable
    from imucal.simulate.pendulum import (
        DriveProfile,
        PendulumConfig,
        config_with_sensors_from,
        pendulum_outputs,
        simulate_pendulum,
        write_pendulum,
    )

    for path in pendulum_outputs(output, compress=compress, calibration=bool(sensors_from)):
        check_writable(path, force=force)
    config = PendulumConfig(
        duration_s=duration,
        rate_hz=rate,
        rest_s=rest,
        seed=seed,
        u_error_sigma_m=u_error_sigma,
        encoder_bits=encoder_bits,
        accelerometer_only=("imu1", "imu3") if accel_only_second else (),
        drive=DriveProfile().stretched(drive_s).scaled(amplitude_deg) if drive_s > 0 else None,
    )
    config = config_with_sensors_from(config, sensors_from)
    if not config.ideal_calibration:
        check_writable(output / "calibration.truth.yaml", force=force)
    progress(f"simulating {config.n_samples} samples ({duration:g} s at {rate:g} Hz) ...")
    run = simulate_pendulum(config)
    for note in run.notes:
        progress(f"warning: {note}")
    write_pendulum(run, output, force=force, compress=compress)
    truth = run.truth
    angles = ", ".join(
        f"{joint} {abs(a).max() * 57.29577951308232:.1f} deg"
        for joint, a in truth.joint_angles_rad.items()
    )
    progress(
        f"wrote {output}/mechanism.yaml, run/, noise/, truth.yaml, truth.csv"
        f"{'.gz' if compress else ''}"
        f"{'' if config.ideal_calibration else ', calibration.truth.yaml'}; "
        f"max |angle|: {angles}; "
        f"initial vector error sum {run.initial_vector_error_sum_m:.4f} m"
    )
