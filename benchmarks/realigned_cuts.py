"""Other trials of the development rigs, emulated: a real trial cut to start later, with
its unit frames aligned again at the new start.

The judging trials are other recordings of the same rigs, converted as ``shared/real/``'s
were (its README): each unit's data rotated by a constant so that its frame equals the
reference frame n *at the recording's first sample*, the joint axes given in n at that
pose, the file's u the model's plus N(0, 25 mm). A trial merely cut later keeps the
alignment of the original first sample, which no converted recording has (``imucal
estimate`` rightly refuses a still start 68.9° from it). This module cuts a trial at
``cut_s`` and aligns it again there, from the trial's reference angles (encoders or
marker inverse kinematics) and its mechanism file's axes, through the project's forward
kinematics (:func:`imucal.kinematics.forward.forward_kinematics`, a product of
exponentials): body b's rotation since the first sample is

    R_b(t) = R_parent(t) · exp([a_j]× (q_j(t) − q_j(t₀)))

for the joint j whose child is b, with a_j its axis in n at the first sample (so
R_b = exp([a_1]× Δq_1) ··· exp([a_j]× Δq_j) down the tree). At the cut t_c, with
C_b = R_b(t_c), each unit's rates and specific forces become C_b ω and C_b f, its u
become C_b u (the file's and the model's), each axis becomes R_parent(t_c) a_j, and
gravity in n is unchanged. The reference is kept from the cut on (its zero is arbitrary
and removed in the comparison). :func:`rate_agreement` checks the construction: the
rates of R_b(t) against the gyros turned into n.

Only the reference and the file's axes (which were fitted to the data, within about a
degree) go into the alignment, not any estimate of imucal's.

Usage::

    python benchmarks/realigned_cuts.py TRIAL_DIR CUT_S OUT_DIR
"""

from __future__ import annotations

import argparse
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from imucal.io.readers import read_log
from imucal.io.reference import joint_angles, read_reference, write_reference
from imucal.kinematics.forward import forward_kinematics
from imucal.kinematics.mechanism import Mechanism, load_mechanism
from imucal.kinematics.rotations import quat_to_matrix

#: Columns of the converted trials' IMU logs (EuRoC style), as written back.
LOG_HEADER = (
    "#timestamp [ns],w_RS_S_x [rad s^-1],w_RS_S_y [rad s^-1],w_RS_S_z [rad s^-1],"
    "a_RS_S_x [m s^-2],a_RS_S_y [m s^-2],a_RS_S_z [m s^-2]"
)


@dataclass(frozen=True)
class RealignedTrial:
    """A trial cut and aligned again (:func:`realigned_cut`).

    Attributes
    ----------
    folder
        The new trial folder (``mechanism.yaml``, ``model_vectors.yaml``, ``run/``).
    cut_s
        The cut, s after the original first IMU sample.
    body_rotation
        Per body, shape (3, 3), C_b = R_b(t_c): the body's rotation from the original
        first sample to the cut, in n.
    samples
        IMU samples kept per unit.
    """

    folder: Path
    cut_s: float
    body_rotation: dict[str, np.ndarray]
    samples: dict[str, int]


def body_rotations(
    mechanism: Mechanism, t_ns: np.ndarray, delta_rad: dict[str, np.ndarray]
) -> dict[str, np.ndarray]:
    """R_b for every body from the joint angle changes, by the project's forward
    kinematics (:func:`imucal.kinematics.forward.forward_kinematics`: R_child = R_parent ·
    exp([a_j]× Δq_j), the axis in the parent's frame, which for frames aligned at the first
    sample is a_j in n there).

    Parameters
    ----------
    mechanism
        Revolute joints with axes in n at the first sample, unit frames aligned there (no
        ``initial_orientation``).
    t_ns
        Shape (T,), int64 ns, the times of ``delta_rad``.
    delta_rad
        Per joint, shape (T,), q_j(t) − q_j(t₀), rad.

    Returns
    -------
    Per body, shape (T, 3, 3), the rotation since the first sample, in n.
    """
    turned = [b for b, body in mechanism.bodies.items() if body.initial_orientation is not None]
    if turned:
        raise ValueError(f"bodies {turned}: unit frames aligned at the first sample only")
    kinematics = forward_kinematics(mechanism, joint_angles(np.asarray(t_ns), delta_rad))
    return {b: quat_to_matrix(q) for b, q in kinematics.orientations.items()}


