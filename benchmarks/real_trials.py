"""KF1 and KF2 on the real development trials, beside the published TCMA figures.

Runs ``imucal estimate``'s filter with its defaults (no options, no padding: the run is
started from whatever quasi-static window the recording offers) on each trial folder
(``mechanism.yaml``, ``model_vectors.yaml``, ``run/`` logs and reference) and prints,
per trial and filter:

- per joint: the angle error RMS and maximum against the reference with its mean
  offset removed (the reference's zero is arbitrary: encoder zero, marker IK), deg;
- u: the final distance of each estimated joint vector from the model's vector
  perpendicular to the joint axis (the along-axis component is not observable and held),
  median and maximum, mm, and how many lie within 1σ and 2σ of the model (σ of the
  estimate ⊥ the axis);
- NIS: mean per degree of freedom and the fraction of updates above their 99 % bound;
- the start (window length) and the filter's run time.

With ``--identify``, ``imucal identify`` (a batch fit of the same recording, Seel et al.
2014) runs on each trial first, as a second method for u: the table then also gives the
median and maximum distance ⊥ the axis of KF1's final u from identify's, and a row
``KF1-id`` for the filter started from identify's file (its u and per-vector σ).

The published figures (Osman et al., "Tightly coupled motion capture", arXiv 2505.08193;
IMU only, RMS joint angle) are ≤ 3.24° for the KUKA arm and ≤ 3.75° for the pendulum;
they may come from other recordings of the same rigs.

With ``--redraws N``, KF1 also runs on N other draws of each trial file's u
perturbation (the model's u plus N(0, 25 mm) per component, as the files in
``shared/real/`` were made; seeds 1000, 1001, ...), with the default settings and with
``hold_unlocated_vectors: false``, and KF2 beside them: the judging trials' files are made
the same way, with other draws.

With ``--realigned-cuts S,S,...``, KF1 and KF2 also run on each trial cut at those times
and aligned again there (``benchmarks/realigned_cuts.py``): other recordings of the same
rigs as the converter makes them, frames aligned at their first sample.

Usage::

    python benchmarks/real_trials.py [--identify] [--redraws N] [--set KEY=VALUE ...]
        [--realigned-cuts S,S,...]
        [TRIAL_DIR ...]   # default: the two trials under ../shared/real/tcma/
"""

from __future__ import annotations

import argparse
import math
import shutil
import sys
import tempfile
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from imucal.errors import EstimationError, IdentifyError
from imucal.estimation import run as run_module
from imucal.estimation.evaluation import evaluate_run
from imucal.estimation.inputs import filter_settings, load_inputs, read_true_vectors
from imucal.io.reference import read_reference
from imucal.io.states import nis_statistics
from imucal.kinematics.mechanism import Mechanism, load_mechanism

sys.path.insert(0, str(Path(__file__).resolve().parent))  # realigned_cuts, beside this file

#: --redraws: the σ per component of the files' u perturbation (shared/real/README), m,
#: and the first seed.
REDRAW_SIGMA_M = 0.025
REDRAW_SEED = 1000

#: Published IMU-only RMS joint-angle errors (TCMA paper), deg, by rig.
PUBLISHED_DEG = {"kuka": 3.24, "pend": 3.75}


def default_trials() -> list[Path]:
    """``shared/real/tcma/{kuka1,pend4}`` in the nearest folder above this file."""
    for parent in Path(__file__).resolve().parents:
        root = parent / "shared" / "real" / "tcma"
        if root.is_dir():
            return [root / "kuka1", root / "pend4"]
    return []


@dataclass(frozen=True)
class TrialRow:
    """One filter on one trial (angles deg, u mm)."""

    trial: str
    label: str
    status: str
    joints: dict[str, tuple[float, float]]
    u_median_mm: float
    u_max_mm: float
    u_within_1sigma: int
    u_within_2sigma: int
    u_count: int
    nis_mean_per_dof: float
    nis_above_99: float
    window_samples: int
    window_s: float
    runtime_s: float
    u_vs_identify_mm: list[float] = field(default_factory=list)


def identify_trial(folder: Path, output_dir: Path) -> Mechanism:
    """``imucal identify`` on a trial's mechanism file (its vectors as the guesses)."""
    from imucal.identify.run import complete_mechanism

    complete, _, _ = complete_mechanism(load_mechanism(folder / "mechanism.yaml"), output_dir)
    return complete


