"""What a run's mean NIS is made of: the NIS per constraint group, simulated and real.

`imucal estimate` reports one NIS, νᵀ S⁻¹ ν over all constraint rows, whose mean per
degree of freedom is 1 for a consistent filter. In simulation it averages 0.23 (issue
#9). This script runs the default KF1 through the numpy reference loop
(:func:`imucal.estimation.run.run_filter_reference`, with an update observer) on the
simulated pendulum of ``scripts/paper_table.py`` and on the real development trials,
and prints per constraint group (a joint's position, velocity or orientation rows, a
placement, a u consistency):

- ``NIS/dof``: the mean over the steps of the group's own NIS, ν_gᵀ S_gg⁻¹ ν_g / rows
  (:func:`imucal.estimation.ekf.group_nis`), 1 for a consistent group;
- ``rms ν``: the RMS innovation of its rows (m, m/s or rad);
- ``√HPHᵀ``: the RMS of the predicted spread of the innovation from the state's
  uncertainty, the diagonal of S minus R;
- ``√R nom``: the RMS nominal deviation of the rows (the settings' σ, with the gyro
  noise term of the velocity rows);
- ``√R added``: the RMS deviation the matching of R added (0 where R stayed nominal);

and the whole run's mean NIS per dof, over all rows and over all rows but the u
consistency ones. A group whose innovation is far below both spreads is cautious
because of its R (``√R nom`` ≫ rms ν) or because of P (``√HPHᵀ`` ≫ rms ν).

Usage::

    python scripts/nis_by_group.py [--minutes 2] [--seed 0] [--set KEY=VALUE ...] [TRIAL_DIR ...]
    # default trials: ../shared/real/tcma/pend4 and kuka1, when present
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from imucal.estimation.ekf import UpdateResult, group_nis
from imucal.estimation.inputs import filter_settings, load_inputs
from imucal.estimation.observations import ObservationModel
from imucal.estimation.run import (
    EstimateResult,
    FilterSettings,
    UnitInput,
    run_filter_reference,
)
from imucal.kinematics.mechanism import Mechanism, load_mechanism

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
from real_trials import default_trials, settings_section  # type: ignore[import-not-found]

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
UpdateObserver = Callable[[int, UpdateResult], None]


@dataclass
class GroupStats:
    """What the update observer collects over one run (see the module notes).

    Per step: the group NIS per dof (groups,), ν² (m,), the diagonal of S (m,) and of
    the nominal R (m,), and the NIS per dof over all rows and over all rows but the u
    consistency ones.
    """

    names: list[str]
    row_group: npt.NDArray[np.int64]
    consistency_rows: npt.NDArray[np.bool_]
    group_nis: list[list[float]] = field(default_factory=list)
    nu2: list[FloatArray] = field(default_factory=list)
    s_diag: list[FloatArray] = field(default_factory=list)
    r_nominal: list[FloatArray] = field(default_factory=list)
    total: list[float] = field(default_factory=list)
    without_consistency: list[float] = field(default_factory=list)


def observe(observations: ObservationModel) -> tuple[GroupStats, UpdateObserver]:
    """An empty :class:`GroupStats` for the model's groups and the update observer for
    :func:`run_filter_reference` that fills it."""
    names = list(observations.group_names)
    row_group = np.asarray(observations.row_group, dtype=np.int64)
    consistency = np.array([names[g].startswith("u consistency") for g in row_group], dtype=bool)
    stats = GroupStats(names, row_group, consistency)
    keep = ~consistency

    def record(k: int, update: UpdateResult) -> None:
        nu, s = update.innovation, update.innovation_cov
        assert update.measurement_var is not None
        stats.group_nis.append(group_nis(observations, nu, s))
        stats.nu2.append(nu * nu)
        stats.s_diag.append(np.diag(s).copy())
        stats.r_nominal.append(update.measurement_var.copy())
        stats.total.append(float(nu @ np.linalg.solve(s, nu)) / nu.size)
        if keep.any():
            sub = s[np.ix_(keep, keep)]
            stats.without_consistency.append(
                float(nu[keep] @ np.linalg.solve(sub, nu[keep])) / int(keep.sum())
            )

    return stats, record


def table(label: str, stats: GroupStats, added_sigma: dict[str, FloatArray], skip: int) -> str:
    """The per-group table of a finished run from step ``skip`` on; ``added_sigma``: the
    result's ``noise_added_sigma`` (group -> (steps,), the σ the matching added)."""
    nis = np.array(stats.group_nis)[skip:]
    steps = nis.shape[0]
    nu2 = np.array(stats.nu2)[skip:]
    s_diag = np.array(stats.s_diag)[skip:]
    r_nom = np.array(stats.r_nominal)[skip:]
    lines = [
        f"{label}: {steps} steps after the first {skip}; mean NIS/dof "
        f"{np.mean(stats.total[skip:]):.3f} over all {stats.row_group.size} rows, "
        f"{np.mean(stats.without_consistency[skip:]):.3f} over the "
        f"{int((~stats.consistency_rows).sum())} rows but the u consistency ones",
        f"  {'group':<32}{'rows':>5}{'NIS/dof':>9}{'rms nu':>11}{'sqrt HPH':>11}"
        f"{'sqrt R nom':>12}{'sqrt R add':>12}",
    ]
    for g, name in enumerate(stats.names):
        rows = np.flatnonzero(stats.row_group == g)
        added = np.asarray(added_sigma.get(name, np.zeros(skip + steps)))[skip:] ** 2
        hph = np.maximum(s_diag[:, rows] - r_nom[:, rows] - added[:, None], 0.0)
        lines.append(
            f"  {name:<32}{rows.size:>5}{np.nanmean(nis[:, g]):>9.3f}"
            f"{np.sqrt(nu2[:, rows].mean()):>11.3e}{np.sqrt(hph.mean()):>11.3e}"
            f"{np.sqrt(r_nom[:, rows].mean()):>12.3e}{np.sqrt(added.mean()):>12.3e}"
        )
    return "\n".join(lines)


