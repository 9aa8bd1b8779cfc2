"""imucal.mechanism/1 loading and validation: every error names its key."""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st
from mechanism_data import pendulum_data

from imucal.errors import MechanismError, SchemaError
from imucal.kinematics.mechanism import load_mechanism, parse_mechanism


def pendulum() -> dict[str, Any]:
    """The SPEC §5 example (the paper's 2-DoF pendulum)."""
    data = pendulum_data(
        elbow_vectors={
            "imu0": [0.0, -0.648, 0.0],
            "imu1": [0.0, -0.148, 0.0],
            "imu2": [0.0, 0.15, 0.0],
            "imu3": [0.0, 0.65, 0.0],
        },
        elbow_axis=[0.0, 0.0, 2.0],
        log_folder="run/",
    )
    return {
        "schema": "imucal.mechanism/1",
        **data,
        "reference": "run/encoders.csv",
        "noise": "noise/",
        "calibration": "calibration.yaml",
    }


def test_spec_example_loads_from_file(tmp_path: Path) -> None:
    path = tmp_path / "sub" / "mechanism.yaml"
    path.parent.mkdir()
    path.write_text(yaml.safe_dump(pendulum(), sort_keys=False))
    mech = load_mechanism(path)
    assert list(mech.bodies) == ["rod1", "rod2"]
    assert list(mech.joints) == ["base", "elbow"]
    assert mech.units() == ["imu0", "imu1", "imu2", "imu3"]
    assert mech.body_of("imu2") == "rod2"
    assert mech.logs["imu3"] == path.parent / "run" / "imu3.csv"
    assert mech.reference == path.parent / "run" / "encoders.csv"
    assert mech.noise == path.parent / "noise"
    assert mech.calibration == path.parent / "calibration.yaml"
    assert mech.source == path
    assert mech.filter == {}
    np.testing.assert_array_equal(mech.bodies["rod1"].offsets_m["imu0"], np.zeros(3))
    np.testing.assert_array_equal(mech.bodies["rod1"].offsets_m["imu1"], [0, -0.5, 0])
    elbow = mech.joints["elbow"]
    assert elbow.type == "revolute" and elbow.parent == "rod1" and elbow.child == "rod2"
    assert elbow.axis is not None
    np.testing.assert_allclose(elbow.axis, [0, 0, 1])  # normalised
    assert list(elbow.vectors_m) == ["imu0", "imu1", "imu2", "imu3"]
    np.testing.assert_array_equal(elbow.vectors_m["imu0"], [0, -0.648, 0])
    assert mech.bodies["rod1"].initial_orientation is None
    assert mech.parent_joint("rod2").name == "elbow"
    assert [j.name for j in mech.joints_of("rod1")] == ["base", "elbow"]


def test_wrong_schema_and_missing_file(tmp_path: Path) -> None:
    data = pendulum()
    data["schema"] = "imucal.noise/1"
    path = tmp_path / "m.yaml"
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(SchemaError, match=r"m\.yaml: schema: expected 'imucal\.mechanism/1'"):
        load_mechanism(path)
    with pytest.raises(SchemaError, match="no such file"):
        load_mechanism(tmp_path / "absent.yaml")


def test_absolute_paths_kept_and_optional_sections(tmp_path: Path) -> None:
    data = pendulum()
    data["logs"]["imu0"] = str(tmp_path / "elsewhere.csv")
    del data["reference"], data["noise"], data["calibration"]
    data["filter"] = {"adaptive": False}
    mech = parse_mechanism(data, base_dir=tmp_path / "base")
    assert mech.logs["imu0"] == tmp_path / "elsewhere.csv"
    assert mech.logs["imu1"] == tmp_path / "base" / "run" / "imu1.csv"
    assert mech.reference is None and mech.noise is None and mech.calibration is None
    assert mech.filter == {"adaptive": False}


def test_noise_mapping_per_unit(tmp_path: Path) -> None:
    data = pendulum()
    data["noise"] = {"imu0": "n/imu0.yaml", "imu2": "n/imu2.yaml"}
    mech = parse_mechanism(data, base_dir=tmp_path)
    assert mech.noise is None
    assert mech.noise_files == {"imu0": tmp_path / "n/imu0.yaml", "imu2": tmp_path / "n/imu2.yaml"}
    data["noise"] = {"imu9": "n/imu9.yaml"}
    with pytest.raises(MechanismError, match=r"noise\.imu9: unknown unit 'imu9'"):
        parse_mechanism(data)
    data["noise"] = 3
    with pytest.raises(SchemaError, match=r"noise: expected a path"):
        parse_mechanism(data)


