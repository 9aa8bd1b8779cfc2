"""The compiled filter loop (:mod:`imucal.estimation.kernel`) against the numpy reference.

The reference is the per-step numpy implementation (:func:`ekf.update`,
:func:`process.step`, :func:`process.propagate_covariance`, checked against finite
differences in ``test_estimation_filter_jacobians.py``), run through
:func:`run.run_filter_reference`. The kernel evaluates the same equations with other
summation orders, so the two agree to round-off, not bit for bit.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from test_estimation_filter_errors import inputs_of
from test_estimation_filter_jacobians import random_state, rest_inputs, tree_mechanism

from imucal.estimation import kernel, kernel_update
from imucal.estimation.ekf import NoiseMatching, single_threaded_blas, update
from imucal.estimation.process import propagate_covariance, step
from imucal.estimation.run import (
    EstimateResult,
    FilterDivergedError,
    FilterModel,
    FilterSettings,
    build_model,
    run_filter,
    run_filter_reference,
)
from imucal.estimation.state import NominalState
from imucal.kinematics.mechanism import Mechanism, parse_mechanism
from imucal.kinematics.rotations import matrix_to_quat, quat_to_matrix
from imucal.simulate.pendulum import PendulumConfig, PendulumRun, simulate_pendulum

RTOL = 1e-9
#: The three-body tree at rest amplifies round-off about 10⁶-fold: perturbing its inputs by
#: 1e-15 (relative) moves the reference's own biases and positions by up to 1e-9.
RTOL_TREE = 1e-8
NAMES = ("r", "v", "ba", "att", "bg", "u")


def pendulum(run: PendulumRun, count: int | None = None) -> tuple[Mechanism, dict, np.ndarray]:
    return inputs_of(run, count)


@pytest.fixture(scope="module")
def moving_run() -> PendulumRun:
    # 2.5 s of rest (the filter's initialisation needs 2 s), then 5.5 s of swinging
    return simulate_pendulum(PendulumConfig(duration_s=8.0, rest_s=2.5, seed=0))


@pytest.fixture(scope="module")
def loose_run() -> PendulumRun:
    return simulate_pendulum(PendulumConfig(duration_s=25.0, rest_s=5.0, seed=3))


def assert_close(actual: np.ndarray, expected: np.ndarray, what: str, rtol: float = RTOL) -> None:
    """Relative agreement, scaled by the largest magnitude of the expected array."""
    scale = float(np.max(np.abs(expected)))
    err = float(np.max(np.abs(actual - expected)))
    assert err <= rtol * max(scale, 1e-300), f"{what}: error {err:.3g} at scale {scale:.3g}"


def assert_cov_close(
    actual: np.ndarray, expected: np.ndarray, what: str, rtol: float = RTOL
) -> None:
    """Covariances agree in units of σ_i σ_j (the correlation scale of each entry)."""
    sd = np.sqrt(np.diag(expected))
    err = float(np.max(np.abs(actual - expected) / np.outer(sd, sd)))
    assert err <= rtol, f"{what}: error {err:.3g} σσ"


def assert_results_close(a: EstimateResult, b: EstimateResult, rtol: float = RTOL) -> None:
    np.testing.assert_array_equal(a.t_ns, b.t_ns)
    for field in (
        "positions_m",
        "velocities_m_s",
        "orientations",
        "joint_angles_rad",
        "accel_bias_m_s2",
        "gyro_bias_rad_s",
    ):
        got, want = getattr(a, field), getattr(b, field)
        assert got.keys() == want.keys()
        for key in want:
            assert_close(got[key], want[key], f"{field}[{key}]", rtol)
    for joint, per_unit in b.vectors_m.items():
        for unit, want in per_unit.items():
            assert_close(a.vectors_m[joint][unit], want, f"u {joint}/{unit}", rtol)
            assert_close(a.vector_sigma_m[joint][unit], b.vector_sigma_m[joint][unit], "σ", rtol)
    # the NIS per step, relative to itself (it spans orders of magnitude)
    np.testing.assert_allclose(a.nis, b.nis, rtol=rtol, atol=0)
    np.testing.assert_array_equal(a.nis_dof, b.nis_dof)
    assert a.unobservable == b.unobservable


def observed_run(
    runner: object, mech: Mechanism, inputs: dict, t_ns: np.ndarray, settings: FilterSettings
) -> tuple[EstimateResult, list[np.ndarray]]:
    seen: list[np.ndarray] = []

    def observe(k: int, p: np.ndarray) -> None:
        assert k == len(seen)
        seen.append(p.copy())

    result = runner(mech, inputs, t_ns, settings, covariance_observer=observe)  # type: ignore[operator]
    return result, seen


@pytest.mark.parametrize(
    "settings",
    [FilterSettings(), FilterSettings(estimate_vectors=False)],
    ids=["KF1-adaptive", "KF2"],
)
def test_pendulum_matches_reference_step_by_step(
    moving_run: PendulumRun, settings: FilterSettings
) -> None:
    mech, inputs, t_ns = pendulum(moving_run)
    compiled, p_compiled = observed_run(run_filter, mech, inputs, t_ns, settings)
    reference, p_reference = observed_run(run_filter_reference, mech, inputs, t_ns, settings)
    assert len(p_compiled) == len(p_reference) == t_ns.size
    assert_results_close(compiled, reference)
    for k in range(0, t_ns.size, 7):
        assert_cov_close(p_compiled[k], p_reference[k], f"P at step {k}")
    assert_cov_close(p_compiled[-1], p_reference[-1], "final P")
    # the run moved (the comparison covers the nonlinear part)
    assert np.ptp(reference.joint_angles_rad["elbow"]) > 0.3
    # without the observer, the compiled loop gives bit-identical results
    plain = run_filter(mech, inputs, t_ns, settings)
    for unit in plain.positions_m:
        np.testing.assert_array_equal(plain.positions_m[unit], compiled.positions_m[unit])
    np.testing.assert_array_equal(plain.nis, compiled.nis)


def moving_tree_inputs(mech: Mechanism, misaligned: bool) -> tuple[dict, np.ndarray]:
    """Rest data of the three-body tree, then 1.5 s of rates and accelerations varying in
    time (not a physical motion: the comparison only needs every block exercised)."""
    rots = Rotation.from_euler("zyx", [[0.3, -0.2, 0.1], [0.5, 0.1, -0.4]]).as_matrix()
    if misaligned:
        alignments, no_gyro = {"a1": rots[0], "h2": rots[1]}, ("h0", "a1")
    else:
        alignments, no_gyro = {}, ("h1",)
    k = 400
    inputs = rest_inputs(mech.units(), alignments, no_gyro=no_gyro, k=k)
    t = np.arange(k) * 0.01
    motion = np.clip(t - 2.5, 0.0, None)
    out = {}
    for i, (unit, data) in enumerate(sorted(inputs.items())):
        wiggle = np.stack([np.sin((3.0 + i + j) * motion) * motion for j in range(3)], axis=1)
        gyro = None if data.gyro_rad_s is None else data.gyro_rad_s + 0.4 * wiggle
        out[unit] = replace(data, accel_m_s2=data.accel_m_s2 + 0.3 * wiggle, gyro_rad_s=gyro)
    return out, (t * 1e9).astype(np.int64)


@pytest.mark.parametrize("misaligned", [True, False], ids=["misaligned", "aligned"])
def test_three_body_tree_matches_reference(misaligned: bool) -> None:
    """Revolute joint to ground, spherical and fixed joints, an accelerometer-only unit,
    rate gyros on further units and non-identity alignments (or the fast paths)."""
    mech = parse_mechanism(tree_mechanism(), base_dir=Path("/nonexistent"))
    inputs, t_ns = moving_tree_inputs(mech, misaligned)
    settings = FilterSettings()
    compiled, p_compiled = observed_run(run_filter, mech, inputs, t_ns, settings)
    reference, p_reference = observed_run(run_filter_reference, mech, inputs, t_ns, settings)
    assert_results_close(compiled, reference, RTOL_TREE)
    for k in range(0, t_ns.size, 11):
        assert_cov_close(p_compiled[k], p_reference[k], f"P at step {k}", RTOL_TREE)


def tree_model(misaligned: bool) -> FilterModel:
    mech = parse_mechanism(tree_mechanism(), base_dir=Path("/nonexistent"))
    inputs, t_ns = moving_tree_inputs(mech, misaligned)
    # the short synthetic motion does not locate every u: estimated anyway (the machinery)
    return build_model(mech, inputs, t_ns, FilterSettings(hold_unlocated_vectors=False))


def state_arrays(state: NominalState) -> list[np.ndarray]:
    return [
        np.array(x, dtype=np.float64, order="C", copy=True)
        for x in (state.r, state.v, state.ba, state.att, state.bg, state.u)
    ]


def far_from_rest(misaligned: bool, seed: int) -> tuple[Any, ...]:
    """The tree's model, its packed kernel model, a random state and P, rates large
    enough for the exact (non-Taylor) Rodrigues branch and their Jacobian rates, and the
    generator they came from (the tests draw on from it)."""
    model = tree_model(misaligned)
    km = kernel.pack_model(model.process, model.noise, model.observations)
    rng = np.random.default_rng(seed)
    state = random_state(model, seed)
    n = model.layout.size
    a = rng.standard_normal((n, n))
    p = model.initial_covariance + 1e-4 * (a @ a.T) / n
    nb = len(model.layout.bodies)
    gyro = rng.standard_normal((nb, 3))
    gyro_jac = gyro + 0.01 * rng.standard_normal((nb, 3))
    return model, km, state, p, gyro, gyro_jac, rng


@pytest.mark.parametrize("misaligned", [True, False], ids=["misaligned", "aligned"])
@pytest.mark.parametrize("seed", [1, 2])
def test_single_update_and_prediction_far_from_rest(misaligned: bool, seed: int) -> None:
    """One update (adaptive Q_u active) and one prediction from a random state and P,
    with rates large enough for the exact (non-Taylor) Rodrigues branch."""
    model, km, state, p, gyro, gyro_jac, rng = far_from_rest(misaligned, seed)
    n, m = model.layout.size, model.observations.rows
    nb = len(model.layout.bodies)
    with single_threaded_blas():
        ref_state = state.copy()
        # running averages of R well above the nominal for some rows (capped for others),
        # averaged ratios on both sides of the thresholds, a burst variance held in some
        groups = len(model.observations.group_names)
        match0 = np.ascontiguousarray(
            np.stack(
                [
                    1e-4 * rng.random(m) ** 2,
                    1e-4 * rng.random(m) ** 2,
                    3.0 * rng.random(m),
                    3.0 * rng.random(m),
                    1e-5 * rng.random(m) * (np.arange(m) % 2),
                ]
            )
        )
        cap = np.where(np.arange(m) % 3 == 0, 1e-6, 1.0)
        settings = np.concatenate([[0.3, 0.5], np.full(groups, 1.2), np.full(groups, 1.8)])
        matching = NoiseMatching(
            extra=np.zeros(m),
            match=match0.copy(),
            alpha=0.3,
            cap=cap,
            alpha_fast=0.5,
            threshold=settings[2:].reshape(2, groups),
        )
        got_extra, got_match = np.zeros(m), match0.copy()
        res = update(
            model.observations,
            ref_state,
            p,
            gyro,
            adaptive=True,
            gyro_jacobian=gyro_jac,
            matching=matching,
        )
        arrays = state_arrays(state)
        p_new = np.empty((n, n))
        innovation = np.empty(m)
        s = np.empty((m, m))
        mu = np.empty(len(model.observations.adapt_bodies))
        work = kernel.update_work(km)
        nis = kernel.update_into(
            km,
            *arrays,
            p.copy(),
            gyro,
            gyro_jac,
            1,
            p_new,
            innovation,
            s,
            mu,
            work,
            got_extra,
            got_match,
            settings,
            cap,
        )
    # the covariance matching of R ran in both, from the same running estimate
    assert np.any(matching.extra > 0) and np.any(matching.extra == cap)
    assert_close(got_extra, matching.extra, "ε")
    assert_close(got_match, matching.match, "matched variance")
    assert np.all(res.mu >= 0) and np.any(res.mu > 0)
    assert_close(mu, res.mu, "μ")
    assert_close(innovation, res.innovation, "ν")
    assert_close(s, res.innovation_cov, "S")
    assert nis == pytest.approx(res.nis, rel=RTOL)
    assert_cov_close(p_new, res.covariance, "posterior P")
    for got, want, name in zip(arrays, state_arrays(ref_state), NAMES, strict=True):
        assert_close(got, want, f"updated {name}")
    # prediction: |ω| Δt well above 0.2 rad, and a non-identity Δt
    nu = len(model.layout.units)
    accel = rng.standard_normal((nu, 3)) * 5.0
    fast = 40.0 * rng.standard_normal((nb, 3))
    dt = 0.0137
    p_prior = res.covariance
    new_state, terms = step(model.process, ref_state, accel, fast, dt)
    want_p = propagate_covariance(model.process, model.noise, p_prior, terms)
    got_p = p_new.copy()
    kernel.predict_into(km, *arrays[:5], got_p, accel, fast, dt, kernel.predict_work(km))
    assert_cov_close(got_p, want_p, "predicted P")
    for got, want, name in zip(arrays[:5], state_arrays(new_state)[:5], NAMES[:5], strict=True):
        assert_close(got, want, f"predicted {name}")


def test_triangular_helpers_match_dense_linear_algebra() -> None:
    """The update's Cholesky, forward substitution, S⁻¹ ν and posterior P − Uᵀ S⁻¹ U
    against numpy (cholesky, solve); the upper triangle of the factor holds garbage,
    which the helpers must not read; a matrix that is not positive definite is refused."""
    rng = np.random.default_rng(5)
    m, n = 34, 61
    a = rng.standard_normal((m, m))
    s = a @ a.T + m * np.eye(m)
    low = np.linalg.cholesky(s)
    chol = np.triu(np.full((m, m), 7.0), 1)
    assert kernel_update._cholesky(s, chol)
    np.testing.assert_allclose(np.tril(chol), low, rtol=1e-12, atol=1e-13)
    np.testing.assert_array_equal(np.triu(chol, 1), np.triu(np.full((m, m), 7.0), 1))
    umat = rng.standard_normal((m, n))
    acc = np.empty(n)
    got = umat.copy()
    kernel._forward_solve(chol, got, acc)
    np.testing.assert_allclose(got, np.linalg.solve(low, umat), rtol=1e-12, atol=1e-14)
    nu = rng.standard_normal(m)
    solved = np.empty(m)
    nis = kernel_update._solve_nis(chol, nu, solved)
    np.testing.assert_allclose(solved, np.linalg.solve(s, nu), rtol=1e-10, atol=1e-14)
    assert nis == pytest.approx(float(nu @ np.linalg.solve(s, nu)), rel=1e-12)
    b = rng.standard_normal((n, n))
    prior = b @ b.T + n * np.eye(n)
    p_new = prior.copy()
    kernel_update._posterior(chol, umat, np.empty((m, n)), np.empty((n, n)), acc, p_new)
    want = prior - umat.T @ np.linalg.solve(s, umat)
    np.testing.assert_allclose(p_new, 0.5 * (want + want.T), rtol=1e-10, atol=1e-10)
    np.testing.assert_array_equal(p_new, p_new.T)
    # not positive definite: refused
    indefinite = s.copy()
    indefinite[3, 3] = -1.0
    assert not kernel_update._cholesky(indefinite, np.zeros((m, m)))


def test_orthonormalisation_matches_quaternion_round_trip() -> None:
    """All four branches of Shepperd's method (trace, x, y, z pivot) on non-orthonormal
    matrices."""
    rng = np.random.default_rng(4)
    rots = [np.eye(3)] + [
        Rotation.from_rotvec(np.pi * 0.95 * axis).as_matrix() for axis in np.eye(3)
    ]
    att = np.asarray([r + 1e-6 * rng.standard_normal((3, 3)) for r in rots])
    pivots = [np.argmax([np.trace(a), *np.diag(a)]) for a in att]
    assert sorted(pivots) == [0, 1, 2, 3]
    want = quat_to_matrix(matrix_to_quat(att))
    got = att.copy()
    kernel._orthonormalise(got)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-15)


def test_divergence_stops_at_the_same_step_with_the_same_message(
    loose_run: PendulumRun,
) -> None:
    """A unit that comes loose (as in test_estimation_filter_errors.py)."""
    mech, inputs, t_ns = pendulum(loose_run)
    bad = inputs["imu3"].accel_m_s2.copy()
    bad[1500:, 0] += 3.0
    inputs["imu3"] = replace(inputs["imu3"], accel_m_s2=bad)
    settings = FilterSettings(divergence_window_s=0.5, divergence_nis_ratio=100.0)
    errors = []
    for runner in (run_filter, run_filter_reference):
        with pytest.raises(FilterDivergedError) as info:
            runner(mech, inputs, t_ns, settings)
        errors.append(info.value)
    compiled, reference = errors
    assert str(compiled) == str(reference)
    assert compiled.time_s == reference.time_s
    assert compiled.constraint == reference.constraint
    assert compiled.partial.unobservable == reference.partial.unobservable
    assert_results_close(
        replace(compiled.partial, runtime_s=0.0), replace(reference.partial, runtime_s=0.0)
    )


def test_not_positive_definite_innovation_covariance_is_reported() -> None:
    """A NaN covariance: the kernel stops at the first step, keeps the prior P."""
    model = tree_model(misaligned=True)
    km = kernel.pack_model(model.process, model.noise, model.observations)
    n, m = model.layout.size, model.observations.rows
    k = model.gyro.shape[0]
    nu, nb, nv = len(model.layout.units), len(model.layout.bodies), len(model.layout.vectors)
    arrays = state_arrays(model.initial_state)
    p = np.full((n, n), np.nan)
    status = np.zeros(2)
    gyro = np.ascontiguousarray(model.gyro)
    accel_mid = np.ascontiguousarray(0.5 * (model.accel_body[:-1] + model.accel_body[1:]))
    gyro_mid = np.ascontiguousarray(0.5 * (gyro[:-1] + gyro[1:]))
    failed = kernel.run_steps(
        km,
        *arrays,
        p,
        gyro,
        gyro.copy(),
        accel_mid,
        gyro_mid,
        np.ascontiguousarray(model.dt_s),
        np.zeros((k, nu, 3)),
        np.zeros((k, nu, 3)),
        np.zeros((k, nu, 3)),
        np.zeros((k, nb, 3, 3)),
        np.zeros((k, nb, 3)),
        np.zeros((k, nv, 3)),
        np.zeros(k),
        3,
        10,
        200,
        1e9,
        1,
        status,
        np.zeros(m),
        np.zeros((m, m)),
        np.zeros((1, n, n)),
        0,
        np.zeros((5, m)),
        np.ones(m),
        np.zeros(2 + 2 * len(model.observations.group_names)),
        np.ones(m),
        np.ones((k, len(model.observations.group_names))),
        np.zeros((nv, 3)),
        0.0,
        np.zeros(nv, dtype=np.int64),
    )
    assert failed == 3
    assert status[1] == kernel.FAILED_NOT_FINITE
    assert np.all(np.isnan(p))


def test_progress_is_reported_as_by_the_reference(moving_run: PendulumRun) -> None:
    mech, inputs, t_ns = pendulum(moving_run, 450)
    seen: list[list[float]] = [[], []]
    run_filter(mech, inputs, t_ns, FilterSettings(), progress=seen[0].append)
    run_filter_reference(mech, inputs, t_ns, FilterSettings(), progress=seen[1].append)
    assert seen[0] == seen[1]
    assert len(seen[0]) > 50


def test_cache_probe_follows_the_kernel_source(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import os

    import imucal.estimation.run as run_module

    # the package folder's layout: a kernel source and numba's __pycache__ beside it
    fake = tmp_path / "estimation"
    (fake / "__pycache__").mkdir(parents=True)
    (fake / "kernel.py").write_text("# source\n")
    monkeypatch.setattr(run_module, "__file__", str(fake / "run.py"))
    assert not run_module.compiled_loop_cached()
    index = fake / "__pycache__" / "kernel.run_steps-1178.py311.nbi"
    index.write_bytes(b"")
    assert run_module.compiled_loop_cached()
    # a kernel source newer than the index: numba will compile again
    later = index.stat().st_mtime + 10
    os.utime(fake / "kernel.py", (later, later))
    assert not run_module.compiled_loop_cached()
    # so is a callee's module newer than the index (the loop's code holds it too)
    os.utime(fake / "kernel.py", (index.stat().st_mtime - 10,) * 2)
    assert run_module.compiled_loop_cached()
    (fake / "kernel_update.py").write_text("# callee\n")
    os.utime(fake / "kernel_update.py", (later, later))
    assert not run_module.compiled_loop_cached()


def test_the_cache_of_every_kernel_function_depends_on_every_kernel_file() -> None:
    """numba stamps a cache with its function's own file only; the kernel's locator uses
    the contents of all kernel files, so an edit of a callee's module recompiles the loop."""
    from imucal.estimation import kernel_cache

    folder = Path(kernel.__file__).parent
    assert {p.name for p in folder.glob("kernel*.py")} == {
        p.name for p in kernel_cache.KERNEL_FILES
    }
    for function in (kernel.run_steps, kernel.update_into, kernel.predict_into, kernel._skew):
        locator = function._cache._impl.locator
        assert isinstance(locator, kernel_cache.KernelCacheLocator)
        assert locator.get_source_stamp() == kernel_cache.source_stamp()
        assert len(locator.get_source_stamp()) == len(kernel_cache.KERNEL_FILES)
    # another module's compiled function keeps numba's own locator
    from imucal.noise import adev_kernel

    assert not isinstance(
        adev_kernel.column_sums._cache._impl.locator, kernel_cache.KernelCacheLocator
    )


