"""Analytic Jacobians of the filter against central finite differences.

A three-body tree exercises every block: a revolute joint to ground, a spherical and a
fixed joint, a body whose rate gyroscope is not its first unit, an accelerometer-only
unit, non-identity alignments A_1n and a random nominal state far from the rest.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from imucal.estimation.ekf import update
from imucal.estimation.observations import evaluate
from imucal.estimation.process import (
    noise_matrix,
    propagate_covariance,
    step,
    transition_matrix,
)
from imucal.estimation.run import (
    FilterModel,
    FilterSettings,
    SensorNoiseParams,
    UnitInput,
    build_model,
)
from imucal.estimation.state import NominalState, inject
from imucal.kinematics.mechanism import parse_mechanism

G = np.array([0.0, -9.80665, 0.0])


def tree_mechanism() -> dict[str, Any]:
    return {
        "schema": "imucal.mechanism/1",
        "gravity": G.tolist(),
        "bodies": {
            "arm": {"units": ["a0", "a1"], "offsets": {"a1": [0.02, -0.4, 0.01]}},
            "hand": {
                "units": ["h0", "h1", "h2"],
                "offsets": {"h1": [0.0, -0.2, 0.0], "h2": [0.05, -0.1, 0.0]},
            },
            "tool": {"units": ["t0"]},
        },
        "joints": {
            "shoulder": {
                "type": "revolute",
                "parent": "ground",
                "child": "arm",
                "axis": [0.0, 0.6, 0.8],
                "vectors": {"a0": [0.0, 0.1, 0.0], "a1": [0.01, 0.5, 0.0]},
            },
            "wrist": {
                "type": "spherical",
                "parent": "arm",
                "child": "hand",
                "vectors": {
                    "a0": [0.0, -0.5, 0.0],
                    "a1": [0.0, -0.1, 0.0],
                    "h0": [0.0, 0.1, 0.0],
                    "h1": [0.0, 0.3, 0.0],
                    "h2": [-0.05, 0.2, 0.0],
                },
            },
            "grip": {
                "type": "fixed",
                "parent": "hand",
                "child": "tool",
                "vectors": {
                    "h0": [0.0, -0.3, 0.0],
                    "h1": [0.0, -0.1, 0.0],
                    "h2": [0.0, -0.2, 0.0],
                    "t0": [0.0, 0.05, 0.0],
                },
            },
        },
        "logs": {u: f"{u}.csv" for u in ["a0", "a1", "h0", "h1", "h2", "t0"]},
    }


def noise(density: float, sigma: float, beta: float, rw: float) -> SensorNoiseParams:
    return SensorNoiseParams(
        white_noise_density=np.full(3, density),
        gm_sigma=np.full(3, sigma),
        gm_beta=np.full(3, beta),
        random_walk=np.full(3, rw),
    )


def rest_inputs(
    mech_units: list[str],
    alignments: dict[str, np.ndarray],
    no_gyro: tuple[str, ...],
    k: int = 400,
    seed: int = 0,
) -> dict[str, UnitInput]:
    """Rest data: every body aligned with the reference frame."""
    rng = np.random.default_rng(seed)
    out = {}
    for unit in mech_units:
        a1n = alignments.get(unit, np.eye(3))
        accel = np.tile(a1n.T @ -G, (k, 1)) + 0.01 * rng.standard_normal((k, 3))
        gyro = None if unit in no_gyro else 1e-3 * rng.standard_normal((k, 3))
        out[unit] = UnitInput(
            accel_m_s2=accel,
            gyro_rad_s=gyro,
            accel_noise=noise(1.5e-3, 0.02, 1 / 300, 2e-5),
            gyro_noise=None if gyro is None else noise(3e-4, 2e-4, 1 / 200, 1e-5),
            alignment=a1n,
        )
    return out


@pytest.fixture(scope="module", params=["misaligned", "aligned"])
def tree_model(request: pytest.FixtureRequest) -> FilterModel:
    """With alignments and rate gyros on further units, or all aligned (fast paths)."""
    mech = parse_mechanism(tree_mechanism(), base_dir=Path("/nonexistent"))
    rots = Rotation.from_euler("zyx", [[0.3, -0.2, 0.1], [0.5, 0.1, -0.4]]).as_matrix()
    if request.param == "misaligned":
        alignments, no_gyro = {"a1": rots[0], "h2": rots[1]}, ("h0", "a1")
    else:
        alignments, no_gyro = {}, ()
    inputs = rest_inputs(mech.units(), alignments, no_gyro=no_gyro)
    t_ns = np.arange(400, dtype=np.int64) * 10_000_000
    # at rest nothing locates u: estimated anyway, these tests are about the machinery
    return build_model(mech, inputs, t_ns, FilterSettings(hold_unlocated_vectors=False))


def random_state(model: FilterModel, seed: int) -> NominalState:
    rng = np.random.default_rng(seed)
    base = model.initial_state
    return NominalState(
        r=base.r + 0.1 * rng.standard_normal(base.r.shape),
        v=rng.standard_normal(base.v.shape),
        ba=0.05 * rng.standard_normal(base.ba.shape),
        att=Rotation.random(base.att.shape[0], random_state=seed).as_matrix(),
        bg=0.01 * rng.standard_normal(base.bg.shape),
        u=base.u + 0.05 * rng.standard_normal(base.u.shape),
    )


def boxminus(model: FilterModel, a: NominalState, b: NominalState) -> np.ndarray:
    """Error-state difference a ⊟ b (the inverse of inject), shape (n,)."""
    layout = model.layout
    dx = np.zeros(layout.size + 1)
    dx[layout.r] = a.r - b.r
    dx[layout.v] = a.v - b.v
    dx[layout.ba] = a.ba - b.ba
    dx[layout.bg] = a.bg - b.bg
    rel = np.swapaxes(b.att, 1, 2) @ a.att
    dx[layout.theta] = Rotation.from_matrix(rel).as_rotvec()
    du = np.einsum("vji,vj->vi", layout.u_basis, a.u - b.u)
    dx[layout.u_index] = du
    return dx[:-1]


def perturbed(model: FilterModel, state: NominalState, i: int, eps: float) -> NominalState:
    out = state.copy()
    dx = np.zeros(model.layout.size)
    dx[i] = eps
    inject(out, model.layout, dx)
    return out


def test_layout_covers_all_states_once(tree_model: FilterModel) -> None:
    layout = tree_model.layout
    used = np.concatenate(
        [
            layout.r.ravel(),
            layout.v.ravel(),
            layout.ba.ravel(),
            layout.theta.ravel(),
            layout.bg.ravel(),
            layout.u_index[layout.u_index < layout.size],
        ]
    )
    assert np.array_equal(np.sort(used), np.arange(layout.size))
    dims = {(s.joint, s.unit): s.estimated_dims for s in layout.vectors}
    assert dims[("shoulder", "a0")] == 2  # along-axis component held
    assert dims[("wrist", "h2")] == 3
    assert dims[("grip", "t0")] == 0  # fixed joint: held


def test_inject_then_boxminus_roundtrip(tree_model: FilterModel) -> None:
    state = random_state(tree_model, 1)
    dx = 1e-3 * np.random.default_rng(2).standard_normal(tree_model.layout.size)
    moved = state.copy()
    inject(moved, tree_model.layout, dx)
    np.testing.assert_allclose(boxminus(tree_model, moved, state), dx, atol=1e-12)


@pytest.mark.parametrize("seed", [3, 4])
def test_process_jacobian_matches_finite_differences(tree_model: FilterModel, seed: int) -> None:
    rng = np.random.default_rng(seed)
    state = random_state(tree_model, seed)
    nu, nb = len(tree_model.layout.units), len(tree_model.layout.bodies)
    accel = rng.standard_normal((nu, 3)) * 5.0 - G
    gyro = rng.standard_normal((nb, 3)) * 2.0
    dt = 0.01
    base, terms = step(tree_model.process, state, accel, gyro, dt)
    f = transition_matrix(tree_model.process, terms)
    eps = 1e-6
    fd = np.zeros_like(f)
    for i in range(tree_model.layout.size):
        plus, _ = step(tree_model.process, perturbed(tree_model, state, i, eps), accel, gyro, dt)
        minus, _ = step(tree_model.process, perturbed(tree_model, state, i, -eps), accel, gyro, dt)
        fd[:, i] = (boxminus(tree_model, plus, base) - boxminus(tree_model, minus, base)) / (
            2 * eps
        )
    np.testing.assert_allclose(f, fd, atol=1e-7, rtol=1e-6)


@pytest.mark.parametrize("seed", [5, 6])
def test_observation_jacobian_matches_finite_differences(
    tree_model: FilterModel, seed: int
) -> None:
    rng = np.random.default_rng(seed)
    state = random_state(tree_model, seed)
    gyro = rng.standard_normal((len(tree_model.layout.bodies), 3))
    obs = tree_model.observations
    _, hmat = evaluate(obs, state, gyro)
    eps = 1e-6
    fd = np.zeros_like(hmat)
    for i in range(tree_model.layout.size):
        hp, _ = evaluate(obs, perturbed(tree_model, state, i, eps), gyro)
        hm, _ = evaluate(obs, perturbed(tree_model, state, i, -eps), gyro)
        fd[:, i] = (hp - hm) / (2 * eps)
    np.testing.assert_allclose(hmat, fd, atol=1e-7, rtol=1e-6)
    # every constraint group is present and has a non-zero Jacobian
    names = obs.group_names
    for expected in (
        "joint shoulder position",
        "joint wrist velocity",
        "joint grip position",
        "placement hand/h2 velocity",
        "joint shoulder orientation",
        "joint grip orientation",
        "u consistency wrist/hand",
    ):
        assert expected in names
        rows = np.nonzero(obs.row_group == names.index(expected))[0]
        assert np.abs(hmat[rows]).max() > 1e-3


def test_gyro_for_jacobian_only_changes_velocity_u_blocks(tree_model: FilterModel) -> None:
    state = random_state(tree_model, 7)
    rng = np.random.default_rng(7)
    gyro = rng.standard_normal((3, 3))
    h1, h_a = evaluate(tree_model.observations, state, gyro)
    h2, h_b = evaluate(tree_model.observations, state, gyro, gyro + 0.5)
    np.testing.assert_array_equal(h1, h2)
    changed = np.nonzero(np.abs(h_a - h_b) > 0)
    u_cols = tree_model.layout.u_index[tree_model.layout.u_index < tree_model.layout.size]
    assert set(changed[1]) <= set(u_cols.tolist())
    names = [
        tree_model.observations.group_names[g]
        for g in tree_model.observations.row_group[changed[0]]
    ]
    assert all(name.endswith("velocity") for name in names)


def test_structured_covariance_propagation_equals_dense(tree_model: FilterModel) -> None:
    rng = np.random.default_rng(8)
    state = random_state(tree_model, 8)
    n = tree_model.layout.size
    a = rng.standard_normal((n, n))
    p = a @ a.T / n
    _, terms = step(
        tree_model.process, state, rng.standard_normal((6, 3)), rng.standard_normal((3, 3)), 0.01
    )
    f = transition_matrix(tree_model.process, terms)
    dense = f @ p @ f.T + noise_matrix(tree_model.process, terms)
    fast = propagate_covariance(tree_model.process, tree_model.noise, p, terms)
    np.testing.assert_allclose(fast, dense, atol=1e-12, rtol=1e-10)


def test_process_noise_is_discretised_from_densities(tree_model: FilterModel) -> None:
    state = tree_model.initial_state
    dt = 0.02
    _, terms = step(tree_model.process, state, np.tile(-G, (6, 1)), np.zeros((3, 3)), dt)
    # accelerometer white noise 1.5e-3 m/s²/√Hz -> Var δv = N² Δt (isotropic here)
    np.testing.assert_allclose(terms.q_accel[0], np.eye(3) * 1.5e-3**2 * dt, rtol=1e-12, atol=1e-20)
    # Gauss-Markov: σ²(1 − φ²) + K² Δt with φ = exp(−β Δt)
    phi = np.exp(-dt / 300)
    np.testing.assert_allclose(terms.q_ba[0], 0.02**2 * (1 - phi**2) + 2e-5**2 * dt)
    np.testing.assert_allclose(terms.q_theta[0], np.eye(3) * 3e-4**2 * dt, rtol=1e-12, atol=1e-20)


def test_update_is_joseph_form_and_symmetric(tree_model: FilterModel) -> None:
    """The expanded update equals (I − KH) P (I − KH)ᵀ + K R Kᵀ computed densely."""
    from imucal.estimation.ekf import measurement_noise

    rng = np.random.default_rng(9)
    state = random_state(tree_model, 9)
    n = tree_model.layout.size
    a = rng.standard_normal((n, n))
    p = a @ a.T / n * 1e-4 + np.eye(n) * 1e-6
    gyro = rng.standard_normal((3, 3))
    obs = tree_model.observations
    h, hmat = evaluate(obs, state, gyro)
    r = measurement_noise(obs, hmat)
    s = hmat @ p @ hmat.T + r
    k = np.linalg.solve(s, hmat @ p).T
    ikh = np.eye(n) - k @ hmat
    expected = ikh @ p @ ikh.T + k @ r @ k.T
    moved = state.copy()
    res = update(obs, moved, p, gyro, adaptive=False)
    np.testing.assert_allclose(res.covariance, expected, atol=1e-14, rtol=1e-8)
    np.testing.assert_array_equal(res.covariance, res.covariance.T)
    np.testing.assert_allclose(res.nis, h @ np.linalg.solve(s, h), rtol=1e-8)
    np.testing.assert_allclose(boxminus(tree_model, moved, state), k @ (-h), atol=1e-10)


def test_adaptive_factor_is_the_frobenius_least_squares_fit(tree_model: FilterModel) -> None:
    """μ minimises |ν νᵀ − L − μ N|_F over each body's consistency rows (paper eq. 36)."""
    from scipy.optimize import minimize_scalar

    from imucal.estimation.ekf import adaptive_factors

    obs = tree_model.observations
    rng = np.random.default_rng(10)
    m = obs.rows
    a = rng.standard_normal((m, m))
    s = a @ a.T * 1e-6
    nu = rng.standard_normal(m) * 0.01
    mu = adaptive_factors(obs, nu, s)
    rows = np.arange(m)[obs.consistency_rows]
    assert len(obs.adapt_bodies) == 2  # arm and hand have several units
    for i in range(len(obs.adapt_bodies)):
        sel = rows[obs.adapt_indicator[i] > 0]
        local = sel - rows[0]
        n_i = obs.adapt_n[np.ix_(local, local)]
        c = np.outer(nu[sel], nu[sel])
        l_i = s[np.ix_(sel, sel)]
        best = minimize_scalar(
            lambda x, c=c, l_i=l_i, n_i=n_i: np.sum((c - l_i - x * n_i) ** 2),
            bounds=(0, 10),
            method="bounded",
            options={"xatol": 1e-12},
        )
        assert mu[i] == pytest.approx(max(best.x, 0.0), abs=1e-9)
        # N_i = H_u H_uᵀ with H_u the consistency rows' Jacobian on the body's u states
        _, hmat = evaluate(obs, tree_model.initial_state, np.zeros((3, 3)))
        hu = hmat[np.ix_(sel, obs.adapt_cols[i])]
        np.testing.assert_allclose(n_i, hu @ hu.T, atol=1e-12)
    # a negative fit is clipped at zero (eq. 40)
    assert np.all(adaptive_factors(obs, np.zeros(m), s) == 0.0)