def test_initial_orientation_normalised_and_bad_quaternion() -> None:
    data = pendulum()
    data["bodies"]["rod2"]["initial_orientation"] = [1.0002, 0.0, 0.0, 0.0]
    mech = parse_mechanism(data)
    q = mech.bodies["rod2"].initial_orientation
    assert q is not None
    np.testing.assert_allclose(q, [1, 0, 0, 0])
    data["bodies"]["rod2"]["initial_orientation"] = [0.0, 0.0, 0.0, 0.0]
    with pytest.raises(
        MechanismError, match=r"bodies\.rod2\.initial_orientation: expected a unit quaternion"
    ):
        parse_mechanism(data)
    data["bodies"]["rod2"]["initial_orientation"] = [1.0, 0.0, 0.0]
    with pytest.raises(
        SchemaError, match=r"bodies\.rod2\.initial_orientation: expected 4 numbers, got 3"
    ):
        parse_mechanism(data)


def _set(data: dict[str, Any], dotted: str, value: Any) -> None:
    *head, last = dotted.split(".")
    node = data
    for part in head:
        node = node[part]
    if value is _DELETE:
        del node[last]
    else:
        node[last] = value


_DELETE = object()

# (mutation key path, new value or _DELETE, error type, regex on the message)
CASES: list[tuple[str, Any, type[Exception], str]] = [
    ("gravity", _DELETE, SchemaError, r"gravity: missing"),
    ("gravity", [0, 0, 0], MechanismError, r"gravity: expected a non-zero vector"),
    ("gravity", [0, -1, 0], MechanismError, r"gravity: expected a vector of about 9.8 m/s\^2"),
    ("gravity", [0, -32.17, 0], MechanismError, r"got one of 32.17: a file in g or another"),
    ("gravity", [0, -1e308, 1e308], MechanismError, r"gravity: expected a vector of about"),
    ("gravity", [0, "x", 0], SchemaError, r"gravity: expected 3 numbers, item 1"),
    ("bodies", {}, SchemaError, r"bodies: expected at least one body"),
    ("bodies.ground", {"units": ["imu9"]}, MechanismError, r"bodies\.ground: 'ground' is"),
    ("bodies.rod1.units", [], SchemaError, r"bodies\.rod1\.units: expected a non-empty list"),
    ("bodies.rod1.units", ["imu0", "imu0"], MechanismError, r"units\[1\]: unit 'imu0' is listed"),
    (
        "bodies.rod2.units",
        ["imu2", "imu1"],
        MechanismError,
        r"bodies\.rod2\.units\[1\]: unit 'imu1' is already on body 'rod1'",
    ),
    ("bodies.rod1.colour", "red", SchemaError, r"bodies\.rod1\.colour: unknown body key"),
    ("bodies.rod1.offsets", _DELETE, SchemaError, r"bodies\.rod1\.offsets: missing"),
    ("bodies.rod1.offsets", {}, SchemaError, r"bodies\.rod1\.offsets\.imu1: missing"),
    (
        "bodies.rod1.offsets.imu3",
        [0, 0, 0],
        MechanismError,
        r"bodies\.rod1\.offsets\.imu3: unit 'imu3' is not on this body",
    ),
    (
        "bodies.rod1.offsets.imu0",
        [0, 0.1, 0],
        MechanismError,
        r"bodies\.rod1\.offsets\.imu0: the first unit defines the body frame",
    ),
    (
        "bodies.rod1.offsets.imu1",
        [0, 0.1],
        SchemaError,
        r"bodies\.rod1\.offsets\.imu1: expected 3 numbers, got 2",
    ),
    ("joints", {}, SchemaError, r"joints: expected at least one joint"),
    (
        "joints.elbow.type",
        "prismatic",
        MechanismError,
        r"joints\.elbow\.type: unknown joint type 'prismatic'",
    ),
    ("joints.elbow.type", _DELETE, SchemaError, r"joints\.elbow\.type: missing"),
    ("joints.elbow.parent", "rod7", MechanismError, r"joints\.elbow\.parent: no body 'rod7'"),
    ("joints.elbow.child", "rod7", MechanismError, r"joints\.elbow\.child: no body 'rod7'"),
    ("joints.elbow.child", "ground", MechanismError, r"joints\.elbow\.child: 'ground' cannot"),
    ("joints.elbow.child", "rod1", MechanismError, r"joints\.elbow\.child: a joint cannot"),
    ("joints.elbow.axis", _DELETE, MechanismError, r"joints\.elbow\.axis: missing; a revolute"),
    ("joints.elbow.axis", [0, 0, 0], MechanismError, r"joints\.elbow\.axis: expected a non-zero"),
    ("joints.elbow.axis", [0, 1], SchemaError, r"joints\.elbow\.axis: expected 3 numbers"),
    (
        "joints.elbow.vectors.imu3",
        _DELETE,
        MechanismError,
        r"joints\.elbow\.vectors\.imu3: missing; every unit",
    ),
    (
        "joints.base.vectors.imu2",
        [0, 0, 0],
        MechanismError,
        r"joints\.base\.vectors\.imu2: unit 'imu2' is not on body rod1",
    ),
    (
        "joints.elbow.vectors.imu9",
        [0, 0, 0],
        MechanismError,
        r"joints\.elbow\.vectors\.imu9: unit 'imu9' is not on body rod1 or rod2",
    ),
    (
        "joints.elbow.vectors.imu0",
        [0, float("nan"), 0],
        SchemaError,
        r"joints\.elbow\.vectors\.imu0: expected 3 numbers, item 1",
    ),
    ("joints.elbow.vectors", _DELETE, SchemaError, r"joints\.elbow\.vectors: missing"),
    ("joints.elbow.speed", 1, SchemaError, r"joints\.elbow\.speed: unknown joint key"),
    ("logs.imu3", _DELETE, MechanismError, r"logs\.imu3: missing; every unit on a body needs"),
    ("logs.imu7", "x.csv", MechanismError, r"logs\.imu7: unknown unit 'imu7'"),
    ("logs.imu0", 5, SchemaError, r"logs\.imu0: expected a string"),
    ("logs", _DELETE, SchemaError, r"logs: missing; expected a mapping"),
    ("reference", 3, SchemaError, r"reference: expected a string"),
    ("filter", [1], SchemaError, r"filter: expected a mapping"),
    ("calibraton", "c.yaml", SchemaError, r"calibraton: unknown top-level key"),
    ("schema", "imucal.mechanism/2", SchemaError, r"schema: expected 'imucal\.mechanism/1'"),
    (
        "bodies.rod1.units",
        ["imu0", "imu,1"],
        MechanismError,
        r"bodies\.rod1\.units\[1\]: invalid unit name 'imu,1'",
    ),
    ("bodies.rod 3", {"units": ["imu9"]}, MechanismError, r"bodies\.rod 3: invalid body name"),
    ("joints.el bow", {}, MechanismError, r"joints\.el bow: invalid joint name"),
]


