"""Validation table of ``imucal identify`` (docs/identify.md): simulation and real trials.

    python scripts/identify_validation.py [--seeds 5] [--real /work/shared/real/tcma]
        [--estimate]

- Simulated pendulum (40 s at 100 Hz, 2 s rest), every body's unit frames rotated at
  random; the sketch's orientations off by 10°, its axes by 10°, its u by 5 cm: the
  largest axis error (sign counts) and perpendicular u error over all units.
- ``--estimate``: identify from two sketches (aligned frames, 60 s, 5 s rest), one with
  no axes and no vectors ("stripped") and one with rough guesses (axes 10° off, u 5 cm
  off: "guesses"), then ``imucal estimate`` on the written file: joint angle RMS against
  the encoders and the in-plane u errors.
- Real trials (``--real``): the same two sketches of each trial: "stripped" (no axes, no
  vectors) and "guesses" (the trial file's vectors each moved by 5 cm in a seeded random
  direction, its axes turned by 10°); each unit-frame axis against the trial's mechanism
  file (frames aligned at the initial pose, so the file's axis in n is the axis in every
  unit frame; without a sketch axis the sign is the stated convention, so the angle is
  taken modulo 180°), and the perpendicular u against ``model_vectors.yaml``.
- ``--real`` with ``--estimate``: identify -> estimate on each real trial from those
  sketches with the default commands (each axis's sign set to the trial file's, a
  convention), beside ``estimate`` on the trial's own file: KF1 joint angle RMS / max
  with the mean offset removed, final perpendicular u against the model, NIS above 99 %.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
import yaml

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

from identify_sim import angle_deg, make_case, perpendicular  # noqa: E402

from imucal.estimation.inputs import load_inputs  # noqa: E402
from imucal.identify import (  # noqa: E402
    IdentifyResult,
    IdentifySettings,
    identify,
    mechanism_mapping,
)
from imucal.io.yamlfile import read_yaml, write_yaml  # noqa: E402
from imucal.kinematics.mechanism import SCHEMA, load_sketch  # noqa: E402


def _identify(
    sketch: Path, out: Path, settings: IdentifySettings | None = None
) -> tuple[IdentifyResult, float]:
    mechanism = load_sketch(sketch)
    inputs = load_inputs(mechanism)
    start = time.perf_counter()
    result = identify(mechanism, inputs.units, inputs.t_ns, settings)
    elapsed = time.perf_counter() - start
    data = mechanism_mapping(read_yaml(sketch, schema=SCHEMA), result, mechanism, out.parent)
    write_yaml(out, data, force=True)
    return result, elapsed


def simulated(seeds: int, work: Path) -> list[str]:
    rows = [
        "| seed | max axis error (°) | max axis 1σ (°) | max ⊥u error (mm) | max u 1σ (mm) "
        "| time (s) |",
        "|---|---|---|---|---|---|",
    ]
    for seed in range(seeds):
        folder = work / f"sim{seed}"
        case = make_case(folder, seed=seed, orientation_error_deg=10.0)
        # the simulator's unit frames are exact: no unit-frame floor on the axis σ
        result, elapsed = _identify(
            case.sketch, folder / "mechanism.yaml", IdentifySettings(unit_frame_sigma_deg=0.0)
        )
        axis_err = u_err = axis_sig = u_sig = 0.0
        for joint in result.joints.values():
            for unit, u in joint.vectors_m.items():
                truth = case.axes[joint.name][unit]
                axis_err = max(axis_err, angle_deg(joint.axis_units[unit], truth))
                du = perpendicular(u, truth) - perpendicular(case.vectors[joint.name][unit], truth)
                u_err = max(u_err, float(np.linalg.norm(du)))
                axis_sig = max(axis_sig, joint.axis_sigmas_deg[unit])
                u_sig = max(u_sig, float(joint.vector_sigmas_m[unit].max()))
        rows.append(
            f"| {seed} | {axis_err:.3f} | {axis_sig:.3f} | {1e3 * u_err:.2f} | "
            f"{1e3 * u_sig:.2f} | {elapsed:.1f} |"
        )
    return rows


def _strip(sketch: dict[str, Any], src: Path) -> dict[str, Any]:
    for joint in sketch["joints"].values():
        joint.pop("axis", None)
        joint.pop("vectors", None)
    sketch["logs"] = {u: str(src / p) for u, p in sketch["logs"].items()}
    if sketch.get("reference"):
        sketch["reference"] = str(src / sketch["reference"])
    return sketch


#: Errors of the "guesses" sketch (as the simulator target's): u moved by this, m, in a
#: random direction; axes turned by this, deg.
GUESS_U_ERROR_M = 0.05
GUESS_AXIS_ERROR_DEG = 10.0
#: Seed of the guesses' random directions.
GUESS_SEED = 14


def _guesses(sketch: dict[str, Any], src: Path, seed: int = GUESS_SEED) -> dict[str, Any]:
    """The trial file as a sketch of rough guesses: every u moved by
    :data:`GUESS_U_ERROR_M` in a random direction, every axis turned by
    :data:`GUESS_AXIS_ERROR_DEG` about a random perpendicular (seeded)."""
    rng = np.random.default_rng(seed)
    for joint in sketch["joints"].values():
        if "axis" in joint:
            a = np.asarray(joint["axis"], dtype=float)
            perp = np.cross(a, rng.normal(size=3))
            perp /= np.linalg.norm(perp)
            t = np.radians(GUESS_AXIS_ERROR_DEG)
            joint["axis"] = (np.cos(t) * a + np.sin(t) * perp).tolist()
        for unit, v in joint.get("vectors", {}).items():
            d = rng.normal(size=3)
            joint["vectors"][unit] = (
                np.asarray(v) + GUESS_U_ERROR_M * d / np.linalg.norm(d)
            ).tolist()
    sketch["logs"] = {u: str(src / p) for u, p in sketch["logs"].items()}
    if sketch.get("reference"):
        sketch["reference"] = str(src / sketch["reference"])
    return sketch


#: The real trials' sketches: name -> how the trial file becomes one.
SKETCHES = {"stripped": _strip, "guesses": _guesses}


def real(
    root: Path, work: Path, trials: tuple[str, ...] = ("pend4", "kuka1")
) -> tuple[list[str], dict[tuple[str, str], Path]]:
    """The identify table of the real trials, both sketches; and the identified files,
    (trial, sketch) -> path (written as ``imucal identify`` writes them)."""
    rows = [
        "| trial | sketch | joint | range (°) | unit | axis error (°, mod 180) | axis 1σ (°) | "
        "data's axis 1σ (°) | ⊥u error vs model (mm) | u 1σ (mm) | warnings |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    identified: dict[tuple[str, str], Path] = {}
    for trial in trials:
        src = root / trial
        model = yaml.safe_load((src / "model_vectors.yaml").read_text())["vectors"]
        for kind, make in SKETCHES.items():
            original = yaml.safe_load((src / "mechanism.yaml").read_text())
            axes = {j: np.asarray(v["axis"], dtype=float) for j, v in original["joints"].items()}
            sketch_path = work / f"{trial}.{kind}.sketch.yaml"
            sketch_path.write_text(yaml.safe_dump(make(original, src), sort_keys=False))
            out = work / f"{trial}.{kind}.mechanism.yaml"
            result, elapsed = _identify(sketch_path, out)
            identified[(trial, kind)] = out
            for joint in result.joints.values():
                warn = "; ".join(
                    w.split(":")[0] + ": " + w.split(":")[1][:40] for w in joint.warnings
                )
                for unit, u in joint.vectors_m.items():
                    err = angle_deg(joint.axis_units[unit], axes[joint.name])
                    axis = joint.axis_units[unit]
                    du = perpendicular(u, axis) - perpendicular(
                        np.asarray(model[joint.name][unit]), axis
                    )
                    rows.append(
                        f"| {trial} | {kind} | {joint.name} | {joint.angle_range_deg:.0f} | "
                        f"{unit} | {min(err, 180 - err):.2f} | "
                        f"{joint.axis_sigmas_deg[unit]:.3f} | "
                        f"{joint.excitation.get('axis_data_sigma_deg', float('nan')):.3f} | "
                        f"{1e3 * np.linalg.norm(du):.1f} | "
                        f"{1e3 * joint.vector_sigmas_m[unit].max():.1f} | "
                        f"{warn} |"
                    )
            rows.append(f"| {trial} | {kind} | (identify time {elapsed:.0f} s) | | | | | | | | |")
            print("\n".join(rows[-1:]), file=sys.stderr, flush=True)
    return rows, identified


def _estimate(mechanism_file: Path, out: Path) -> dict[str, Any]:
    """``imucal estimate MECHANISM -o OUT`` with its defaults; the written summary."""
    from click.testing import CliRunner

    from commands.main import cli

    res = CliRunner().invoke(cli, ["estimate", str(mechanism_file), "-o", str(out), "--force"])
    summary = yaml.safe_load((out / "summary.yaml").read_text())
    summary["exit_code"] = res.exit_code
    return dict(summary)


def _align_signs(identified: Path, original: dict[str, Any]) -> list[str]:
    """Flip each identified axis to the sign of the trial file's axis (the sign is a
    convention: the reference's is the trial file's; a flip changes only the sign of the
    joint angle). Returns the flipped joints."""
    data = yaml.safe_load(identified.read_text())
    flipped = []
    for name, joint in data["joints"].items():
        ref = original["joints"][name].get("axis")
        if ref is not None and "axis" in joint and float(np.dot(joint["axis"], ref)) < 0.0:
            joint["axis"] = [-float(a) for a in joint["axis"]]
            flipped.append(name)
    identified.write_text(yaml.safe_dump(data, sort_keys=False))
    return flipped


def _u_nis(summary: dict[str, Any], model: dict[str, Any], original: dict[str, Any]) -> str:
    """Median and largest distance (mm) of the final u from the model's, perpendicular to
    the trial file's axis (frames aligned at the initial pose: the axis in n is the axis
    in every unit frame), and the fraction of updates above their 99 % NIS bound."""
    distances = []
    for joint, per_unit in (summary.get("joint_vectors") or {}).items():
        axis = np.asarray(original["joints"][joint]["axis"], dtype=float)
        for unit, u in per_unit.items():
            distances.append(
                float(np.linalg.norm(perpendicular(np.asarray(u) - model[joint][unit], axis)))
            )
    if not distances:
        return "-"
    above = 100 * float(summary["nis"]["fraction_above_99"])
    return f"{1e3 * np.median(distances):.0f} / {1e3 * max(distances):.0f}; {above:.1f} %"


def real_estimate(root: Path, work: Path, identified: dict[tuple[str, str], Path]) -> list[str]:
    """identify -> estimate from each sketch (the files :func:`real` identified), with
    estimate's default command, beside estimate on the trial's own (hand-fitted)
    mechanism file: per joint KF1 angle RMS and maximum with the mean offset removed (as
    benchmarks/real_trials.py), and the final u against the model."""
    kinds = list(SKETCHES)
    rows = [
        "| trial | joint | "
        + " | ".join(f"{k}: identify→estimate RMS / max (°)" for k in kinds)
        + " | trial's file RMS / max (°) | target (°) |",
        "|---|---|" + "---|" * len(kinds) + "---|---|",
    ]
    # issue #9's targets by rig: any trial folder (e.g. benchmarks/realigned_cuts.py's)
    trials = list(dict.fromkeys(trial for trial, _ in identified))
    for trial in trials:
        target = 1.5 if trial.startswith("pend") else 2.0
        if (trial, kinds[0]) not in identified:
            continue
        src = root / trial
        original = yaml.safe_load((src / "mechanism.yaml").read_text())
        ours: dict[str, dict[str, Any]] = {}
        info: list[str] = []
        for kind in kinds:
            path = identified[(trial, kind)]
            flipped = _align_signs(path, original)
            start = time.perf_counter()
            ours[kind] = _estimate(path, work / f"{trial}.{kind}.est")
            info.append(
                f"{kind}: estimate {time.perf_counter() - start:.0f} s, status "
                f"{ours[kind].get('status')}, axes flipped to the file's sign: "
                f"{flipped or 'none'}"
            )
        theirs = _estimate(src / "mechanism.yaml", work / f"{trial}.own.est")

        def cell(summary: dict[str, Any], joint: str) -> str:
            errors = summary.get("reference_errors") or {}
            if joint not in errors:
                return f"{summary.get('status')} (exit {summary['exit_code']})"
            e = errors[joint]
            return (
                f"{e['angle_rms_offset_removed_deg']:.2f} / {e['angle_max_offset_removed_deg']:.2f}"
            )

        for joint in original["joints"]:
            cells = " | ".join(cell(ours[k], joint) for k in kinds)
            rows.append(f"| {trial} | {joint} | {cells} | {cell(theirs, joint)} | {target} |")
        model = yaml.safe_load((src / "model_vectors.yaml").read_text())["vectors"]
        cells = " | ".join(_u_nis(ours[k], model, original) for k in kinds)
        rows.append(
            f"| {trial} | final ⊥u vs model, median / max (mm); NIS > 99 % | {cells} | "
            f"{_u_nis(theirs, model, original)} | ≤ 100 max |"
        )
        rows.append(f"| {trial} | ({'; '.join(info)}) |" + " |" * (len(kinds) + 2))
        print("\n".join(rows[-len(original["joints"]) - 2 :]), file=sys.stderr, flush=True)
    return rows


def identify_then_estimate(work: Path) -> list[str]:
    """identify -> estimate on the simulated pendulum (aligned frames, 60 s, 5 s rest)
    from the sketch with no axes and no vectors ("stripped") and from the sketch of rough
    guesses (axes 10° off, u 5 cm off: "guesses"): KF1 joint angle errors against the
    encoders and the u errors against the truth."""
    from click.testing import CliRunner

    from commands.main import cli

    rows = [
        "| sketch | joint | angle RMS (°) | max (°) |",
        "|---|---|---|---|",
    ]
    for kind in ("stripped", "guesses"):
        folder = work / f"ie-{kind}"
        case = make_case(folder, seed=11, duration_s=60.0, rest_s=5.0, drive_s=40.0, rotate=False)
        if kind == "stripped":
            sketch = yaml.safe_load(case.sketch.read_text())
            for joint in sketch["joints"].values():
                joint.pop("axis")
                joint.pop("vectors")
            case.sketch.write_text(yaml.safe_dump(sketch, sort_keys=False))
        runner = CliRunner()
        out = folder / "mechanism.yaml"
        res = runner.invoke(cli, ["identify", str(case.sketch), "-o", str(out), "--force"])
        assert res.exit_code == 0, res.output
        res = runner.invoke(
            cli,
            [
                "estimate",
                str(out),
                "-o",
                str(folder / "est"),
                "--force",
                "--true-vectors",
                str(folder / "truth.yaml"),
            ],
        )
        assert res.exit_code == 0, res.output
        summary = yaml.safe_load((folder / "est" / "summary.yaml").read_text())
        for joint, e in summary["reference_errors"].items():
            rows.append(
                f"| {kind} | {joint} | {e['angle_rms_deg']:.3f} | {e['angle_max_deg']:.3f} |"
            )
        errs = summary.get("joint_vector_errors") or {}
        initial = errs.get("initial_sum_m", float("nan"))
        final = errs.get("final_sum_observable_m", float("nan"))
        rows.append(
            f"| {kind} | Σ\\|Δu\\| initial (all) → final in-plane (m) | {initial} | {final} |"
        )
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--real", type=Path, default=None)
    parser.add_argument("--estimate", action="store_true")
    parser.add_argument("--trials", nargs="+", default=["pend4", "kuka1"])
    parser.add_argument(
        "--simulated-estimate",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="with --estimate: also identify -> estimate on the simulator",
    )
    args = parser.parse_args()
    if args.real is not None:
        for trial in args.trials:
            for name in ("mechanism.yaml", "model_vectors.yaml"):
                if not (args.real / trial / name).is_file():
                    parser.error(f"{args.real / trial}: not a trial folder (no {name} in it)")
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        if args.seeds:
            print("\n".join(simulated(args.seeds, work)), flush=True)
        if args.estimate and args.simulated_estimate:
            print()
            print("\n".join(identify_then_estimate(work)), flush=True)
        if args.real is not None:
            rows, identified = real(args.real, work, tuple(args.trials))
            print()
            print("\n".join(rows), flush=True)
            if args.estimate:
                print()
                print("\n".join(real_estimate(args.real, work, identified)), flush=True)


if __name__ == "__main__":
    main()
