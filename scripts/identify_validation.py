"""Validation table of ``imucal identify`` (docs/identify.md): simulation and real trials.

    python scripts/identify_validation.py [--seeds 5] [--real /work/shared/real/tcma]
        [--estimate]

- Simulated pendulum (40 s at 100 Hz, 2 s rest), every body's unit frames rotated at
  random; the sketch's orientations off by 10°, its axes by 10°, its u by 5 cm: the
  largest axis error (sign counts) and perpendicular u error over all units.
- ``--estimate``: identify from a sketch with no axes and no vectors (aligned frames,
  60 s, 5 s rest), then ``imucal estimate`` on the written file: joint angle RMS against
  the encoders and the in-plane u errors.
- Real trials (``--real``): a sketch with no axes and no vectors; each unit-frame axis
  against the trial's mechanism file (frames aligned at the initial pose, so the file's
  axis in n is the axis in every unit frame; without a sketch axis the sign is the
  stated convention, so the angle is taken modulo 180°), and the pendulum's
  perpendicular u against ``model_vectors.yaml``.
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
from imucal.identify import IdentifyResult, identify, mechanism_mapping  # noqa: E402
from imucal.io.yamlfile import read_yaml, write_yaml  # noqa: E402
from imucal.kinematics.mechanism import SCHEMA, load_sketch  # noqa: E402


def _identify(sketch: Path, out: Path) -> tuple[IdentifyResult, float]:
    mechanism = load_sketch(sketch)
    inputs = load_inputs(mechanism)
    start = time.perf_counter()
    result = identify(mechanism, inputs.units, inputs.t_ns)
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
        result, elapsed = _identify(case.sketch, folder / "mechanism.yaml")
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


def real(root: Path, work: Path) -> list[str]:
    rows = [
        "| trial | joint | range (°) | unit | axis error (°, mod 180) | axis 1σ (°) | "
        "⊥u error vs model (mm) | u 1σ (mm) | warnings |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for trial in ("pend4", "kuka1"):
        src = root / trial
        original = yaml.safe_load((src / "mechanism.yaml").read_text())
        model = yaml.safe_load((src / "model_vectors.yaml").read_text())["vectors"]
        axes = {j: np.asarray(v["axis"], dtype=float) for j, v in original["joints"].items()}
        sketch_path = work / f"{trial}.sketch.yaml"
        sketch_path.write_text(yaml.safe_dump(_strip(original, src), sort_keys=False))
        result, elapsed = _identify(sketch_path, work / f"{trial}.mechanism.yaml")
        for joint in result.joints.values():
            warn = "; ".join(w.split(":")[0] + ": " + w.split(":")[1][:40] for w in joint.warnings)
            for unit, u in joint.vectors_m.items():
                err = angle_deg(joint.axis_units[unit], axes[joint.name])
                axis = joint.axis_units[unit]
                du = perpendicular(u, axis) - perpendicular(
                    np.asarray(model[joint.name][unit]), axis
                )
                rows.append(
                    f"| {trial} | {joint.name} | {joint.angle_range_deg:.0f} | {unit} | "
                    f"{min(err, 180 - err):.2f} | {joint.axis_sigmas_deg[unit]:.3f} | "
                    f"{1e3 * np.linalg.norm(du):.1f} | "
                    f"{1e3 * joint.vector_sigmas_m[unit].max():.1f} | "
                    f"{warn} |"
                )
        rows.append(f"| {trial} | (identify time {elapsed:.0f} s) | | | | | | | |")
    return rows


def identify_then_estimate(work: Path) -> list[str]:
    from click.testing import CliRunner

    from commands.main import cli

    folder = work / "ie"
    case = make_case(folder, seed=11, duration_s=60.0, rest_s=5.0, drive_s=40.0, rotate=False)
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
    rows = ["| joint | angle RMS (°) | max (°) |", "|---|---|---|"]
    for joint, e in summary["reference_errors"].items():
        rows.append(f"| {joint} | {e['angle_rms_deg']:.3f} | {e['angle_max_deg']:.3f} |")
    errs = summary.get("joint_vector_errors") or {}
    initial = errs.get("initial_sum_m", float("nan"))
    final = errs.get("final_sum_observable_m", float("nan"))
    rows.append(f"| Σ\\|Δu\\| initial (all) → final in-plane (m) | {initial} | {final} |")
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--real", type=Path, default=None)
    parser.add_argument("--estimate", action="store_true")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        if args.seeds:
            print("\n".join(simulated(args.seeds, work)), flush=True)
        if args.estimate:
            print()
            print("\n".join(identify_then_estimate(work)), flush=True)
        if args.real is not None:
            print()
            print("\n".join(real(args.real, work)), flush=True)


if __name__ == "__main__":
    main()
