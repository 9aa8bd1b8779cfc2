"""The constraint update every K-th sample (``FilterSettings.constraint_update_every``).

Two things are checked apart. The product form of the covariance between updates
(:mod:`imucal.estimation.kernel_decimated`) is exact: one flush after K accumulated
predictions equals K predictions ``P ← F P Fᵀ + Q``, and the compiled loop with K > 1
matches the numpy reference loop run with the same K step by step. The lower update rate
is the approximation: on simulated chains (known joint angles) its angles stay within the
stated tolerance of the exact filter's errors, and skipping the updates altogether does
not.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from test_estimation_filter_chain import chain_case_function
from test_estimation_filter_jacobians import random_state, tree_mechanism
from test_estimation_kernel import (
    RTOL_TREE,
    assert_cov_close,
    assert_results_close,
    moving_tree_inputs,
    observed_run,
    tree_model,
)

from commands.main import cli
from imucal.errors import EstimationError, SchemaError
from imucal.estimation import kernel, kernel_decimated, kernel_predict
from imucal.estimation.ekf import single_threaded_blas
from imucal.estimation.inputs import filter_settings
from imucal.estimation.run import (
    EstimateResult,
    FilterSettings,
    build_model,
    run_filter,
    run_filter_reference,
)
from imucal.kinematics.mechanism import parse_mechanism
from imucal.simulate.pendulum import PendulumConfig, simulate_pendulum, write_pendulum

#: The tolerance of "accuracy unchanged" (docs/estimate.md): the worst joint's RMS angle
#: error against the truth at most this factor of the exact filter's, plus a floor, deg.
ANGLE_FACTOR = 1.10
ANGLE_FLOOR_DEG = 0.005


@pytest.mark.parametrize("misaligned", [True, False], ids=["misaligned", "aligned"])
def test_product_form_equals_the_sequential_predictions(misaligned: bool) -> None:
    """Φ P Φᵀ + Q̄ after K accumulated predictions against K calls of the exact
    prediction, from a random state and P of the three-body tree (revolute, spherical
    and fixed joints, an accelerometer-only unit, misaligned units or the fast paths)."""
    model = tree_model(misaligned)
    km = kernel.pack_model(model.process, model.noise, model.observations)
    plan = kernel_decimated.decimation_plan(km)
    rng = np.random.default_rng(3)
    state = random_state(model, 3)
    n = model.layout.size
    a = rng.standard_normal((n, n))
    p0 = model.initial_covariance + 1e-4 * (a @ a.T) / n
    nu, nb = km.nu, km.nb
    steps = 6
    accel = rng.standard_normal((steps, nu, 3)) + np.array([0.0, 0.0, 9.8])
    gyro = 2.0 * rng.standard_normal((steps, nb, 3))

    def arrays() -> list[np.ndarray]:
        return [
            np.array(x, dtype=np.float64, order="C", copy=True)
            for x in (state.r, state.v, state.ba, state.att, state.bg)
        ]

    with single_threaded_blas():
        seq = arrays()
        p_seq = p0.copy()
        work = kernel_predict.predict_work(km)
        for k in range(steps):
            kernel_predict.predict_into(km, *seq, p_seq, accel[k], gyro[k], 0.01, work)
        prod = arrays()
        p_prod = p0.copy()
        a_val = np.zeros(plan.a_row.size)
        a_new = np.empty_like(a_val)
        qc = np.zeros((km.core, plan.blocks.shape[1]))
        qm = np.empty_like(qc)
        qbuf = np.zeros(n * n)
        c_unit, phi_a, phi_g = np.empty((nu, 3, 3)), np.empty((nu, 3)), np.empty((nb, 3))
        for k in range(steps):
            kernel_predict.predict_state_into(
                km, *prod, accel[k], gyro[k], 0.01, work.e_val, c_unit, phi_a, phi_g
            )
            kernel_predict._add_process_noise(
                km.isotropic_accel,
                km.accel_white_var,
                km.accel_gm_var,
                km.accel_rw_var,
                km.gyro_alignment,
                km.gyro_white_var,
                km.gyro_gm_var,
                km.gyro_rw_var,
                km.noise_all,
                c_unit,
                phi_a,
                phi_g,
                0.01,
                qbuf.reshape((n, n)),
            )
            kernel_decimated._accumulate(
                plan, km.e_row, km.e_col, work.e_val, a_val, a_new, qc, qm, qbuf
            )
        assert np.all(qbuf == 0.0)
        kernel_decimated._flush(plan, 3 * nu, a_val, qc, p_prod, work.ep, work.mt, work.me_t)
    # the nominal state: the same code, bit for bit
    for got, want in zip(prod, seq, strict=True):
        np.testing.assert_array_equal(got, want)
    assert_cov_close(p_prod, p_seq, "P after the product form", 1e-12)
    # the predictions moved P (in units of σ_i σ_j)
    sd = np.sqrt(np.diag(p0))
    assert float(np.max(np.abs(p_seq - p0) / np.outer(sd, sd))) > 0.01
    # flushed: Φ = I and Q̄ = 0 again
    assert not np.any(a_val) and not np.any(qc)


@pytest.mark.parametrize("misaligned", [True, False], ids=["misaligned", "aligned"])
def test_decimated_loop_matches_the_reference_on_the_tree(misaligned: bool) -> None:
    """K = 3 on the three-body tree: the compiled loop (with the covariance observer:
    P at every step; without: the product form over whole stretches) against the numpy
    reference loop with the same K."""
    mech = parse_mechanism(tree_mechanism(), base_dir=Path("/nonexistent"))
    inputs, t_ns = moving_tree_inputs(mech, misaligned)
    settings = FilterSettings(constraint_update_every=3)
    compiled, p_compiled = observed_run(run_filter, mech, inputs, t_ns, settings)
    reference, p_reference = observed_run(run_filter_reference, mech, inputs, t_ns, settings)
    assert_results_close(compiled, reference, RTOL_TREE)
    for k in range(0, t_ns.size, 11):
        assert_cov_close(p_compiled[k], p_reference[k], f"P at step {k}", RTOL_TREE)
    plain = run_filter(mech, inputs, t_ns, settings)
    assert_results_close(plain, reference, RTOL_TREE)
    # NIS at the updates only, none between them
    updated = np.arange(t_ns.size) % 3 == 0
    assert np.all(np.isfinite(plain.nis[updated])) and np.all(np.isnan(plain.nis[~updated]))
    rows = build_model(mech, inputs, t_ns, settings).observations.rows
    assert np.all(plain.nis_dof[updated] == rows) and np.all(plain.nis_dof[~updated] == 0)


def test_decimated_loop_matches_the_reference_on_a_chain() -> None:
    """A four-body chain, K = 4, 6 s (4 s of motion), no observer: the product form
    across each whole stretch between updates and across the calls of the loop."""
    mech, inputs, t_ns, _ = chain_case_function()(4, 6.0, seed=2)
    settings = FilterSettings(constraint_update_every=4)
    compiled = run_filter(mech, inputs, t_ns, settings)
    reference = run_filter_reference(mech, inputs, t_ns, settings)
    assert_results_close(compiled, reference, RTOL_TREE)
    assert np.ptp(reference.joint_angles_rad["j3"]) > 0.3


def worst_rms_deg(result: EstimateResult, angles: dict[str, np.ndarray], late: int) -> float:
    return max(
        float(np.degrees(np.sqrt(np.mean((result.joint_angles_rad[j] - a)[late:] ** 2))))
        for j, a in angles.items()
    )


def test_k1_is_the_exact_filter_bit_for_bit() -> None:
    mech, inputs, t_ns, _ = chain_case_function()(4, 4.0, seed=5)
    exact = run_filter(mech, inputs, t_ns, FilterSettings())
    one = run_filter(mech, inputs, t_ns, FilterSettings(constraint_update_every=1))
    for unit in exact.positions_m:
        np.testing.assert_array_equal(one.positions_m[unit], exact.positions_m[unit])
    for joint in exact.joint_angles_rad:
        np.testing.assert_array_equal(one.joint_angles_rad[joint], exact.joint_angles_rad[joint])
    np.testing.assert_array_equal(one.nis, exact.nis)
    np.testing.assert_array_equal(one.nis_dof, exact.nis_dof)
    model = build_model(mech, inputs, t_ns, FilterSettings())
    n, m = model.layout.size, model.observations.rows
    assert kernel.steps_function(n, m, 1) is kernel.steps_function(n, m)
    assert kernel.steps_function(n, m, 2) is kernel_decimated.run_steps_decimated


def worst_vector_error_m(result: EstimateResult) -> float:
    """The largest final in-plane error of the chain's u against their truth (0.15 /
    0.65 m up from a body's joint, 0.65 / 0.15 m down from the next one), m."""
    worst = 0.0
    for joint, per_unit in result.vectors_m.items():
        index = int(joint[1:])
        for unit, traj in per_unit.items():
            d = (0.15, 0.65)[int(unit[3])]
            true = (
                np.array([0.0, d, 0.0]) if int(unit[1]) == index else np.array([0.0, d - 0.8, 0.0])
            )
            worst = max(worst, float(np.max(np.abs(traj[-1, :2] - true[:2]))))
    return worst