def run_trial(
    folder: Path,
    estimate_vectors: bool,
    *,
    mechanism: Mechanism | None = None,
    identified: Mechanism | None = None,
    label: str | None = None,
    changes: Mapping[str, Any] | None = None,
) -> TrialRow:
    """The default filter (KF1 or KF2) on one trial folder.

    ``mechanism`` replaces the folder's file (e.g. identify's); ``identified`` gives
    identify's u, to which the final u's distance is reported; ``changes`` are
    :class:`FilterSettings` fields set besides the defaults.
    """
    if mechanism is None:
        mechanism = load_mechanism(folder / "mechanism.yaml")
    inputs = load_inputs(mechanism)
    settings = replace(
        filter_settings(mechanism.filter, {}, path=mechanism.source),
        estimate_vectors=estimate_vectors,
        **dict(changes or {}),
    )
    label = label or ("KF1" if estimate_vectors else "KF2")
    status = "complete"
    try:
        result = run_module.run_filter(mechanism, inputs.units, inputs.t_ns, settings)
    except run_module.FilterDivergedError as exc:
        result, status = exc.partial, f"diverged at {exc.time_s:.2f} s"
    truth = read_true_vectors(folder / "model_vectors.yaml")
    reference = None if mechanism.reference is None else read_reference(mechanism.reference)
    outcome = evaluate_run(
        mechanism,
        result,
        inputs,
        label=label,
        settings=settings,
        reference=reference,
        true_vectors_m=truth,
        status=status,
    )
    joints: dict[str, tuple[float, float]] = {}
    if outcome.comparison is not None:
        for name, err in outcome.comparison.joints.items():
            joints[name] = (err.angle_rms_offset_removed_deg, err.angle_max_offset_removed_deg)
    distances, within, within1 = [], 0, 0
    assert outcome.vector_errors is not None
    for joint, units in outcome.vector_errors.final_m.items():
        for unit, error in units.items():
            axis = outcome.vector_errors.axis_in_unit.get(joint, {}).get(unit)
            perp = error if axis is None else error - axis * float(error @ axis)
            sigma = np.asarray(result.vector_sigma_m[joint][unit])
            sigma_perp = math.sqrt(
                float(np.sum(sigma**2 * (1.0 - (0.0 if axis is None else axis**2))))
            )
            distance = float(np.linalg.norm(perp))
            distances.append(distance)
            within += distance <= 2.0 * sigma_perp
            within1 += distance <= sigma_perp
    vs_identify: list[float] = []
    if identified is not None:
        for joint, units in result.vectors_m.items():
            axis_ref = np.asarray(mechanism.joints[joint].axis, dtype=np.float64)
            for unit, track in units.items():
                delta = track[-1] - np.asarray(identified.joints[joint].vectors_m[unit])
                axis = outcome.vector_errors.axis_in_unit.get(joint, {}).get(unit)
                axis = axis_ref / np.linalg.norm(axis_ref) if axis is None else axis
                vs_identify.append(1e3 * float(np.linalg.norm(delta - axis * (delta @ axis))))
    # over the updates (constraint_update_every > 1 records none between them)
    consistency = nis_statistics(result.nis, result.nis_dof)
    start = result.start
    return TrialRow(
        trial=folder.name,
        label=label,
        status=status,
        joints=joints,
        u_median_mm=1e3 * float(np.median(distances)),
        u_max_mm=1e3 * float(np.max(distances)),
        u_within_1sigma=int(within1),
        u_within_2sigma=int(within),
        u_count=len(distances),
        nis_mean_per_dof=float(consistency["mean_per_dof"]),
        nis_above_99=float(consistency["fraction_above_99"]),
        window_samples=int(start.get("window_samples", 0)),
        window_s=float(start.get("window_s", 0.0)),
        runtime_s=float(result.runtime_s),
        u_vs_identify_mm=vs_identify,
    )


def redrawn_file(folder: Path, seed: int, scratch: Path) -> Path:
    """The trial's mechanism file with its u drawn anew as the model's plus N(0, 25 mm)
    per component (how ``shared/real/``'s files were made; seeded), the logs and the
    reference named by absolute path, written into ``scratch``. Returns its path."""
    import yaml

    raw = yaml.safe_load((folder / "mechanism.yaml").read_text())
    model = yaml.safe_load((folder / "model_vectors.yaml").read_text())["vectors"]
    rng = np.random.default_rng(seed)
    for joint, per_unit in model.items():
        for unit, vector in per_unit.items():
            drawn = np.asarray(vector, dtype=np.float64) + rng.normal(0.0, REDRAW_SIGMA_M, 3)
            raw["joints"][joint]["vectors"][unit] = drawn.tolist()
    base = folder.resolve()  # the file is written elsewhere: absolute paths
    raw["logs"] = {unit: str(base / path) for unit, path in raw["logs"].items()}
    if raw.get("reference"):
        raw["reference"] = str(base / raw["reference"])
    out = scratch / f"{folder.name}-draw{seed}" / "mechanism.yaml"
    out.parent.mkdir(parents=True, exist_ok=True)
    shutil.copy(folder / "model_vectors.yaml", out.parent / "model_vectors.yaml")
    out.write_text(yaml.safe_dump(raw, sort_keys=False))
    return out


