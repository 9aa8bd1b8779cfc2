"""Per-vector initial σ of u from ``imucal identify``'s ``identify:`` mapping (#14.1).

A mechanism file written by identify carries, per joint, the 1σ of every u
(``identify.joints.<joint>.vector_sigmas_m``); estimate starts each of those u with its
own σ, a hand-written file keeps ``sigma_vector_initial_m`` for all. The checks are
against the closed form of the rule (σ = √(Σσ_i² / d), floored at 1 mm) and against the
model built without the mapping: only the covariance of the named vectors changes (their
δξ, and the positions and velocities that follow from u through the placement).
Data: the 3 s slice of the TCMA pendulum (``tests/data/tcma``, see its README).
"""

from __future__ import annotations

import math
from dataclasses import replace
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from commands.main import cli
from imucal.errors import EstimationError
from imucal.estimation.inputs import FilterInputs, filter_settings, load_inputs
from imucal.estimation.model import (
    MIN_IDENTIFIED_VECTOR_SIGMA_M,
    FilterModel,
    build_model,
    vector_prior_sigmas,
)
from imucal.estimation.settings import FilterSettings
from imucal.kinematics.mechanism import Mechanism, load_mechanism

DATA = Path(__file__).parent / "data" / "tcma" / "pend4"

#: identify's per-unit σ (m, unit frame, along-axis part excluded) for two vectors of j2
J2_SIGMAS = {"middle_imu": [0.004, 0.003, 0.0001], "upper_imu": [0.0002, 0.0001, 0.0]}


@lru_cache(maxsize=1)
def pendulum() -> tuple[Mechanism, FilterInputs]:
    mechanism = load_mechanism(DATA / "mechanism.yaml")
    return mechanism, load_inputs(mechanism)


def identified(joints: dict[str, Any]) -> Mechanism:
    """The slice's mechanism with an ``identify:`` mapping as identify writes it."""
    return replace(pendulum()[0], identify={"stretch_s": [0.0, 3.0], "joints": joints})


def model(mechanism: Mechanism, **changes: Any) -> FilterModel:
    inputs = pendulum()[1]
    settings = replace(filter_settings(mechanism.filter, {}), **changes)
    return build_model(mechanism, inputs.units, inputs.t_ns, settings)


def xi_columns(built: FilterModel, joint: str, unit: str) -> np.ndarray:
    layout = built.layout
    for i, spec in enumerate(layout.vectors):
        if (spec.joint, spec.unit) == (joint, unit):
            return layout.u_index[i][: spec.estimated_dims]
    raise AssertionError(f"no vector {joint}/{unit}")


def test_hand_written_file_keeps_one_sigma() -> None:
    built = model(pendulum()[0])
    sigma = FilterSettings().sigma_vector_initial_m
    for joint, units in built.start["vector_sigma_m"].items():
        for unit, value in units.items():
            assert value == sigma
            assert built.start["vector_sigma_source"][joint][unit] == (
                "filter.sigma_vector_initial_m"
            )
            cols = xi_columns(built, joint, unit)
            assert np.allclose(np.diag(built.initial_covariance)[cols], sigma**2)
    assert built.vector_range_m == pytest.approx(3.0 * sigma)


def test_identify_sigmas_change_exactly_those_states() -> None:
    plain = model(pendulum()[0])
    built = model(identified({"j2": {"identified": True, "vector_sigmas_m": J2_SIGMAS}}))
    # the closed form of the rule: isotropic ⊥ the axis with identify's total variance
    expected = {
        "middle_imu": math.sqrt((0.004**2 + 0.003**2 + 0.0001**2) / 2),
        "upper_imu": MIN_IDENTIFIED_VECTOR_SIGMA_M,  # 0.16 mm: floored
    }
    changed: list[int] = []
    for unit, sigma in expected.items():
        assert built.start["vector_sigma_m"]["j2"][unit] == pytest.approx(sigma)
        assert built.start["vector_sigma_source"]["j2"][unit] == "identify"
        cols = xi_columns(built, "j2", unit)
        block = built.initial_covariance[np.ix_(cols, cols)]
        assert np.allclose(block, sigma**2 * np.eye(cols.size), rtol=1e-12, atol=0)
        changed += cols.tolist()
    for joint in ("j1", "j3"):
        for source in built.start["vector_sigma_source"][joint].values():
            assert source == "filter.sigma_vector_initial_m"
    # only those δξ and what follows from u through the placement (r, v) differ
    delta = built.initial_covariance - plain.initial_covariance
    layout = built.layout
    may_change = np.zeros(layout.size, dtype=bool)
    may_change[changed] = True
    may_change[layout.r.ravel()] = True
    may_change[layout.v.ravel()] = True
    assert np.all(delta[~may_change] == 0.0)
    assert np.all(delta[:, ~may_change] == 0.0)
    assert np.any(delta[np.ix_(changed, changed)] != 0.0)
    # a change of the prior of two 2-D vectors: rank at most 4
    assert np.linalg.matrix_rank(delta, tol=1e-12) <= 4
    # and only the δξ covariance: the nominal state is the same
    assert np.array_equal(built.initial_state.u, plain.initial_state.u)
    # one bound for all u: three of the widest initial σ (here the file's 25 mm)
    assert built.vector_range_m == pytest.approx(3.0 * FilterSettings().sigma_vector_initial_m)