def _reference_deltas(mechanism: Mechanism, t_ns: np.ndarray, t0_ns: int) -> dict[str, np.ndarray]:
    """q_j(t) − q_j(t₀) at ``t_ns`` (linear interpolation of the reference), rad."""
    if mechanism.reference is None:
        raise ValueError("the trial has no reference")
    ref = read_reference(mechanism.reference)
    rt = (ref.t_ns - t0_ns).astype(np.float64)
    at = (np.asarray(t_ns) - t0_ns).astype(np.float64)
    out: dict[str, np.ndarray] = {}
    for name in mechanism.joints:
        q = ref.angles_rad[name]
        out[name] = np.interp(at, rt, q) - float(np.interp(0.0, rt, q))
    return out


def rate_agreement(mechanism: Mechanism) -> dict[str, float]:
    """RMS, rad/s, per body, of the rate of R_b(t) (from the reference through
    :func:`body_rotations`) against the body's first unit's gyro turned into n,
    ω_n = R_b ω: small (the gyro noise and the reference's own error) only when the
    reference's sign convention and the axes agree with the data."""
    out: dict[str, float] = {}
    logs = {unit: read_log(path) for unit, path in mechanism.logs.items()}
    t0 = min(int(log.t_ns[0]) for log in logs.values())
    for body_name, body in mechanism.bodies.items():
        log = logs[body.units[0]]
        t = np.asarray(log.t_ns)
        rot = body_rotations(mechanism, t, _reference_deltas(mechanism, t, t0))[body_name]
        dt = np.diff(t).astype(np.float64) * 1e-9
        # the rate in n from consecutive rotations: [ω_n]× ≈ log(R_{k+1} R_kᵀ) / Δt
        step = rot[1:] @ np.transpose(rot[:-1], (0, 2, 1))
        skew = 0.5 * (step - np.transpose(step, (0, 2, 1)))
        omega_ref = np.stack([skew[:, 2, 1], skew[:, 0, 2], skew[:, 1, 0]], axis=1) / dt[:, None]
        gyro = np.asarray(log.gyro)
        mid = 0.5 * (gyro[1:] + gyro[:-1])
        omega_gyro = np.einsum("kij,kj->ki", 0.5 * (rot[1:] + rot[:-1]), mid)
        out[body_name] = float(np.sqrt(np.mean(np.sum((omega_ref - omega_gyro) ** 2, axis=1))))
    return out