def _figures_cell(row: TrialRow, worst_joint: str | None = None) -> str:
    """Worst joint RMS (deg; named when ``worst_joint`` is given), u median and maximum
    (mm) and the share of updates above the 99 % bound, as the extra tables print them."""
    worst = max((r for r, _ in row.joints.values()), default=math.nan)
    named = "" if worst_joint is None else f" ({worst_joint})"
    return (
        f"{worst:4.2f} deg{named} {row.u_median_mm:5.1f} {row.u_max_mm:5.1f} mm "
        f"{100 * row.nis_above_99:4.1f} %"
    )


def print_redraws(folders: list[Path], count: int, scratch: Path) -> None:
    """KF1 on ``count`` draws of each trial file's perturbation (seeds 1000, 1001, ...),
    with the default settings and with the u the motion cannot locate estimated
    (``hold_unlocated_vectors: false``, the filter before that hold), and KF2 (every u
    held) beside them."""
    print()
    print(
        "on other draws of the file's u (model + N(0, 25 mm) per component): worst "
        "joint RMS / u median / u max / updates above the 99 % bound"
    )
    runs: list[tuple[str, bool, dict[str, Any]]] = [
        ("KF1 default", True, {}),
        ("KF1 hold_unlocated_vectors: false", True, {"hold_unlocated_vectors": False}),
        ("KF2", False, {}),
    ]
    print(f"{'trial':8} {'seed':>5}  " + " ".join(f"{label:<34}" for label, _, _ in runs))
    for folder in folders:
        for seed in range(REDRAW_SEED, REDRAW_SEED + count):
            path = redrawn_file(folder, seed, scratch)
            cells = []
            for _, estimate_vectors, changes in runs:
                row = run_trial(
                    path.parent, estimate_vectors, mechanism=load_mechanism(path), changes=changes
                )
                cells.append(_figures_cell(row))
            print(f"{folder.name:8} {seed:5d}  " + " ".join(f"{c:<34}" for c in cells), flush=True)


def print_realigned_cuts(
    folders: list[Path], cuts_s: list[float], scratch: Path, changes: Mapping[str, Any]
) -> None:
    """KF1 and KF2 (default command) on each trial cut at each of ``cuts_s`` and aligned
    again there (:func:`realigned_cuts.realigned_cut`: another recording of the same rig
    as the converter would have made it), the u against the model's turned alike."""
    from realigned_cuts import realigned_cut

    print()
    print(
        "cut and aligned again at the cut (benchmarks/realigned_cuts.py): worst joint RMS "
        "(joint) / u median / u max / updates above the 99 % bound / window"
    )
    print(f"{'trial':8} {'cut s':>6}  {'KF1':<44} {'KF2':<44}")
    for folder in folders:
        for cut in cuts_s:
            try:
                made = realigned_cut(folder, cut, scratch / f"{folder.name}-cut{cut:g}")
            except ValueError as exc:
                print(f"{folder.name:8} {cut:6.2f}  skipped: {exc}")
                continue
            cells = []
            for estimate_vectors in (True, False):
                try:
                    row = run_trial(made.folder, estimate_vectors, changes=changes)
                except EstimationError as exc:
                    cells.append(f"refused: {str(exc)[:60]}")
                    continue
                worst_joint = max(row.joints, key=lambda j: row.joints[j][0])
                cells.append(
                    _figures_cell(row, worst_joint)
                    + f" {row.window_samples:3d}"
                    + ("" if row.status == "complete" else f" {row.status}")
                )
            print(f"{folder.name:8} {cut:6.2f}  " + " ".join(f"{c:<44}" for c in cells), flush=True)


def settings_section(pairs: list[str]) -> dict[str, Any]:
    """``KEY=VALUE`` pairs (``--set``) as a mechanism file's ``filter:`` section, checked
    by :func:`filter_settings` (an unknown key or a wrong value stops here, named): keys
    are its keys, values numbers as Python reads them (YAML 1.1 reads 1e-5 as a string),
    else YAML scalars (true, false)."""
    import yaml

    section: dict[str, Any] = {}
    for pair in pairs:
        key, sep, value = pair.partition("=")
        if not sep:
            raise SystemExit(f"--set {pair!r}: expected KEY=VALUE")
        try:
            section[key.strip()] = (
                float(value) if "." in value or "e" in value.lower() else int(value)
            )
        except ValueError:
            section[key.strip()] = yaml.safe_load(value)
    filter_settings(section, {})
    return section


def _settings_changes(pairs: list[str]) -> dict[str, Any]:
    """``--set`` pairs as :class:`FilterSettings` changes (field names)."""
    section = settings_section(pairs)
    checked = filter_settings(section, {})
    return {key: getattr(checked, key) for key in section}


