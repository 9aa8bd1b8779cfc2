"""``imucal identify``: a complete mechanism file from a sketch and its recording."""

from __future__ import annotations

from pathlib import Path

import click

from commands.options import (
    check_outputs,
    command,
    force_option,
    handle_errors,
    output_option,
    progress,
    quantity,
    time_tolerance_option,
)


@command(name="identify")
@click.argument(
    "sketch_file", metavar="SKETCH.yaml", type=click.Path(path_type=Path, dir_okay=False)
)
@output_option(help="The complete mechanism file to write (imucal.mechanism/1).")
@quantity(
    "--from-s",
    "s",
    min=0.0,
    max=1e7,
    dest="from_s",
    aliases=("--from",),
    help="Start of the stretch to fit, since the first sample [default: found "
    "automatically from the motion].",
)
@quantity(
    "--to-s",
    "s",
    min=0.0,
    max=1e7,
    dest="to_s",
    aliases=("--to",),
    help="End of the stretch to fit, since the first sample [default: automatic].",
)
@quantity(
    "--window-s",
    "s",
    min=0.5,
    max=1e4,
    default=4.0,
    dest="window_s",
    aliases=("--window",),
    help="Length of the windows over which the gyro rates are integrated.",
)
@quantity(
    "--unit-frame-sigma-deg",
    "deg",
    min=0.0,
    max=90.0,
    default=0.8,
    dest="unit_frame_sigma_deg",
    help="1-sigma of each unit's frame as a rigid orthogonal frame on its body (mounting, "
    "sensor axes), added in quadrature to every axis 1-sigma; 0 for simulated units.",
)
@quantity(
    "--vector-guess-sigma-m",
    "m",
    min=1e-4,
    max=10.0,
    dest="vector_guess_sigma_m",
    help="1-sigma per component of the vectors u the sketch gives (rough guesses): the "
    "prior of u is N(guess, sigma^2); it decides u only where the motion does not "
    "[default: the sketch's identify.vector_guess_sigma_m, else 0.05 m].",
)
@time_tolerance_option("Largest accepted timestamp difference between the units' logs.")
@force_option
@handle_errors
def identify(
    sketch_file: Path,
    output: Path,
    from_s: float | None,
    to_s: float | None,
    window_s: float,
    unit_frame_sigma_deg: float,
    vector_guess_sigma_m: float | None,
    time_tolerance: int,
    force: bool,
) -> None:
    """Identify the joint axes and joint vectors u of a mechanism from its recording.

    SKETCH.yaml is an imucal.mechanism/1 file whose axes and vectors may be missing or
    rough guesses (bodies, units, joints and logs must be there). Writes a complete
    mechanism file that `imucal estimate` reads, with every body's
    initial_orientation, the axes (reference frame, initial pose), the vectors (unit
    frames), their 1-sigma and excitation under identify:, and the largest 1-sigma of
    u as filter.sigma_vector_initial_m. Warnings name joints that did not move enough.
    A vector the sketch gives is the mean of u's prior (1-sigma --vector-guess-sigma-m):
    it decides u where the motion cannot locate it.
    """
    from imucal.estimation.inputs import load_inputs
    from imucal.identify import IdentifySettings, mechanism_mapping
    from imucal.identify import identify as run_identify
    from imucal.io.atomic import check_writable
    from imucal.io.yamlfile import read_yaml, write_yaml
    from imucal.kinematics.mechanism import SCHEMA, load_sketch

    if from_s is not None and to_s is not None and to_s <= from_s:
        raise click.UsageError(f"--to ({to_s} s) must be after --from ({from_s} s)")
    check_writable(output, force=force)
    sketch = load_sketch(sketch_file)
    check_outputs({"-o/--output": [output]}, [sketch_file, *sketch.logs.values()])
    inputs = load_inputs(sketch, time_tolerance_ns=time_tolerance)
    progress(f"identify: {len(sketch.joints)} joints, {inputs.t_ns.size} samples")
    settings = IdentifySettings(
        from_s=from_s,
        to_s=to_s,
        window_s=window_s,
        unit_frame_sigma_deg=unit_frame_sigma_deg,
        vector_guess_sigma_m=vector_guess_sigma_m,
    )
    result = run_identify(sketch, inputs.units, inputs.t_ns, settings)
    data = mechanism_mapping(read_yaml(sketch_file, schema=SCHEMA), result, sketch, output.parent)
    write_yaml(
        output,
        data,
        force=force,
        header=f"Written by imucal identify from {sketch_file.name} (see docs/identify.md).",
    )
    click.echo(f"stretch {result.stretch_s[0]:.2f}-{result.stretch_s[1]:.2f} s")
    for name, joint in result.joints.items():
        axis = "" if joint.axis_sigma_deg is None else f" axis ±{joint.axis_sigma_deg:.3f} deg"
        sig = [float(s.max()) for s in joint.vector_sigmas_m.values()]
        vec = f" u ±{1e3 * max(sig):.1f} mm" if sig else ""
        state = "" if joint.identified else " (not identified: sketch kept)"
        click.echo(f"{name} ({joint.type}):{axis}{vec}{state}")
    for warning in result.warnings:
        click.echo(f"warning: {warning}", err=True)
    click.echo(f"wrote {output}")