def realigned_cut(folder: Path, cut_s: float, out_dir: Path) -> RealignedTrial:
    """Cut a trial folder ``cut_s`` after its first IMU sample and align it again there.

    Parameters
    ----------
    folder
        A converted trial (``mechanism.yaml`` with aligned unit frames and revolute
        joints, ``model_vectors.yaml``, logs and a reference).
    cut_s
        The new start, s after the first IMU sample (> 0).
    out_dir
        The new trial folder (created; its ``run/`` holds the cut logs and reference).

    Returns
    -------
    The new folder and what was done (:class:`RealignedTrial`).
    """
    mechanism = load_mechanism(folder / "mechanism.yaml")
    logs = {unit: read_log(path) for unit, path in mechanism.logs.items()}
    t0 = min(int(log.t_ns[0]) for log in logs.values())
    t_cut = t0 + round(cut_s * 1e9)
    t_end = min(int(log.t_ns[-1]) for log in logs.values())
    if cut_s <= 0 or t_cut + round(1e9) > t_end:
        raise ValueError(
            f"{folder.name}: a cut at {cut_s:g} s leaves less than 1 s of the "
            f"{(t_end - t0) / 1e9:.1f}-s trial"
        )
    at_cut = np.array([t_cut], dtype=np.int64)
    deltas = _reference_deltas(mechanism, at_cut, t0)
    rotation = {b: r[0] for b, r in body_rotations(mechanism, at_cut, deltas).items()}
    body_of = {unit: name for name, body in mechanism.bodies.items() for unit in body.units}
    run_dir = out_dir / "run"
    run_dir.mkdir(parents=True, exist_ok=True)
    raw: dict[str, Any] = yaml.safe_load((folder / "mechanism.yaml").read_text())
    samples: dict[str, int] = {}
    for unit, log in logs.items():
        keep = np.asarray(log.t_ns) >= t_cut
        turn = rotation[body_of[unit]]
        gyro = np.asarray(log.gyro)[keep] @ turn.T
        accel = np.asarray(log.accel)[keep] @ turn.T
        t = np.asarray(log.t_ns)[keep]
        samples[unit] = int(t.size)
        lines = [LOG_HEADER]
        lines += [
            f"{int(tk)},{g[0]:.9g},{g[1]:.9g},{g[2]:.9g},{a[0]:.9g},{a[1]:.9g},{a[2]:.9g}"
            for tk, g, a in zip(t, gyro, accel, strict=True)
        ]
        name = f"{unit}.csv"
        (run_dir / name).write_text("\n".join(lines) + "\n")
        raw["logs"][unit] = f"run/{name}"
    assert mechanism.reference is not None
    ref = read_reference(mechanism.reference)
    after = ref.t_ns >= t_cut
    write_reference(
        run_dir / "reference.csv",
        joint_angles(ref.t_ns[after], {j: q[after] for j, q in ref.angles_rad.items()}),
    )
    raw["reference"] = "run/reference.csv"
    model = yaml.safe_load((folder / "model_vectors.yaml").read_text())
    for name, joint in mechanism.joints.items():
        parent_turn = rotation.get(joint.parent, np.eye(3))
        assert joint.axis is not None
        raw["joints"][name]["axis"] = (parent_turn @ np.asarray(joint.axis)).tolist()
        for unit, vector in joint.vectors_m.items():
            turn = rotation[body_of[unit]]
            raw["joints"][name]["vectors"][unit] = (turn @ np.asarray(vector)).tolist()
            model["vectors"][name][unit] = (
                turn @ np.asarray(model["vectors"][name][unit])
            ).tolist()
    (out_dir / "mechanism.yaml").write_text(
        f"# {folder.name} cut at {cut_s:g} s and its unit frames aligned again there "
        "(benchmarks/realigned_cuts.py)\n" + yaml.safe_dump(raw, sort_keys=False)
    )
    (out_dir / "model_vectors.yaml").write_text(yaml.safe_dump(model, sort_keys=False))
    return RealignedTrial(out_dir, cut_s, rotation, samples)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("trial", type=Path)
    parser.add_argument("cut_s", type=float)
    parser.add_argument("out_dir", type=Path)
    args = parser.parse_args(argv)
    for name in ("mechanism.yaml", "model_vectors.yaml"):
        if not (args.trial / name).is_file():
            parser.error(f"{args.trial}: not a trial folder (no {name} in it)")
    try:
        made = realigned_cut(args.trial, args.cut_s, args.out_dir)
    except ValueError as exc:
        parser.error(str(exc))
    agreement = rate_agreement(load_mechanism(args.trial / "mechanism.yaml"))
    print(
        "rate of R_b(t) against the gyros in n, RMS rad/s: "
        + ", ".join(f"{b} {v:.4f}" for b, v in agreement.items())
    )
    turned = {
        b: math.degrees(math.acos(max(-1.0, min(1.0, (np.trace(r) - 1) / 2))))
        for b, r in made.body_rotation.items()
    }
    print(f"{made.folder}: " + ", ".join(f"{b} turned {v:.1f} deg" for b, v in turned.items()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