def _published(trial: str) -> str:
    for key, value in PUBLISHED_DEG.items():
        if trial.startswith(key):
            return f"≤ {value:.2f}"
    return "-"


def print_table(rows: list[TrialRow]) -> None:
    """The per-joint table, then the u / NIS / time table."""
    print("joint angle error, mean offset removed (deg): RMS / max")
    print(f"{'trial':8} {'filter':6} {'joint':6} {'RMS':>7} {'max':>7}  published RMS (TCMA)")
    for row in rows:
        for joint, (rms, peak) in row.joints.items():
            print(
                f"{row.trial:8} {row.label:6} {joint:6} {rms:7.2f} {peak:7.2f}  "
                f"{_published(row.trial)}"
            )
        worst = max(r for r, _ in row.joints.values()) if row.joints else math.nan
        print(f"{row.trial:8} {row.label:6} {'worst':6} {worst:7.2f}")
    print()
    print(
        f"{'trial':8} {'filter':6} {'status':10} {'|du_perp| med':>13} {'max':>7} "
        f"{'<=1sig':>6} {'<=2sig':>6} {'NIS/dof':>8} {'>99%':>6} {'window':>12} {'time s':>7}"
    )
    for row in rows:
        print(
            f"{row.trial:8} {row.label:6} {row.status:10} {row.u_median_mm:10.1f} mm "
            f"{row.u_max_mm:7.1f} {row.u_within_1sigma:>3}/{row.u_count:<2} "
            f"{row.u_within_2sigma:>3}/{row.u_count:<2} "
            f"{row.nis_mean_per_dof:8.3f} {100 * row.nis_above_99:5.1f}% "
            f"{row.window_samples:4d} {row.window_s:5.2f} s {row.runtime_s:7.2f}"
        )
    # KF2 holds u at the file's values: only KF1's u are compared
    identified = [row for row in rows if row.u_vs_identify_mm and row.label.startswith("KF1")]
    if identified:
        print()
        print("final u against identify's (a batch fit of the same recording), ⊥ the axis")
        for row in identified:
            values = np.asarray(row.u_vs_identify_mm)
            print(
                f"{row.trial:8} {row.label:6} median {np.median(values):6.1f} mm "
                f"max {np.max(values):6.1f} mm  ({', '.join(f'{v:.0f}' for v in values)})"
            )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("trials", nargs="*", type=Path)
    parser.add_argument(
        "--identify",
        action="store_true",
        help="run imucal identify first: KF1's u against identify's, and KF1 from its file",
    )
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="a FilterSettings field for every run (e.g. sigma_joint_position_m=1e-5)",
    )
    parser.add_argument(
        "--redraws",
        type=int,
        default=0,
        metavar="N",
        help="also run KF1 on N other draws of each file's u perturbation (seeds 1000...)",
    )
    parser.add_argument(
        "--realigned-cuts",
        default="",
        metavar="S,S,...",
        help="also run KF1 and KF2 on each trial cut at these times (s) and aligned again "
        "there (benchmarks/realigned_cuts.py)",
    )
    args = parser.parse_args(argv)
    changes = _settings_changes(args.set)
    if not args.trials:
        args.trials = default_trials()
        if not args.trials:
            parser.error("no trial folders given and no shared/real/tcma/ above this file")
    for folder in args.trials:
        if not (folder / "mechanism.yaml").is_file():
            parser.error(f"{folder}: not a trial folder (no mechanism.yaml in it)")
    rows: list[TrialRow] = []
    with tempfile.TemporaryDirectory() as scratch:
        for folder in args.trials:
            identified = None
            if args.identify:
                try:
                    identified = identify_trial(folder, Path(scratch) / folder.name)
                except IdentifyError as exc:
                    print(f"{folder.name}: identify refused: {exc}", file=sys.stderr)
            for estimate_vectors in (True, False):
                try:
                    rows.append(
                        run_trial(
                            folder,
                            estimate_vectors,
                            identified=identified if estimate_vectors else None,
                            changes=changes,
                        )
                    )
                except EstimationError as exc:
                    print(f"{folder.name}: refused: {exc}", file=sys.stderr)
            if identified is not None:
                rows.append(
                    run_trial(
                        folder, True, mechanism=identified, identified=identified, label="KF1-id"
                    )
                )
    print_table(rows)
    if args.redraws > 0:
        with tempfile.TemporaryDirectory() as scratch:
            print_redraws(args.trials, args.redraws, Path(scratch))
    if args.realigned_cuts:
        cuts = [float(x) for x in args.realigned_cuts.split(",") if x]
        with tempfile.TemporaryDirectory() as scratch:
            print_realigned_cuts(args.trials, cuts, Path(scratch), changes)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
