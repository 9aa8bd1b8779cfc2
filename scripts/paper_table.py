"""Reproduce the paper's pendulum results in simulation: KF1 and KF2 against the truth.

Simulates the 2-DoF pendulum (6 minutes at 100 Hz, 2.5 cm initial errors of every u
component, seeded), runs KF1 (u in the state, adaptive Q_u) and KF2 (u held) and
prints a Markdown table beside the paper's figures (Žumer et al. 2014, §4.3: sum of
u errors 0.1704 m -> 0.0274 m, position errors under 2 %).

Usage::

    python scripts/paper_table.py [--seed 0] [--minutes 6] [-o docs/paper_table.md] [--force]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from imucal.estimation.run import (
    EstimateResult,
    FilterSettings,
    run_filter,
)
from imucal.io.atomic import atomic_open
from imucal.simulate.pendulum import PendulumConfig, PendulumRun, simulate_pendulum
from imucal.simulate.pendulum_inputs import filter_inputs

ROD_M = 0.8
CONVERGED_AFTER_S = 30.0  # of motion, for the position and velocity errors


def _u_errors(result: EstimateResult, run: PendulumRun, k: int) -> tuple[float, float]:
    """(in-plane, along-axis) sums of absolute u component errors at step k, m."""
    inplane = along = 0.0
    for joint, per_unit in result.vectors_m.items():
        for unit, traj in per_unit.items():
            err = np.abs(traj[k] - run.truth.vectors_m[joint][unit])
            inplane += float(err[:2].sum())
            along += float(err[2])
    return inplane, along


def _initial_u_errors(run: PendulumRun) -> tuple[float, float]:
    inplane = along = 0.0
    for joint, spec in run.mechanism["joints"].items():
        for unit, value in spec["vectors"].items():
            err = np.abs(np.asarray(value) - run.truth.vectors_m[joint][unit])
            inplane += float(err[:2].sum())
            along += float(err[2])
    return inplane, along


def table(seed: int, minutes: float) -> str:
    run = simulate_pendulum(PendulumConfig(duration_s=60.0 * minutes, seed=seed))
    case = filter_inputs(run)
    mech, inputs, t_ns = case.mechanism, case.units, case.t_ns
    print("running KF1 ...", file=sys.stderr)
    kf1 = run_filter(mech, inputs, t_ns, FilterSettings())
    print("running KF2 ...", file=sys.stderr)
    kf2 = run_filter(mech, inputs, t_ns, FilterSettings(estimate_vectors=False))
    truth = run.truth
    start = int(np.argmax(np.abs(truth.rates_rad_s["rod1"]) > 0.02))
    conv = min(start + int(CONVERGED_AFTER_S * run.config.rate_hz), t_ns.size - 1)
    init_in, init_along = _initial_u_errors(run)
    lines = [
        f"Simulated pendulum, seed {seed}, {minutes:g} min at {run.config.rate_hz:g} Hz "
        f"({t_ns.size} steps), motion from step {start}; errors after "
        f"{CONVERGED_AFTER_S:g} s of motion unless stated.",
        "",
        "| quantity | KF1 (u estimated) | KF2 (u held) | paper (KF1, experiment) |",
        "|---|---|---|---|",
        f"| Σ\\|Δu\\| in-plane, initial (m) | {init_in:.4f} | {init_in:.4f} | 0.1704 (all) |",
    ]
    for label, offset in (("100 steps of motion", 100), ("500 steps", 500), ("1000 steps", 1000)):
        k = min(start + offset, t_ns.size - 1)
        lines.append(
            f"| Σ\\|Δu\\| in-plane after {label} (m) | {_u_errors(kf1, run, k)[0]:.4f} | "
            f"{_u_errors(kf2, run, k)[0]:.4f} | 0.0274 after ~100 |"
            if offset == 100
            else f"| Σ\\|Δu\\| in-plane after {label} (m) | {_u_errors(kf1, run, k)[0]:.4f} | "
            f"{_u_errors(kf2, run, k)[0]:.4f} | |"
        )
    f1, f2 = _u_errors(kf1, run, -1), _u_errors(kf2, run, -1)
    lines += [
        f"| Σ\\|Δu\\| in-plane, final (m) | {f1[0]:.4f} | {f2[0]:.4f} | 0.0274 (all) |",
        f"| Σ\\|Δu\\| along the axes, final (m, held: unobservable) | {f1[1]:.4f} | "
        f"{f2[1]:.4f} (initial {init_along:.4f}) | ≈0.07 (z, 6 × ~1 cm) |",
    ]
    for joint in ("base", "elbow"):
        cells = []
        for res in (kf1, kf2):
            err = np.degrees(res.joint_angles_rad[joint] - truth.joint_angles_rad[joint])
            cells.append(f"{np.sqrt(np.mean(err**2)):.3f} / {np.abs(err).max():.3f}")
        lines.append(f"| joint {joint} angle RMS / max (°) | {cells[0]} | {cells[1]} | |")
    for unit in ("imu0", "imu1", "imu2", "imu3"):
        cells = []
        for res in (kf1, kf2):
            e = res.positions_m[unit][conv:] - truth.positions_m[unit][conv:]
            inplane = np.linalg.norm(e[:, :2], axis=1)
            cells.append(
                f"{1e3 * np.sqrt(np.mean(inplane**2)):.2f} / {1e3 * inplane.max():.2f} mm "
                f"({100 * inplane.max() / ROD_M:.2f} %); "
                f"along axis {1e3 * np.mean(e[:, 2]):+.1f} mm"
            )
        lines.append(f"| {unit} position in-plane RMS / max | {cells[0]} | {cells[1]} | < 2 % |")
    for unit in ("imu0", "imu3"):
        cells = []
        for res in (kf1, kf2):
            e = res.velocities_m_s[unit][conv:] - truth.velocities_m_s[unit][conv:]
            cells.append(f"{1e3 * np.sqrt(np.mean(np.sum(e**2, axis=1))):.2f} mm/s")
        lines.append(f"| {unit} velocity RMS | {cells[0]} | {cells[1]} | < 2 % |")
    cells = []
    for res in (kf1, kf2):
        dof = int(res.nis_dof[0])
        cells.append(
            f"{np.mean(res.nis) / dof:.3f} ({dof} rows); {res.runtime_s:.1f} s; "
            f"{t_ns.size / res.runtime_s:.0f} steps/s"
        )
    lines.append(f"| mean NIS / dof; filter time; speed | {cells[0]} | {cells[1]} | |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--minutes", type=float, default=6.0)
    parser.add_argument("-o", "--output", type=Path, default=None, help="also write here")
    parser.add_argument("--force", action="store_true", help="overwrite --output")
    args = parser.parse_args(argv)
    text = table(args.seed, args.minutes)
    sys.stdout.write(text)
    if args.output is not None:
        with atomic_open(args.output, force=args.force) as handle:
            handle.write(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
