"""The sketch's vectors u as rough guesses: the mean of u's prior, with a stated 1σ.

The norm fit alone (synthetic spherical joint to the ground, exact kinematics): with a
guess its u and covariance are the Bayesian combination, in closed form, of the fit
without a guess (its u and covariance) and the guess N(g, σ² I).

Whole identify, truth the simulated pendulum (tests/identify_sim.py, random unit
frames). Two motions:

- *blind*: a slow 0.5 deg swing buried in 1 m/s² accelerometer noise, whose centripetal
  and tangential accelerations do not locate u. There u must be written at the sketch's
  guess with the guess's σ (the data's weak pull is not trusted), and follow the guess
  when it moves.
- *excited*: the well-excited 20 s swing, where the motion locates u to a millimetre.
  There a guess 0.3 m off must not pull u: the result equals the one without any guess.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from click.testing import CliRunner
from identify_sim import Case, make_case, perpendicular
from scipy.spatial.transform import Rotation

from commands.main import cli
from imucal.estimation.inputs import load_inputs
from imucal.identify import IdentifyResult, IdentifySettings, identify
from imucal.identify.joint import Side, VectorPrior, _gamma, fit_spherical
from imucal.identify.run import VECTOR_GUESS_SIGMA_KEY
from imucal.kinematics.mechanism import load_sketch

BLIND = {
    "seed": 6,
    "duration_s": 12.0,
    "rate_hz": 50.0,
    "rest_s": 1.0,
    "drive_s": 10.0,
    "amplitude_deg": 0.5,
}
EXCITED = {"seed": 2, "duration_s": 20.0, "rate_hz": 50.0, "rest_s": 1.0, "drive_s": 18.0}
#: The guess σ of the blind runs, m (not the default, so that the test sees it is used).
SIGMA_M = 0.02


def _run(sketch: Path, settings: IdentifySettings | None = None) -> IdentifyResult:
    mechanism = load_sketch(sketch)
    inputs = load_inputs(mechanism)
    return identify(mechanism, inputs.units, inputs.t_ns, settings)


def _rewrite(case: Case, path: Path, edit: Any) -> Path:
    """The case's sketch with absolute paths, edited by ``edit(data)``, written to path."""
    data = yaml.safe_load(case.sketch.read_text())
    data["logs"] = {u: str(case.sketch.parent / p) for u, p in data["logs"].items()}
    data["reference"] = str(case.sketch.parent / data["reference"])
    edit(data)
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def _pivot(amplitude_rad: float, noise_m_s2: float) -> tuple[Side, Side, np.ndarray]:
    """A body turning about a fixed point (20 s at 50 Hz): the ground side, the body's
    side (rates from the rotation, specific force f = Rᵀ(−g) − Γ_ω(u) plus white noise)
    and the true u, m."""
    rng = np.random.default_rng(0)
    dt = 0.02
    t = np.arange(0.0, 20.0, dt)
    r = amplitude_rad * np.stack(
        [np.sin(0.7 * t + 0.3), 0.8 * np.sin(1.1 * t), 0.6 * np.cos(0.5 * t)], axis=1
    )
    rot = Rotation.from_rotvec(r).as_matrix()
    w = np.einsum("kji,kjl->kil", rot, np.gradient(rot, dt, axis=0))  # Rᵀ Ṙ = [ω]×
    omega = np.stack([w[:, 2, 1], w[:, 0, 2], w[:, 1, 0]], axis=1)
    domega = np.gradient(omega, dt, axis=0)
    g = np.array([0.0, 0.0, -9.81])
    u = np.array([0.05, -0.30, 0.10])
    force = np.einsum("kji,j->ki", rot, -g) - _gamma(omega, domega, u)
    force = force + noise_m_s2 * rng.normal(size=force.shape)
    n = t.size
    ground = Side(np.zeros((n, 3)), np.zeros((n, 3)), np.tile(-g, (n, 1)), ground=True)
    return ground, Side(omega, domega, force), u


