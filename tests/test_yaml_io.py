"""imucal's YAML files: schema check, numpy conversion, key-path errors, atomic writes."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import imucal.io.yamlfile as yamlfile
from imucal.errors import OutputExistsError, SchemaError
from imucal.io.yamlfile import Section, as_vector, read_yaml, to_builtin, write_yaml

MECHANISM: dict[str, Any] = {
    "schema": "imucal.mechanism/1",
    "gravity": [0.0, -9.80665, 0.0],
    "joints": {
        "elbow": {
            "type": "revolute",
            "axis": [0, 0, 1],
            "vectors": {"imu2": [0.0, 0.15, 0.0], "imu3": [0.0, 0.65]},
        }
    },
    "units": {"imu0": {"matrix": [[1, 0, 0], [0, 1, 0], [0, 0]], "scale": True}},
}


def test_key_path_error_for_a_short_vector(tmp_path: Path) -> None:
    path = tmp_path / "mechanism.yaml"
    write_yaml(path, MECHANISM)
    data = read_yaml(path, schema="imucal.mechanism/1")
    top = Section(data, path)
    vectors = top.section("joints").section("elbow").section("vectors")  # type: ignore[union-attr]
    assert vectors is not None
    np.testing.assert_array_equal(vectors.vector("imu2"), [0.0, 0.15, 0.0])
    with pytest.raises(SchemaError) as info:
        vectors.vector("imu3")
    assert str(info.value) == f"{path}: joints.elbow.vectors.imu3: expected 3 numbers, got 2"
    assert info.value.key == "joints.elbow.vectors.imu3"
    assert info.value.path == path


def test_section_errors_name_their_keys(tmp_path: Path) -> None:
    path = tmp_path / "m.yaml"
    top = Section(MECHANISM, path)
    joint = top.section("joints").section("elbow")  # type: ignore[union-attr]
    assert joint is not None
    assert joint.string("type") == "revolute"
    np.testing.assert_array_equal(joint.vector("axis"), [0.0, 0.0, 1.0])
    cases = [
        (lambda: top.section("bodies"), "bodies: missing; expected a mapping"),
        (lambda: top.section("gravity"), "gravity: expected a mapping, got list"),
        (lambda: joint.number("type"), "joints.elbow.type: expected a number, got 'revolute'"),
        (lambda: joint.string("axis"), "joints.elbow.axis: expected a string"),
        (lambda: joint.get("parent", required=True), "joints.elbow.parent: missing"),
        (
            lambda: top.section("units").section("imu0").matrix("matrix"),  # type: ignore[union-attr]
            "units.imu0.matrix[2]: expected 3 numbers, got 2",
        ),
        (
            lambda: top.section("units").section("imu0").number("scale"),  # type: ignore[union-attr]
            "units.imu0.scale: expected a number, got True",
        ),
        (lambda: top.vector("joints"), "joints: expected 3 numbers, got {"),
    ]
    for call, message in cases:
        with pytest.raises(SchemaError) as info:
            call()
        assert str(info.value).startswith(f"{path}: {message}"), str(info.value)
    assert top.section("bodies", required=False) is None
    assert top.number("rate", 100.0) == 100.0
    with pytest.raises(SchemaError, match="positive"):
        Section({"rate": -1.0}, None).number("rate", positive=True)
    with pytest.raises(SchemaError, match=r"item 1 is nan"):
        as_vector([1.0, math.nan, 2.0], 3, "a.b", None)
    with pytest.raises(SchemaError, match=r"item 0 is '1'"):
        as_vector(["1", 2, 3], 3, "a.b", None)


@pytest.mark.parametrize(
    ("found", "ok"),
    [
        ("imucal.noise/1", True),
        ("imucal.noise/1.3", True),
        ("imucal.noise/2", False),
        ("imucal.calibration/1", False),
        ("imucal.noise", False),
    ],
)
def test_schema_kind_and_major_version(tmp_path: Path, found: str, ok: bool) -> None:
    path = tmp_path / "n.yaml"
    write_yaml(path, {"schema": found, "unit": "imu0"})
    if ok:
        assert read_yaml(path, schema="imucal.noise/1")["unit"] == "imu0"
    else:
        with pytest.raises(SchemaError, match=f"schema: expected 'imucal.noise/1', got '{found}'"):
            read_yaml(path, schema="imucal.noise/1")


def test_read_errors(tmp_path: Path) -> None:
    with pytest.raises(SchemaError, match="no such file"):
        read_yaml(tmp_path / "none.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("schema: imucal.noise/1\nunit: [imu0\nx: 1\n")
    with pytest.raises(SchemaError, match="not valid YAML") as info:
        read_yaml(bad)
    assert info.value.line is not None and info.value.line >= 2
    bad.write_text("- 1\n- 2\n")
    with pytest.raises(SchemaError, match="mapping at the top level"):
        read_yaml(bad)
    bad.write_text("unit: imu0\n")
    with pytest.raises(SchemaError, match=r"schema: missing; expected 'imucal\.noise/1'"):
        read_yaml(bad, schema="imucal.noise/1")


def test_numpy_values_are_converted(tmp_path: Path) -> None:
    data = {
        "schema": "imucal.test/1",
        "float": np.float64(0.1),
        "float32": np.float32(1.5),
        "int": np.int64(3),
        "bool": np.bool_(True),
        "string": np.str_("imu0"),
        "vector": np.array([1.0, 2.0, 3.0]),
        "matrix": np.eye(3),
        "ints": np.arange(3),
        "tuple": (np.float64(1.0), 2),
        "path": Path("run/imu0.csv"),
        "nested": {"a": {"b": [np.float64(2.5)]}},
        "nan": float("nan"),
    }
    path = tmp_path / "t.yaml"
    write_yaml(path, data)
    text = path.read_text()
    assert "numpy" not in text and "!!" not in text
    back = read_yaml(path)
    assert back["float"] == 0.1 and type(back["float"]) is float
    assert back["int"] == 3 and type(back["int"]) is int
    assert back["bool"] is True
    assert back["string"] == "imu0"
    assert back["vector"] == [1.0, 2.0, 3.0]
    assert back["matrix"] == np.eye(3).tolist()
    assert back["tuple"] == [1.0, 2]
    assert back["path"] == "run/imu0.csv"
    assert back["nested"] == {"a": {"b": [2.5]}}
    assert math.isnan(back["nan"])
    assert list(back) == list(data)  # key order kept, schema first


def test_write_needs_schema_first(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="start with a 'schema' key"):
        write_yaml(tmp_path / "x.yaml", {"unit": "imu0", "schema": "imucal.noise/1"})
    assert not (tmp_path / "x.yaml").exists()


def test_header_comment(tmp_path: Path) -> None:
    path = tmp_path / "h.yaml"
    write_yaml(path, {"schema": "imucal.noise/1"}, header="made by imucal\nseed 3")
    assert path.read_text().startswith("# made by imucal\n# seed 3\nschema: imucal.noise/1\n")
    assert read_yaml(path, schema="imucal.noise/1") == {"schema": "imucal.noise/1"}


def test_force_semantics_and_atomic_write(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    path = tmp_path / "out.yaml"
    write_yaml(path, {"schema": "imucal.noise/1", "v": 1})
    with pytest.raises(OutputExistsError, match=r"out.yaml: exists already \(use --force"):
        write_yaml(path, {"schema": "imucal.noise/1", "v": 2})
    assert read_yaml(path)["v"] == 1
    write_yaml(path, {"schema": "imucal.noise/1", "v": 3}, force=True)
    assert read_yaml(path)["v"] == 3

    # a failure while writing leaves the old file and no temporary behind
    real_open = yamlfile.atomic_open

    class BoomError(Exception):
        pass

    def failing_open(target: Path, *args: Any, **kwargs: Any) -> Any:
        import contextlib

        @contextlib.contextmanager
        def cm() -> Any:
            with real_open(target, *args, **kwargs) as handle:
                handle.write("schema: half")
                raise BoomError

        return cm()

    monkeypatch.setattr(yamlfile, "atomic_open", failing_open)
    with pytest.raises(BoomError):
        write_yaml(path, {"schema": "imucal.noise/1", "v": 4}, force=True)
    assert read_yaml(path)["v"] == 3
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.yaml"]


scalars = st.one_of(
    st.floats(allow_nan=False, width=64).map(np.float64),
    st.integers(-(2**62), 2**62).map(np.int64),
    st.booleans().map(np.bool_),
    st.text(st.characters(codec="utf-8", exclude_categories=("Cs", "Cc")), max_size=8),
    st.floats(allow_nan=False, allow_infinity=False),
    st.none(),
)
keys = st.text(st.characters(min_codepoint=97, max_codepoint=122), min_size=1, max_size=6)
trees = st.recursive(
    scalars | st.lists(st.floats(allow_nan=False, width=64), max_size=4).map(np.array),
    lambda children: st.lists(children, max_size=3) | st.dictionaries(keys, children, max_size=3),
    max_leaves=12,
)


@settings(
    max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(body=st.dictionaries(keys.filter(lambda k: k != "schema"), trees, max_size=4))
def test_round_trip_of_random_trees(tmp_path: Path, body: dict[str, Any]) -> None:
    data = {"schema": "imucal.test/1", **body}
    path = tmp_path / "r.yaml"
    write_yaml(path, data, force=True)
    back = read_yaml(path, schema="imucal.test/1")
    assert back == to_builtin(data)
    assert yaml.safe_load(path.read_text()) == back


def test_text_is_utf8_not_escaped(tmp_path: Path) -> None:
    path = tmp_path / "note.yaml"
    write_yaml(path, {"schema": "imucal.noise/1", "note": "σ ± 1 °/s, τc = 200 s"})
    text = path.read_text(encoding="utf-8")
    assert "σ ± 1 °/s, τc" in text
    assert "\\u" not in text
    assert read_yaml(path, schema="imucal.noise/1")["note"] == "σ ± 1 °/s, τc = 200 s"