# ------------------------------------------------------------ the loop for large mechanisms


def test_the_loop_is_chosen_by_the_number_of_states() -> None:
    from imucal.estimation import kernel_large

    big_n, big_m = kernel.LARGE_MIN_STATES, kernel.LARGE_MIN_ROWS
    assert kernel.steps_function(60, 34) is kernel.run_steps  # the pendulum
    assert kernel.steps_function(112, 48) is kernel.run_steps  # the real KUKA arm
    assert kernel.steps_function(big_n - 1, 1000) is kernel.run_steps
    assert kernel.steps_function(1000, big_m - 1) is kernel.run_steps
    assert kernel.steps_function(big_n, big_m) is kernel_large.run_steps_large
    assert kernel.steps_function(124, 70) is kernel_large.run_steps_large  # 4-body chain


@pytest.mark.parametrize("misaligned", [True, False], ids=["misaligned", "aligned"])
def test_large_loop_on_the_three_body_tree_matches_reference(
    misaligned: bool, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The large-mechanism loop forced onto the tree (every joint type, an
    accelerometer-only unit, misaligned units or the fast paths), step by step."""
    monkeypatch.setattr(kernel, "LARGE_MIN_STATES", 0)
    monkeypatch.setattr(kernel, "LARGE_MIN_ROWS", 0)
    mech = parse_mechanism(tree_mechanism(), base_dir=Path("/nonexistent"))
    inputs, t_ns = moving_tree_inputs(mech, misaligned)
    settings = FilterSettings()
    compiled, p_compiled = observed_run(run_filter, mech, inputs, t_ns, settings)
    reference, p_reference = observed_run(run_filter_reference, mech, inputs, t_ns, settings)
    assert_results_close(compiled, reference, RTOL_TREE)
    for k in range(0, t_ns.size, 11):
        assert_cov_close(p_compiled[k], p_reference[k], f"P at step {k}", RTOL_TREE)


def test_large_loop_on_the_pendulum_matches_reference(
    moving_run: PendulumRun, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The large loop forced onto the pendulum (KF1, adaptive): the reference's 1e-9."""
    monkeypatch.setattr(kernel, "LARGE_MIN_STATES", 0)
    monkeypatch.setattr(kernel, "LARGE_MIN_ROWS", 0)
    mech, inputs, t_ns = pendulum(moving_run)
    settings = FilterSettings()
    compiled, p_compiled = observed_run(run_filter, mech, inputs, t_ns, settings)
    reference, p_reference = observed_run(run_filter_reference, mech, inputs, t_ns, settings)
    assert_results_close(compiled, reference)
    for k in range(0, t_ns.size, 13):
        assert_cov_close(p_compiled[k], p_reference[k], f"P at step {k}")
    assert np.ptp(reference.joint_angles_rad["elbow"]) > 0.3


def test_four_body_chain_takes_the_large_loop_and_matches_reference() -> None:
    """A planar chain of four bodies (124 states: the large loop by default), 6 s with
    4 s of motion, step by step against the numpy reference (to the tree's 1e-8: the
    accelerometer biases, barely observable in the rest, differ from the reference by
    1.1e-9 relative in the small loop too)."""
    from test_estimation_filter_chain import chain_case_function

    mech, inputs, t_ns, _ = chain_case_function()(4, 6.0, seed=2)
    settings = FilterSettings()
    model = build_model(mech, inputs, t_ns, settings)
    n, m = model.layout.size, model.observations.rows
    assert kernel.steps_function(n, m) is not kernel.run_steps
    compiled, p_compiled = observed_run(run_filter, mech, inputs, t_ns, settings)
    reference, p_reference = observed_run(run_filter_reference, mech, inputs, t_ns, settings)
    assert_results_close(compiled, reference, RTOL_TREE)
    for k in range(0, t_ns.size, 17):
        assert_cov_close(p_compiled[k], p_reference[k], f"P at step {k}", RTOL_TREE)
    assert np.ptp(reference.joint_angles_rad["j3"]) > 0.3


@pytest.mark.parametrize("m", [16, 37, 70, 142, 286])
def test_large_loop_helpers_match_dense_linear_algebra(m: int) -> None:
    """LAPACK's Cholesky (refusing indefinite and NaN matrices), the blocked forward
    substitution (block sizes that do and do not divide m) and the posterior against numpy
    and against the small loop's helpers."""
    from imucal.estimation import kernel_large

    rng = np.random.default_rng(m)
    n = 2 * m + 3
    a = rng.standard_normal((m, m))
    s = a @ a.T + m * np.eye(m)
    low = np.linalg.cholesky(s)
    chol = np.full((m, m), 7.0)
    assert kernel_large._cholesky_lapack(s, chol)
    np.testing.assert_allclose(np.tril(chol), low, rtol=1e-12, atol=1e-13)
    umat = rng.standard_normal((m, n))
    blk = kernel_large.BLOCK_ROWS
    lbuf, tbuf, acc = np.empty(blk * m), np.empty(blk * n), np.empty(n)
    got = umat.copy()
    kernel_large._forward_solve_blocked(chol, got, lbuf, tbuf, acc)
    np.testing.assert_allclose(got, np.linalg.solve(low, umat), rtol=1e-12, atol=1e-13)
    small = umat.copy()
    kernel._forward_solve(chol, small, acc)
    np.testing.assert_allclose(got, small, rtol=1e-13, atol=1e-14)
    b = rng.standard_normal((n, n))
    prior = b @ b.T + n * np.eye(n)
    p_new = prior.copy()
    w = umat.copy()  # U in, W out
    kernel_large._posterior_blocked(
        chol, w, np.empty((n, m)), acc, lbuf, tbuf, np.empty(n * n), p_new
    )
    np.testing.assert_allclose(w, np.linalg.solve(low, umat), rtol=1e-12, atol=1e-13)
    want = prior - umat.T @ np.linalg.solve(s, umat)
    np.testing.assert_allclose(p_new, 0.5 * (want + want.T), rtol=1e-10, atol=1e-10)
    np.testing.assert_array_equal(p_new, p_new.T)
    indefinite = s.copy()
    indefinite[3, 3] = -1.0
    assert not kernel_large._cholesky_lapack(indefinite, np.zeros((m, m)))
    assert not kernel_large._cholesky_lapack(np.full((m, m), np.nan), np.zeros((m, m)))


def test_large_loop_reports_a_not_positive_definite_innovation_covariance(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """As the small loop: a NaN covariance stops the large loop at its first step."""
    from imucal.estimation import kernel_large

    monkeypatch.setattr(kernel, "run_steps", kernel_large.run_steps_large)
    test_not_positive_definite_innovation_covariance_is_reported()


@pytest.mark.parametrize("seed", [1, 2])
def test_large_update_far_from_rest_equals_the_small_update(seed: int) -> None:
    """One update of each loop from a random state and P with the adaptive Q_u active:
    the same μ and S to the bit (the sparse S update of the adapted bodies skips exact
    zeros only), the same posterior and state to round-off."""
    from imucal.estimation import kernel_large

    model, km, state, p, gyro, gyro_jac, _ = far_from_rest(True, seed)
    n, m = model.layout.size, model.observations.rows
    groups = len(model.observations.group_names)
    outs = []
    blk = kernel_large.BLOCK_ROWS
    with single_threaded_blas():
        for large in (False, True):
            arrays = state_arrays(state)
            p_new, innovation = np.empty((n, n)), np.empty(m)
            s, mu = np.empty((m, m)), np.empty(len(model.observations.adapt_bodies))
            common = (
                km, *arrays, p.copy(), gyro, gyro_jac, 1, p_new, innovation, s, mu,
                kernel.update_work(km), np.zeros(m), np.zeros((5, m)),
                np.zeros(2 + 2 * groups), np.ones(m),
            )  # fmt: skip
            if large:
                nis = kernel_large.update_into_large(
                    *common,
                    np.empty(blk * m),
                    np.empty(blk * max(n, m)),
                    np.empty(n * n),
                )
            else:
                nis = kernel.update_into(*common)
            outs.append((nis, arrays, p_new, innovation, s, mu))
    (nis0, st0, p0, nu0, s0, mu0), (nis1, st1, p1, nu1, s1, mu1) = outs
    assert np.any(mu0 > 0)
    np.testing.assert_array_equal(mu1, mu0)
    np.testing.assert_array_equal(nu1, nu0)
    np.testing.assert_array_equal(s1, s0)
    assert nis1 == pytest.approx(nis0, rel=1e-12)
    assert_cov_close(p1, p0, "posterior P", 1e-12)
    for got, want, name in zip(st1, st0, NAMES, strict=True):
        assert_close(got, want, f"updated {name}", 1e-12)


@pytest.mark.parametrize("seed", [1, 2])
def test_adapted_s_term_over_the_touched_rows_is_the_dense_product(seed: int) -> None:
    """The adaptive Q_u's S term (both loops' ``_adapt_vectors``) is added over the rows
    where H_u is non-zero only: it equals the dense μ H_u H_uᵀ over all rows, and U and P
    get μ H_u and μ I on the body's δξ columns."""
    from imucal.estimation.kernel_update import _adapt_vectors

    model = tree_model(misaligned=True)
    km = kernel.pack_model(model.process, model.noise, model.observations)
    rng = np.random.default_rng(seed)
    n, m = model.layout.size, model.observations.rows
    hmat = rng.standard_normal((m, n))
    cols_all = np.asarray(km.adapt_cols)
    # H_u zero outside the rows of each body's consistency block (as assembled): keep a
    # random third of the rows non-zero in the adapted columns
    zero_rows = rng.random(m) < 2 / 3
    hmat[np.ix_(zero_rows, cols_all)] = 0.0
    a = rng.standard_normal((m, m))
    s0 = a @ a.T + m * np.eye(m)
    umat0 = rng.standard_normal((m, n))
    p0 = np.eye(n)
    na = km.adapt_trnn.shape[0]
    innovation = 10.0 * rng.standard_normal(m)  # large: every μ > 0
    s, umat, p_new, mu = s0.copy(), umat0.copy(), p0.copy(), np.empty(na)
    _adapt_vectors(
        km.adapt_n, km.adapt_indicator, km.adapt_trnn, km.adapt_cols, km.adapt_ptr,
        km.cons_start, km.cons_end, 1, innovation, hmat, s, umat, p_new, mu,
    )  # fmt: skip
    assert np.any(mu > 0)
    s_want, u_want, p_want = s0.copy(), umat0.copy(), p0.copy()
    for b in range(na):
        if mu[b] <= 0:
            continue
        cols = np.asarray(km.adapt_cols[km.adapt_ptr[b] : km.adapt_ptr[b + 1]])
        h_u = hmat[:, cols]
        s_want += mu[b] * (h_u @ h_u.T)
        u_want[:, cols] += mu[b] * h_u
        p_want[cols, cols] += mu[b]
    np.testing.assert_allclose(s, s_want, rtol=1e-13, atol=1e-12)
    np.testing.assert_allclose(umat, u_want, rtol=1e-14, atol=1e-14)
    np.testing.assert_array_equal(p_new, p_want)