@pytest.mark.parametrize(
    ("amplitude_rad", "offset_m"),
    [(0.3, np.array([0.04, 0.03, -0.02])), (2.0, np.array([0.2, -0.15, 0.2]))],
    ids=["weakly-located", "located-far-guess"],
)
def test_the_guess_combines_with_the_data_as_two_gaussians(
    amplitude_rad: float, offset_m: np.ndarray
) -> None:
    """Weakly located u (data σ 26-57 mm): the fit with the guess is the closed-form
    combination (C_d⁻¹ + I/σ²)⁻¹ (C_d⁻¹ u_d + g/σ²) of the fit without one and the
    guess. Located u (σ of millimetres) with a guess 0.3 m off: u as without a guess."""
    ground, body, u_true = _pivot(amplitude_rad, 0.05)
    windows = [(0, body.omega.shape[0])]
    free = fit_spherical(
        ground, body, windows, u_parent0=None, u_child0=np.zeros(3), gravity_norm=9.81
    )
    sigma = 0.05
    guess = u_true + offset_m
    prior = VectorPrior(child_mean=guess, child_sigma=sigma, child_guess=True)
    fit = fit_spherical(
        ground,
        body,
        windows,
        u_parent0=None,
        u_child0=np.zeros(3),
        gravity_norm=9.81,
        vector_prior=prior,
    )
    c_data = free.cov["u_child"]
    info = np.linalg.inv(c_data)
    c_post = np.linalg.inv(info + np.eye(3) / sigma**2)
    expected = c_post @ (info @ free.u_child + guess / sigma**2)
    pull = float(np.linalg.norm(expected - free.u_child))
    assert np.linalg.norm(fit.u_child - expected) < 0.25 * pull + 5e-4, (fit.u_child, expected)
    np.testing.assert_allclose(np.diag(fit.cov["u_child"]), np.diag(c_post), rtol=0.1)
    # the data's covariance (what decides "identifiable") does not see the guess
    np.testing.assert_allclose(np.diag(fit.cov_data["u_child"]), np.diag(c_data), rtol=0.05)
    if amplitude_rad > 1.0:  # located: the far guess moves u by well under a millimetre
        assert float(np.sqrt(np.diag(c_data)).max()) < 0.005
        assert np.linalg.norm(fit.u_child - free.u_child) < 5e-4
        assert np.linalg.norm(fit.u_child - u_true) < 0.005
    else:  # weakly located: the guess decides a good part
        assert float(np.sqrt(np.diag(c_data)).min()) > 0.01
        assert pull > 0.005


@pytest.fixture(scope="module")
def blind(tmp_path_factory: pytest.TempPathFactory) -> tuple[Case, IdentifyResult]:
    noise = np.random.default_rng(7)

    def noisy(unit: str, t_s: Any, gyro: Any, accel: Any) -> tuple[Any, Any]:
        return gyro, accel + 1.0 * noise.normal(size=accel.shape)

    case = make_case(tmp_path_factory.mktemp("blind"), edit_logs=noisy, **BLIND)
    return case, _run(case.sketch, IdentifySettings(vector_guess_sigma_m=SIGMA_M))


def test_blind_u_sits_at_the_guess_with_the_guess_sigma(
    blind: tuple[Case, IdentifyResult],
) -> None:
    case, result = blind
    sketch = load_sketch(case.sketch)
    assert result.vector_guess_sigma_m == SIGMA_M
    for name, joint in result.joints.items():
        assert joint.identified and not joint.vectors_identified
        assert joint.vectors_at_guesses  # estimate holds them there
        assert joint.excitation["vectors_data_sigma_m"] > 0.05  # the data alone: blind
        assert any("the sketch's guesses are kept" in w for w in joint.warnings)
        for unit, u in joint.vectors_m.items():
            np.testing.assert_allclose(u, sketch.joints[name].vectors_m[unit], atol=1e-12)
            # the guess's σ, not the weak prior's 0.5 m nor the data's
            axis = joint.axis_units[unit]
            sigma = joint.vector_sigmas_m[unit]
            assert float(sigma.max()) == pytest.approx(SIGMA_M, rel=0.01)
            across = float(np.sum(sigma**2)) - float((sigma**2) @ (axis**2))
            assert across >= 0.9 * SIGMA_M**2, (name, unit, sigma)