def test_range_follows_the_widest_identified_sigma() -> None:
    joints = {
        name: {
            "identified": True,
            "vector_sigmas_m": {unit: [0.002, 0.002, 0.0] for unit in units},
        }
        for name, units in (
            ("j1", ["upper_imu"]),
            ("j2", ["upper_imu", "middle_imu"]),
            ("j3", ["middle_imu", "lower_imu"]),
        )
    }
    joints["j3"]["vector_sigmas_m"]["lower_imu"] = [0.006, 0.008, 0.0]
    built = model(identified(joints))
    assert built.vector_range_m == pytest.approx(3.0 * math.sqrt((0.006**2 + 0.008**2) / 2))
    assert built.start["vector_range_m"] == pytest.approx(built.vector_range_m)


@pytest.mark.parametrize(
    "entry",
    [
        {"identified": False, "vector_sigmas_m": J2_SIGMAS},  # the sketch's guesses kept
        {"identified": True},  # no σ written (u not fitted)
    ],
)
def test_unidentified_joints_keep_the_single_sigma(entry: dict[str, Any]) -> None:
    built = model(identified({"j2": entry}))
    assert set(built.start["vector_sigma_source"]["j2"].values()) == {
        "filter.sigma_vector_initial_m"
    }


def test_switched_off_and_kf2_keep_the_single_sigma() -> None:
    mechanism = identified({"j2": {"identified": True, "vector_sigmas_m": J2_SIGMAS}})
    plain = model(pendulum()[0])
    off = model(mechanism, vector_sigmas_from_identify=False)
    assert np.array_equal(off.initial_covariance, plain.initial_covariance)
    kf2 = model(mechanism, estimate_vectors=False)
    assert set(kf2.start["vector_sigma_source"]["j2"].values()) == {"filter.sigma_vector_initial_m"}
    assert kf2.vector_range_m == 0.0


@pytest.mark.parametrize("bad", [[0.001, 0.002], [0.001, -0.002, 0.0], "wide", [0.1, None, 0.1]])
def test_malformed_sigma_is_named(bad: Any) -> None:
    mechanism = identified({"j2": {"identified": True, "vector_sigmas_m": {"middle_imu": bad}}})
    layout = model(pendulum()[0]).layout
    with pytest.raises(EstimationError, match=r"identify\.joints\.j2\.vector_sigmas_m\.middle_imu"):
        vector_prior_sigmas(mechanism, layout, FilterSettings())


def _identified_file(tmp_path: Path) -> Path:
    """The slice's mechanism file with an identify: mapping, logs by absolute path."""
    data = yaml.safe_load((DATA / "mechanism.yaml").read_text())
    data["logs"] = {unit: str(DATA / path) for unit, path in data["logs"].items()}
    data["reference"] = str(DATA / data["reference"])
    data["identify"] = {
        "stretch_s": [0.0, 3.0],
        "joints": {"j2": {"identified": True, "vector_sigmas_m": J2_SIGMAS}},
    }
    path = tmp_path / "mechanism.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def test_summary_says_where_each_sigma_came_from(cli_runner: Any, tmp_path: Path) -> None:
    mechanism_file = _identified_file(tmp_path)
    out = tmp_path / "identified"
    res = cli_runner.invoke(cli, ["estimate", str(mechanism_file), "-o", str(out)])
    assert res.exit_code == 0, res.stderr
    start = yaml.safe_load((out / "summary.yaml").read_text())["start"]
    assert "initial sigma of 2 of 5 u from identify" in res.output
    assert start["vector_sigma_source"]["j2"] == {"upper_imu": "identify", "middle_imu": "identify"}
    assert start["vector_sigma_source"]["j1"]["upper_imu"] == "filter.sigma_vector_initial_m"
    assert start["vector_sigma_m"]["j2"]["middle_imu"] == pytest.approx(
        math.sqrt((0.004**2 + 0.003**2 + 0.0001**2) / 2)
    )
    # an explicit σ on the command line is for every u
    out = tmp_path / "given"
    res = cli_runner.invoke(
        cli,
        ["estimate", str(mechanism_file), "-o", str(out), "--sigma-vector-initial-m", "0.01"],
    )
    assert res.exit_code == 0, res.stderr
    assert "from identify" not in res.output
    summary = yaml.safe_load((out / "summary.yaml").read_text())
    start = summary["start"]
    for units in start["vector_sigma_m"].values():
        assert set(units.values()) == {0.01}
    assert start["vector_range_m"] == pytest.approx(0.03)
    adaptation = summary["noise_adaptation"]
    assert adaptation["vector_range"]["bound_m"] == pytest.approx(0.03)
    assert set(adaptation["vector_sigma_misfit_m"]) == {"j1", "j2", "j3"}