@pytest.mark.parametrize(("key", "value", "error", "pattern"), CASES)
def test_validation_error_names_key(
    key: str, value: Any, error: type[Exception], pattern: str
) -> None:
    data = pendulum()
    _set(data, key, value)
    with pytest.raises(error, match=pattern) as info:
        parse_mechanism(data, path=Path("mech.yaml"))
    assert str(info.value).startswith("mech.yaml: ")


def test_spherical_and_fixed_joints_take_no_axis() -> None:
    data = pendulum()
    data["joints"]["elbow"]["type"] = "spherical"
    with pytest.raises(MechanismError, match=r"joints\.elbow\.axis: a spherical joint has no"):
        parse_mechanism(data)
    del data["joints"]["elbow"]["axis"]
    assert parse_mechanism(data).joints["elbow"].axis is None
    data["joints"]["elbow"]["type"] = "fixed"
    assert parse_mechanism(data).joints["elbow"].type == "fixed"


def test_body_not_connected_to_ground() -> None:
    data = pendulum()
    del data["joints"]["elbow"]
    with pytest.raises(MechanismError, match=r"bodies\.rod2: body is not connected to ground"):
        parse_mechanism(data)


def test_cycle_is_reported() -> None:
    data = pendulum()
    # rod1 <-> rod2 with no path to ground
    data["joints"]["base"]["parent"] = "rod2"
    data["joints"]["base"]["vectors"].update({"imu2": [0, 0, 0], "imu3": [0, 0, 0]})
    with pytest.raises(MechanismError, match=r"joints form a cycle \(rod1 -> rod2 -> rod1\)"):
        parse_mechanism(data)