def test_a_moved_guess_moves_a_blind_u_and_the_sketch_key_sets_sigma(
    blind: tuple[Case, IdentifyResult], tmp_path: Path
) -> None:
    """rod1's guesses moved by d, rod2's left out: rod1's blind u follow the guess (the
    guess is what decides them) with the σ of the sketch's
    ``identify.vector_guess_sigma_m`` (no option given); rod2's u of the elbow are the
    fit's with the weak prior's 0.5 m σ."""
    case, before = blind
    d = np.array([0.06, -0.04, 0.05])

    def move(data: dict[str, Any]) -> None:
        for joint in data["joints"].values():
            joint["vectors"] = {
                u: (np.asarray(v) + d).tolist()
                for u, v in joint["vectors"].items()
                if u in ("imu0", "imu1")
            }
        data["identify"] = {VECTOR_GUESS_SIGMA_KEY: 1.5 * SIGMA_M}

    after = _run(_rewrite(case, tmp_path / "moved.yaml", move))
    assert after.vector_guess_sigma_m == 1.5 * SIGMA_M
    for name, joint in after.joints.items():
        assert not joint.vectors_identified
        for unit in ("imu0", "imu1"):
            u = joint.vectors_m[unit]
            np.testing.assert_allclose(u - before.joints[name].vectors_m[unit], d, atol=1e-9)
            sigma = float(joint.vector_sigmas_m[unit].max())
            assert sigma == pytest.approx(1.5 * SIGMA_M, rel=0.01)
    elbow = after.joints["elbow"]
    for unit in ("imu2", "imu3"):
        assert float(elbow.vector_sigmas_m[unit].max()) > 0.4
    assert any("guesses of rod1 are kept" in w for w in elbow.warnings)
    assert any("the sketch's guesses are kept" in w for w in after.joints["base"].warnings)


def test_a_wrong_guess_does_not_pull_a_located_u(tmp_path: Path) -> None:
    """The motion locates u: a guess 0.3 m off gives the same u (to 0.5 mm) as no guess
    at all, both within the 5 mm target of the truth."""
    case = make_case(tmp_path / "case", orientation_error_deg=10.0, **EXCITED)
    rng = np.random.default_rng(3)

    def far(data: dict[str, Any]) -> None:
        for joint in data["joints"].values():
            for unit, v in joint["vectors"].items():
                step = rng.normal(size=3)
                joint["vectors"][unit] = (
                    np.asarray(v) + 0.3 * step / np.linalg.norm(step)
                ).tolist()

    def none(data: dict[str, Any]) -> None:
        for joint in data["joints"].values():
            joint.pop("vectors")

    settings = IdentifySettings(unit_frame_sigma_deg=0.0)
    wrong = _run(_rewrite(case, tmp_path / "far.yaml", far), settings)
    free = _run(_rewrite(case, tmp_path / "none.yaml", none), settings)
    for name, joint in wrong.joints.items():
        assert joint.vectors_identified and free.joints[name].vectors_identified
        assert not joint.vectors_at_guesses  # located: estimated, not held
        for unit, u in joint.vectors_m.items():
            axis = case.axes[name][unit]
            truth = perpendicular(case.vectors[name][unit], axis)
            assert np.linalg.norm(perpendicular(u, axis) - truth) < 0.005, (name, unit)
            du = perpendicular(u - free.joints[name].vectors_m[unit], axis)
            assert np.linalg.norm(du) < 0.0005, (name, unit, du)


def test_a_bad_guess_sigma_is_refused_naming_the_key(
    blind: tuple[Case, IdentifyResult], tmp_path: Path
) -> None:
    case, _ = blind

    def bad(data: dict[str, Any]) -> None:
        data["identify"] = {VECTOR_GUESS_SIGMA_KEY: -0.05}

    sketch = _rewrite(case, tmp_path / "bad.yaml", bad)
    out = tmp_path / "m.yaml"
    result = CliRunner().invoke(cli, ["identify", str(sketch), "-o", str(out)])
    assert result.exit_code == 1
    assert f"identify.{VECTOR_GUESS_SIGMA_KEY}" in result.output and "bad.yaml" in result.output
    assert "Traceback" not in result.output and not out.exists()
    result = CliRunner().invoke(
        cli, ["identify", str(sketch), "-o", str(out), "--vector-guess-sigma-m", "0"]
    )
    assert result.exit_code == 2 and "--vector-guess-sigma-m" in result.output
    assert not out.exists()