def test_matched_misfit_enters_the_u_sigma() -> None:
    """σ² of an estimated u component = the filter's (correlation-scaled, range-capped)
    + the median variance matching added to its joint's position rows."""
    from imucal.estimation.run import run_filter

    mechanism, inputs = pendulum()
    settings = filter_settings(mechanism.filter, {})
    final: list[np.ndarray] = []
    result = run_filter(
        mechanism,
        inputs.units,
        inputs.t_ns,
        settings,
        covariance_observer=lambda k, p: final.append(p) if k == inputs.t_ns.size - 1 else None,
    )
    built = model(mechanism)
    names = built.observations.group_names
    added = {j: np.asarray(result.noise_added_sigma[f"joint {j} position"]) for j in ("j2", "j3")}
    for joint, sigma in added.items():
        assert result.vector_sigma_misfit_m[joint] == pytest.approx(
            math.sqrt(float(np.median(sigma**2))), rel=1e-12
        )
        assert f"joint {joint} position" in names
    assert max(result.vector_sigma_misfit_m.values()) > 1e-3  # the slice's R was matched
    factor, bound = result.vector_sigma_factor, built.vector_range_m
    layout = built.layout
    for i, spec in enumerate(layout.vectors):
        basis = layout.u_basis[i][:, :2]
        idx = layout.u_index[i][:2]
        cov = basis @ final[0][np.ix_(idx, idx)] @ basis.T
        scaled = cov * factor**2
        top = np.maximum(np.diag(cov), bound**2 / 3.0)
        ratio = np.sqrt(np.minimum(np.diag(scaled), top) / np.diag(scaled))
        expected = scaled * np.outer(ratio, ratio)
        expected += result.vector_sigma_misfit_m[spec.joint] ** 2 * (basis @ basis.T)
        assert spec.axis_unit is not None
        expected += FilterSettings().sigma_vector_initial_m ** 2 * np.outer(
            spec.axis_unit, spec.axis_unit
        )
        assert np.allclose(
            result.vector_sigma_m[spec.joint][spec.unit], np.sqrt(np.diag(expected)), rtol=1e-9
        )


def test_spherical_and_fixed_joints() -> None:
    """d = 3 for a spherical joint; a fixed joint's u are held: no σ of their own."""
    from test_estimation_filter_jacobians import rest_inputs, tree_mechanism

    from imucal.kinematics.mechanism import parse_mechanism

    data = tree_mechanism()
    data["identify"] = {
        "joints": {
            "wrist": {"identified": True, "vector_sigmas_m": {"h1": [0.003, 0.004, 0.012]}},
            "grip": {"identified": True, "vector_sigmas_m": {"t0": [0.002, 0.002, 0.002]}},
            "shoulder": {"identified": True, "vector_sigmas_m": {"a1": [0.006, 0.0, 0.008]}},
        }
    }
    mech = parse_mechanism(data, base_dir=Path("/nonexistent"))
    inputs = rest_inputs(mech.units(), {}, no_gyro=())
    t_ns = np.arange(400, dtype=np.int64) * 10_000_000
    # at rest nothing locates u: estimated anyway, the test is about their prior σ
    built = build_model(mech, inputs, t_ns, FilterSettings(hold_unlocated_vectors=False))
    sigma = built.start["vector_sigma_m"]
    source = built.start["vector_sigma_source"]
    assert sigma["wrist"]["h1"] == pytest.approx(math.sqrt((0.003**2 + 0.004**2 + 0.012**2) / 3))
    assert sigma["shoulder"]["a1"] == pytest.approx(math.sqrt((0.006**2 + 0.008**2) / 2))
    assert source["grip"]["t0"] == "filter.sigma_vector_initial_m"
    assert source["wrist"]["h0"] == "filter.sigma_vector_initial_m"
    cols = xi_columns(built, "wrist", "h1")
    assert cols.size == 3
    assert np.allclose(np.diag(built.initial_covariance)[cols], sigma["wrist"]["h1"] ** 2)