@pytest.mark.parametrize("bodies", [2, 8])
def test_update_every_fourth_sample_keeps_the_accuracy(bodies: int) -> None:
    """K = 4 on a simulated chain (12 s, 10 s of motion; angle errors after 5 s): the
    worst joint's RMS angle error within ANGLE_FACTOR of the exact filter's
    (+ ANGLE_FLOOR_DEG), the u as close to their truth (+ 0.5 mm), the share of updates
    above the NIS's 99 % bound no more than 2 points above the exact filter's; without
    updates after the first sample the u stay at their 1 cm errors (the test can fail)."""
    from imucal.io.states import nis_statistics

    mech, inputs, t_ns, angles = chain_case_function()(bodies, 12.0, seed=7)
    late = 500
    exact = run_filter(mech, inputs, t_ns, FilterSettings())
    every4 = run_filter(mech, inputs, t_ns, FilterSettings(constraint_update_every=4))
    worst_exact = worst_rms_deg(exact, angles, late)
    worst4 = worst_rms_deg(every4, angles, late)
    assert worst4 <= ANGLE_FACTOR * worst_exact + ANGLE_FLOOR_DEG, (worst4, worst_exact)
    assert worst4 < 0.3
    u_exact, u4 = worst_vector_error_m(exact), worst_vector_error_m(every4)
    assert u4 <= ANGLE_FACTOR * u_exact + 5e-4, (u4, u_exact)
    tail_exact = nis_statistics(exact.nis, exact.nis_dof)["fraction_above_99"]
    stats4 = nis_statistics(every4.nis, every4.nis_dof)
    assert stats4["steps"] == -(-t_ns.size // 4)
    assert stats4["fraction_above_99"] <= tail_exact + 0.02, (stats4, tail_exact)
    # the steps between updates are the prediction's: not the exact filter's states
    diff = max(
        float(np.max(np.abs(every4.joint_angles_rad[j] - exact.joint_angles_rad[j])))
        for j in angles
    )
    assert diff > 1e-6
    never = run_filter(mech, inputs, t_ns, FilterSettings(constraint_update_every=10**4))
    assert worst_vector_error_m(never) > 3.0 * u_exact + 2e-3


@pytest.mark.parametrize("value", [0, -1, 2.5, "two", True, 1001])
def test_filter_section_refuses_a_bad_update_rate(value: Any) -> None:
    with pytest.raises(SchemaError, match=r"filter\.constraint_update_every"):
        filter_settings({"constraint_update_every": value})
    assert filter_settings({"constraint_update_every": 3}).constraint_update_every == 3
    assert filter_settings({"constraint_update_every": 2.0}).constraint_update_every == 2


def test_library_refuses_a_bad_update_rate() -> None:
    mech, inputs, t_ns, _ = chain_case_function()(2, 3.0, seed=1)
    with pytest.raises(EstimationError, match="constraint_update_every must be a whole number"):
        run_filter(mech, inputs, t_ns, FilterSettings(constraint_update_every=0))


@pytest.fixture(scope="module")
def pendulum_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("sim")
    write_pendulum(simulate_pendulum(PendulumConfig(duration_s=8.0, rest_s=2.0, seed=11)), folder)
    return folder


def test_command_option_and_summary(cli_runner: Any, pendulum_dir: Path, tmp_path: Path) -> None:
    mech = pendulum_dir / "mechanism.yaml"
    out = tmp_path / "o"
    res = cli_runner.invoke(
        cli, ["estimate", str(mech), "-o", str(out), "--constraint-update-every", "3"]
    )
    assert res.exit_code == 0, res.stderr
    summary = yaml.safe_load((out / "summary.yaml").read_text())
    assert summary["settings"]["constraint_update_every"] == 3
    steps = summary["run"]["steps"]
    assert summary["nis"]["steps"] == -(-steps // 3)  # the updates only
    # the exact filter says so too
    res = cli_runner.invoke(cli, ["estimate", str(mech), "-o", str(tmp_path / "exact")])
    assert res.exit_code == 0, res.stderr
    exact = yaml.safe_load((tmp_path / "exact" / "summary.yaml").read_text())
    assert exact["settings"]["constraint_update_every"] == 1
    assert exact["nis"]["steps"] == exact["run"]["steps"] == steps


def test_command_refuses_a_bad_update_rate(
    cli_runner: Any, pendulum_dir: Path, tmp_path: Path
) -> None:
    mech = pendulum_dir / "mechanism.yaml"
    bad = cli_runner.invoke(
        cli, ["estimate", str(mech), "-o", str(tmp_path / "a"), "--constraint-update-every", "0"]
    )
    assert bad.exit_code == 2  # wrong usage (README: exit status 2)
    assert "--constraint-update-every" in bad.stderr
    assert not (tmp_path / "a").exists()
    data = yaml.safe_load(mech.read_text())
    data["filter"] = {"constraint_update_every": 1.5}
    local = pendulum_dir / "bad_rate.yaml"  # beside its logs
    local.write_text(yaml.safe_dump(data, sort_keys=False))
    bad = cli_runner.invoke(cli, ["estimate", str(local), "-o", str(tmp_path / "b")])
    assert bad.exit_code == 1
    assert "filter.constraint_update_every" in bad.stderr
    assert "whole number >= 1" in bad.stderr
    assert not (tmp_path / "b").exists()


def test_divergence_with_k_stops_as_the_reference() -> None:
    """A unit that comes loose (as in test_estimation_kernel.py), K = 2: the compiled
    loop stops at the same update with the same message and partial result as the numpy
    reference with the same K, the mean NIS per row counted over the updates."""
    from dataclasses import replace

    from test_estimation_kernel import pendulum

    from imucal.estimation.run import FilterDivergedError

    run = simulate_pendulum(PendulumConfig(duration_s=25.0, rest_s=5.0, seed=3))
    mech, inputs, t_ns = pendulum(run)
    bad = inputs["imu3"].accel_m_s2.copy()
    bad[1500:, 0] += 3.0
    inputs["imu3"] = replace(inputs["imu3"], accel_m_s2=bad)
    settings = FilterSettings(
        divergence_window_s=0.5, divergence_nis_ratio=100.0, constraint_update_every=2
    )
    errors = []
    for runner in (run_filter, run_filter_reference):
        with pytest.raises(FilterDivergedError) as info:
            runner(mech, inputs, t_ns, settings)
        errors.append(info.value)
    compiled, reference = errors
    assert str(compiled) == str(reference)
    assert "mean NIS per constraint row" in str(compiled)
    assert compiled.time_s == reference.time_s > 15.0
    assert round(compiled.time_s * 100) % 2 == 0  # an update step
    assert compiled.partial is not None and reference.partial is not None
    assert_results_close(
        replace(compiled.partial, runtime_s=0.0), replace(reference.partial, runtime_s=0.0)
    )