def test_closed_loop_two_parents() -> None:
    data = pendulum()
    data["joints"]["extra"] = copy.deepcopy(data["joints"]["base"])
    data["joints"]["extra"]["child"] = "rod2"
    data["joints"]["extra"]["vectors"] = {"imu2": [0, 0, 0], "imu3": [0, 0, 0]}
    with pytest.raises(
        MechanismError, match=r"joints\.extra\.child: body 'rod2' is already the child of joint"
    ):
        parse_mechanism(data)


def test_accelerometer_only_single_unit_body_needs_no_offsets() -> None:
    data = pendulum()
    data["bodies"]["rod2"] = {"units": ["imu2"]}
    del data["joints"]["elbow"]["vectors"]["imu3"]
    del data["logs"]["imu3"]
    mech = parse_mechanism(data)
    assert mech.bodies["rod2"].units == ("imu2",)
    np.testing.assert_array_equal(mech.bodies["rod2"].offsets_m["imu2"], np.zeros(3))


@st.composite
def trees(draw: st.DrawFn) -> tuple[dict[str, Any], dict[str, str]]:
    """A random tree of bodies (each with 1-3 units), bodies listed in shuffled order."""
    n = draw(st.integers(1, 7))
    parents = [
        "ground" if i == 0 else draw(st.sampled_from(["ground"] + [f"b{j}" for j in range(i)]))
        for i in range(n)
    ]
    counts = [draw(st.integers(1, 3)) for _ in range(n)]
    units = {f"b{i}": [f"u{i}_{k}" for k in range(counts[i])] for i in range(n)}
    kinds = [draw(st.sampled_from(["revolute", "spherical", "fixed"])) for _ in range(n)]
    perm = draw(st.permutations(list(range(n))))
    bodies = {
        f"b{i}": {
            "units": units[f"b{i}"],
            "offsets": {u: [0.0, -0.1 * k, 0.0] for k, u in enumerate(units[f"b{i}"]) if k},
        }
        for i in perm
    }
    joints: dict[str, Any] = {}
    for i in draw(st.permutations(list(range(n)))):
        on = (units[parents[i]] if parents[i] != "ground" else []) + units[f"b{i}"]
        joint: dict[str, Any] = {
            "type": kinds[i],
            "parent": parents[i],
            "child": f"b{i}",
            "vectors": {u: [0.0, 0.1, 0.0] for u in on},
        }
        if kinds[i] == "revolute":
            joint["axis"] = [0.0, 0.0, 1.0]
        joints[f"j{i}"] = joint
    data = {
        "gravity": [0.0, -9.81, 0.0],
        "bodies": bodies,
        "joints": joints,
        "logs": {u: f"{u}.csv" for us in units.values() for u in us},
    }
    return data, {f"b{i}": parents[i] for i in range(n)}


@settings(max_examples=60, deadline=None)
@given(trees())
def test_any_tree_loads_parents_first(case: tuple[dict[str, Any], dict[str, str]]) -> None:
    data, parent_of = case
    mech = parse_mechanism(data)
    order = list(mech.bodies)
    assert sorted(order) == sorted(parent_of)
    for body, parent in parent_of.items():
        if parent != "ground":
            assert order.index(parent) < order.index(body)
        assert mech.parent_joint(body).parent == parent
    assert list(mech.joints) == list(data["joints"])
    assert sorted(mech.units()) == sorted(data["logs"])
    for unit in mech.units():
        assert unit in mech.bodies[mech.body_of(unit)].units


@settings(max_examples=40, deadline=None)
@given(trees(), st.data())
def test_any_detached_body_is_reported(
    case: tuple[dict[str, Any], dict[str, str]], data_strategy: st.DataObject
) -> None:
    data, parent_of = case
    body = data_strategy.draw(st.sampled_from(sorted(parent_of)))
    joint = next(name for name, j in data["joints"].items() if j["child"] == body)
    del data["joints"][joint]
    if not data["joints"]:
        with pytest.raises(SchemaError, match="expected at least one joint"):
            parse_mechanism(data)
        return
    with pytest.raises(MechanismError, match=r"not connected to ground"):
        parse_mechanism(data)
