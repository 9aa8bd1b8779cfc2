"""u that ``imucal identify`` could not locate and wrote at the sketch's guesses
(``identify.joints.<joint>.vectors_at_guesses: true``) are held there by estimate (#14).

The checks are against the model built without the flag (only that joint's δξ go, every
other state is untouched), against identify's σ in closed form (√(Σσ_i² / 2) ⊥ a
revolute axis), and on a run: the held u end exactly where they started, the estimated
ones move; ``--estimate-guessed-vectors`` / ``hold_vectors_at_guesses: false`` estimates
them again. Data: the 3 s slice of the TCMA pendulum (``tests/data/tcma``).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from commands.main import cli
from imucal.estimation.model import guess_held_joints
from imucal.estimation.run import run_filter
from imucal.estimation.settings import FilterSettings
from tests.test_estimate_vector_sigmas import J2_SIGMAS, identified, model, pendulum

BLIND = {"identified": True, "vectors_identified": False, "vector_sigmas_m": J2_SIGMAS}


def _held(**extra: Any) -> dict[str, Any]:
    return {"j2": {**BLIND, "vectors_at_guesses": True, **extra}}


def test_held_joint_loses_exactly_its_states() -> None:
    plain = model(identified({"j2": BLIND}))
    held = model(identified(_held()))
    dims = {(v.joint, v.unit): v.estimated_dims for v in held.layout.vectors}
    before = {(v.joint, v.unit): v.estimated_dims for v in plain.layout.vectors}
    for key, d in dims.items():
        assert d == (0 if key[0] == "j2" else before[key]), key
    assert held.layout.size == plain.layout.size - 2 * sum(1 for k in dims if k[0] == "j2")
    # attitudes and biases untouched (positions and velocities follow u through the
    # placement, so their σ lose the held u's part)
    lay = held.layout
    keep = np.concatenate([lay.theta.ravel(), lay.bg.ravel(), lay.ba.ravel()])
    np.testing.assert_array_equal(
        held.initial_covariance[np.ix_(keep, keep)], plain.initial_covariance[np.ix_(keep, keep)]
    )
    assert any("joint j2: identify could not locate" in note for note in held.notes)
    sources = held.start["vector_sigma_source"]["j2"]
    assert set(sources.values()) == {"identify, held at the sketch's guess"}
    for unit, values in J2_SIGMAS.items():
        expected = max(math.sqrt(sum(v * v for v in values) / 2), 1e-3)
        assert held.start["vector_sigma_m"]["j2"][unit] == pytest.approx(expected)


@pytest.mark.parametrize(
    "entry",
    [
        {**BLIND, "vectors_at_guesses": False},
        {**BLIND, "vectors_identified": True, "vectors_at_guesses": True},  # contradictory
        {**BLIND},
    ],
)
def test_only_a_blind_joint_at_its_guesses_is_held(entry: dict[str, Any]) -> None:
    mechanism = identified({"j2": entry})
    assert guess_held_joints(mechanism, FilterSettings()) == frozenset()


def test_switched_off_and_kf2_hold_nothing_more() -> None:
    mechanism = identified(_held())
    assert guess_held_joints(mechanism, FilterSettings()) == {"j2"}
    assert guess_held_joints(mechanism, FilterSettings(hold_vectors_at_guesses=False)) == set()
    assert guess_held_joints(mechanism, FilterSettings(estimate_vectors=False)) == set()


def test_held_u_stay_at_the_guess_and_report_identifys_sigma() -> None:
    mechanism = identified(_held())
    inputs = pendulum()[1]
    held = run_filter(mechanism, inputs.units, inputs.t_ns, FilterSettings())
    free = run_filter(
        mechanism, inputs.units, inputs.t_ns, FilterSettings(hold_vectors_at_guesses=False)
    )
    for unit, values in J2_SIGMAS.items():
        guess = np.asarray(mechanism.joints["j2"].vectors_m[unit])
        np.testing.assert_array_equal(held.vectors_m["j2"][unit][-1], guess)
        assert np.linalg.norm(free.vectors_m["j2"][unit][-1] - guess) > 1e-4
        expected = max(math.sqrt(sum(v * v for v in values) / 2), 1e-3)
        np.testing.assert_allclose(held.vector_sigma_m["j2"][unit], expected, rtol=1e-12)
    # the other joints are still estimated
    moved = held.vectors_m["j3"]["lower_imu"]
    assert np.linalg.norm(moved[-1] - moved[0]) > 1e-4


def test_the_option_estimates_them(cli_runner: Any, tmp_path: Path) -> None:
    source = Path(__file__).parent / "data" / "tcma" / "pend4"
    data = yaml.safe_load((source / "mechanism.yaml").read_text())
    data["logs"] = {u: str(source / p) for u, p in data["logs"].items()}
    data.pop("reference", None)
    data["identify"] = {"stretch_s": [0.0, 3.0], "joints": _held()}
    path = tmp_path / "mechanism.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    summaries = {}
    for name, extra in (("held", []), ("free", ["--estimate-guessed-vectors"])):
        res = cli_runner.invoke(cli, ["estimate", str(path), "-o", str(tmp_path / name), *extra])
        assert res.exit_code == 0, res.output
        summaries[name] = yaml.safe_load((tmp_path / name / "summary.yaml").read_text())
    held_src = summaries["held"]["start"]["vector_sigma_source"]["j2"]
    free_src = summaries["free"]["start"]["vector_sigma_source"]["j2"]
    assert set(held_src.values()) == {"identify, held at the sketch's guess"}
    assert "identify, held at the sketch's guess" not in set(free_src.values())
