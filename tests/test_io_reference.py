"""Joint-angle reference CSV (SPEC §2): round trips and every validation error."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from imucal.errors import InputError, OutputExistsError
from imucal.io.reference import JointAngles, joint_angles, read_reference, write_reference

HEADER = "#timestamp [ns],base [rad],elbow [rad]\n"

joint_names = st.from_regex(r"[A-Za-z_][A-Za-z0-9_]{0,8}", fullmatch=True)


@st.composite
def references(draw: st.DrawFn) -> JointAngles:
    names = draw(st.lists(joint_names, min_size=1, max_size=4, unique=True))
    n = draw(st.integers(min_value=1, max_value=30))
    start = draw(st.integers(min_value=-(2**62), max_value=2**62))
    steps = draw(st.lists(st.integers(1, 10**12), min_size=n - 1, max_size=n - 1))
    t_ns = np.array(np.cumsum([start, *steps]), dtype=np.int64)
    finite = st.floats(allow_nan=False, allow_infinity=False, width=64)
    angles = {name: np.array(draw(st.lists(finite, min_size=n, max_size=n))) for name in names}
    return joint_angles(t_ns, angles)


@settings(
    max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(ref=references(), gz=st.booleans())
def test_round_trip_is_exact(tmp_path: Path, ref: JointAngles, gz: bool) -> None:
    path = tmp_path / ("ref.csv.gz" if gz else "ref.csv")
    write_reference(path, ref, force=True)
    back = read_reference(path)
    assert back.t_ns.dtype == np.int64
    np.testing.assert_array_equal(back.t_ns, ref.t_ns)
    assert back.joints == ref.joints
    for name in ref.joints:
        assert back.angles_rad[name].dtype == np.float64
        np.testing.assert_array_equal(back.angles_rad[name], ref.angles_rad[name])


def test_written_layout_matches_spec(tmp_path: Path) -> None:
    ref = joint_angles(
        np.array([1403636579758555392, 1403636579768555392]),
        {"base": np.array([0.0, 0.5]), "elbow": np.array([-1.25, 2.0])},
    )
    path = tmp_path / "encoders.csv"
    write_reference(path, ref)
    assert path.read_text().splitlines() == [
        "#timestamp [ns],base [rad],elbow [rad]",
        "1403636579758555392,0.0,-1.25",
        "1403636579768555392,0.5,2.0",
    ]


def test_reads_spaces_crlf_and_trailing_blank_lines(tmp_path: Path) -> None:
    path = tmp_path / "r.csv"
    path.write_bytes(b"#timestamp [ns], base [rad]\r\n10, 0.25\r\n20,-1e-3\r\n\r\n")
    ref = read_reference(path)
    np.testing.assert_array_equal(ref.t_ns, [10, 20])
    np.testing.assert_array_equal(ref.angles_rad["base"], [0.25, -1e-3])


@pytest.mark.parametrize(
    ("text", "line", "message"),
    [
        ("", None, "empty file"),
        ("time,base [rad]\n1,0\n", 1, "first column must be '#timestamp [ns]'"),
        ("#timestamp [ns]\n1\n", 1, "no joint columns"),
        ("#timestamp [ns],base [deg]\n1,0\n", 1, "expected '<joint> [rad]'"),
        ("#timestamp [ns],base [rad],base [rad]\n1,0,0\n", 1, "'base' appears twice"),
        ("#timestamp [ns], [rad]\n1,0\n", 1, "invalid joint name"),
        (HEADER, 1, "no data rows"),
        (HEADER + "1,0,0\n2,0\n", 3, "expected 3 cells, got 2"),
        (HEADER + "1,0,0\n2,0,0,0\n", 3, "expected 3 cells, got 4"),
        (HEADER + "1,0,0\n\n3,0,0\n", 3, "expected 3 cells, got 1"),
        (HEADER + "1,0,0\n2.5,0,0\n", 3, "timestamp '2.5': expected integer nanoseconds"),
        (HEADER + "1,0,0\n,0,0\n", 3, "empty timestamp cell"),
        (HEADER + "1,0,0\nabc,0,0\n", 3, "timestamp 'abc'"),
        (HEADER + "1,0,0\n99999999999999999999,0,0\n", 3, "expected integer nanoseconds"),
        (HEADER + "1,0,0\n2,x,0\n", 3, "joint 'base': 'x' is not a finite number"),
        (HEADER + "1,0,0\n2,0,\n", 3, "joint 'elbow': empty cell"),
        (HEADER + "1,0,0\n2,nan,0\n", 3, "'nan' is not a finite number"),
        (HEADER + "1,0,0\n2,0,-inf\n", 3, "'-inf' is not a finite number"),
        (HEADER + "1,0,0\n2,0,0\n2,0,0\n", 4, "timestamp 2 repeats"),
        (HEADER + "1,0,0\n5,0,0\n3,0,0\n", 4, "timestamp 3 goes backwards"),
    ],
)
def test_validation_errors_name_file_and_line(
    tmp_path: Path, text: str, line: int | None, message: str
) -> None:
    path = tmp_path / "bad.csv"
    path.write_text(text)
    with pytest.raises(InputError) as info:
        read_reference(path)
    assert info.value.path == path
    assert info.value.line == line
    assert message in str(info.value)
    assert str(path) in str(info.value)


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="no such file"):
        read_reference(tmp_path / "none.csv")


def test_existing_output_needs_force(tmp_path: Path) -> None:
    path = tmp_path / "encoders.csv"
    path.write_text("keep")
    ref = joint_angles(np.array([1, 2]), {"base": np.array([0.0, 1.0])})
    with pytest.raises(OutputExistsError):
        write_reference(path, ref)
    assert path.read_text() == "keep"
    write_reference(path, ref, force=True)
    np.testing.assert_array_equal(read_reference(path).angles_rad["base"], [0.0, 1.0])
    assert [p.name for p in tmp_path.iterdir()] == ["encoders.csv"]  # no temporary left


@pytest.mark.parametrize(
    ("t_ns", "angles", "message"),
    [
        ([1, 1], {"base": [0.0, 0.0]}, "strictly increase"),
        ([1, 2], {"base": [0.0, np.nan]}, "non-finite"),
        ([1, 2], {"bad name": [0.0, 0.0]}, "invalid joint name"),
        ([1, 2], {}, "at least one joint"),
    ],
)
def test_write_rejects_invalid_references(
    tmp_path: Path, t_ns: list[int], angles: dict[str, list[float]], message: str
) -> None:
    ref = joint_angles(np.array(t_ns), {k: np.array(v) for k, v in angles.items()})
    with pytest.raises(ValueError, match=message):
        write_reference(tmp_path / "r.csv", ref)
    assert not (tmp_path / "r.csv").exists()


def test_dataclass_checks_shapes() -> None:
    with pytest.raises(ValueError, match="int64"):
        JointAngles(t_ns=np.array([1.0, 2.0]), angles_rad={})
    with pytest.raises(ValueError, match="shape"):
        JointAngles(t_ns=np.array([1, 2], dtype=np.int64), angles_rad={"a": np.zeros(3)})