def _run(
    label: str,
    mechanism: Mechanism,
    units: dict[str, UnitInput],
    t_ns: IntArray,
    settings: FilterSettings,
    skip_s: float,
) -> tuple[str, EstimateResult]:
    from imucal.estimation.model import build_model

    # the observation structure the run will use: its groups and rows
    stats, record = observe(build_model(mechanism, units, t_ns, settings).observations)
    result = run_filter_reference(mechanism, units, t_ns, settings, update_observer=record)
    skip = int(np.searchsorted(t_ns - t_ns[0], round(skip_s * 1e9)))
    return table(label, stats, result.noise_added_sigma, skip), result


def simulated(minutes: float, seed: int, skip_s: float, extra: dict[str, Any]) -> str:
    """The table for the simulated pendulum (scripts/paper_table.py's, KF1 defaults and
    the ``extra`` filter keys), with the joint angles' RMS error against the truth."""
    from imucal.simulate.pendulum import PendulumConfig, simulate_pendulum
    from imucal.simulate.pendulum_inputs import filter_inputs

    run = simulate_pendulum(PendulumConfig(duration_s=60.0 * minutes, seed=seed))
    case = filter_inputs(run)
    label = f"simulated pendulum, {minutes:g} min, seed {seed}"
    settings = filter_settings(extra, {})
    text, result = _run(label, case.mechanism, case.units, case.t_ns, settings, skip_s)
    errors = []
    for joint, truth in run.truth.joint_angles_rad.items():
        err = np.degrees(result.joint_angles_rad[joint] - truth)
        errors.append(f"{joint} {float(np.sqrt(np.mean(err**2))):.3f}")
    return text + "\n  joint angle RMS against the truth (deg): " + ", ".join(errors)


def real(folder: Path, skip_s: float, extra: dict[str, Any]) -> str:
    """The table for one real trial folder with the default command's settings (and the
    ``extra`` filter keys)."""
    mechanism = load_mechanism(folder / "mechanism.yaml")
    inputs = load_inputs(mechanism)
    settings = filter_settings({**mechanism.filter, **extra}, {}, path=mechanism.source)
    return _run(folder.name, mechanism, inputs.units, inputs.t_ns, settings, skip_s)[0]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("trials", nargs="*", type=Path)
    parser.add_argument("--minutes", type=float, default=2.0)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--skip-s", type=float, default=1.0, help="leave out the first seconds (the start)"
    )
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="a filter: key for every run (e.g. sigma_joint_position_m=1e-5); repeatable",
    )
    args = parser.parse_args(argv)
    trials = args.trials or default_trials()
    for folder in trials:
        if not (folder / "mechanism.yaml").is_file():
            parser.error(f"{folder}: not a trial folder (no mechanism.yaml in it)")
    extra = settings_section(args.set)
    if extra:
        print(f"filter settings changed: {extra}")
    print(simulated(args.minutes, args.seed, args.skip_s, extra), flush=True)
    for folder in trials:
        print(file=sys.stdout)
        print(real(folder, args.skip_s, extra), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
