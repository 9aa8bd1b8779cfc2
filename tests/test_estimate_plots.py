"""Figures of imucal estimate: every figure renders for KF1/KF2 results and comparisons."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from imucal.errors import OutputExistsError
from imucal.estimation.reference import compare_to_reference, vector_errors
from imucal.estimation.run import EstimateResult
from imucal.kinematics.mechanism import parse_mechanism
from imucal.plots import estimate as figures
from imucal.simulate.pendulum import PendulumConfig, simulate_pendulum


def test_every_figure_renders(tmp_path: Path) -> None:
    sim = simulate_pendulum(PendulumConfig(duration_s=5.0, rest_s=1.0, seed=1))
    mech = parse_mechanism(sim.mechanism)
    truth = sim.truth
    k = truth.t_ns.size
    kf1 = EstimateResult(
        t_ns=truth.t_ns,
        positions_m=truth.positions_m,
        velocities_m_s=truth.velocities_m_s,
        orientations=truth.orientations,
        joint_angles_rad=truth.joint_angles_rad,
        vectors_m={
            j: {u: np.tile(v, (k, 1)) for u, v in us.items()} for j, us in truth.vectors_m.items()
        },
        vector_sigma_m={j: {u: np.full(3, 1e-3) for u in us} for j, us in truth.vectors_m.items()},
        accel_bias_m_s2={u: np.full((k, 3), 0.01) for u in mech.units()},
        gyro_bias_rad_s={b: np.full((k, 3), 1e-4) for b in mech.bodies},
        nis=np.ones(k),
        nis_dof=np.ones(k, dtype=np.int64),
        unobservable=[],
        runtime_s=1.0,
    )
    # KF2: vectors held, given as (3,) each
    kf2 = EstimateResult(
        **{**vars(kf1), "vectors_m": {j: dict(joint.vectors_m) for j, joint in mech.joints.items()}}
    )
    results = {"KF1": kf1, "KF2": kf2}
    comparisons = {
        label: compare_to_reference(mech, r, sim.reference, vectors_m=truth.vectors_m)
        for label, r in results.items()
    }
    errors = {
        label: vector_errors(mech, r.vectors_m, truth.vectors_m) for label, r in results.items()
    }
    made = {
        "angles": figures.joint_angles_figure(results, comparisons),
        "angles_noref": figures.joint_angles_figure(results, {}),
        "pos": figures.position_error_figure(comparisons, mech.units()),
        "vel": figures.velocity_error_figure(comparisons, mech.units()),
        "att": figures.angle_error_figure(comparisons),
        "u": figures.vector_error_figure(errors, {k_: r.t_ns for k_, r in results.items()}),
        "u_est1": figures.vector_estimates_figure(kf1),
        "u_est2": figures.vector_estimates_figure(kf2),
        "bias": figures.bias_figure(results),
    }
    for name, fig in made.items():
        assert fig.axes, name
        figures.save_figure(fig, tmp_path / f"{name}.png")
        assert (tmp_path / f"{name}.png").read_bytes()[:4] == b"\x89PNG"
    # the Fig. 10 panel shows the signed error about the joint axis: zero for the truth
    line = made["att"].axes[0].get_lines()[0]
    assert np.max(np.abs(line.get_ydata())) < 0.1  # deg, encoder quantisation
    with pytest.raises(OutputExistsError):
        figures.save_figure(made["bias"], tmp_path / "bias.png")
