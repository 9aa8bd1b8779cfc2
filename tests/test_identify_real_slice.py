"""identify on the real slices (tests/data/tcma, first 3 s of each trial): the pendulum's
axes against its trial file, and on the KUKA a parent that turns only about gravity.

link_1 of the KUKA turns only about the vertical q1 axis, so neither its gyroscope (it
sees nothing across the vertical) nor gravity (along the vertical) observes the heading
of q2's axis about the vertical in imu1's frame. identify holds that heading to the
sketch's (here: the frames as the sketch believes them, aligned at the start, which is how
the trial was converted), says so, and gives it the σ of a sketch guess. The trial's
mechanism file (its axes fitted to the full recording) is the independent check.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import yaml

from imucal.estimation.inputs import load_inputs
from imucal.identify import identify
from imucal.identify.joint import AXIS_PRIOR_DEG, VECTOR_PRIOR_M
from imucal.identify.results import VECTOR_GUESS_SIGMA_M
from imucal.kinematics.mechanism import load_sketch

SLICE = Path(__file__).resolve().parent / "data" / "tcma" / "kuka1"


def _sketch(tmp_path: Path) -> tuple[Path, dict[str, np.ndarray]]:
    data = yaml.safe_load((SLICE / "mechanism.yaml").read_text())
    axes = {j: np.asarray(data["joints"][j]["axis"], dtype=float) for j in ("q1", "q2")}
    data["bodies"] = {b: data["bodies"][b] for b in ("link_1", "link_2")}
    data["joints"] = {j: data["joints"][j] for j in ("q1", "q2")}
    for joint in data["joints"].values():
        joint.pop("axis")
        joint.pop("vectors")
    data["logs"] = {u: str(SLICE / data["logs"][u]) for u in ("imu1", "imu2")}
    data.pop("reference", None)
    path = tmp_path / "sketch.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path, axes


def _angle_deg(a: np.ndarray, b: np.ndarray) -> float:  # sign-free
    c = abs(float(a @ b)) / float(np.linalg.norm(a) * np.linalg.norm(b))
    return float(np.degrees(np.arccos(min(c, 1.0))))


def test_heading_in_a_yaw_only_parent_is_the_sketchs_with_a_guess_sigma(tmp_path: Path) -> None:
    path, axes = _sketch(tmp_path)
    mechanism = load_sketch(path)
    inputs = load_inputs(mechanism)
    result = identify(mechanism, inputs.units, inputs.t_ns)
    q2 = result.joints["q2"]
    assert q2.identified
    # held to the sketch's frames: imu1's axis starts as imu2's carried through them (the
    # frames were aligned at the start) and the data's weak heading moves it little
    err_imu1 = _angle_deg(q2.axis_units["imu1"], axes["q2"])
    err_imu2 = _angle_deg(q2.axis_units["imu2"], axes["q2"])
    assert err_imu1 < 3.0, (err_imu1, err_imu2)
    assert err_imu1 < 2.0 * q2.axis_sigmas_deg["imu1"]
    # ... in the branch the sketch's frames give: the same direction in both frames, and
    # link_2 written as turned from link_1 by q2's small start angle. The mirrored branch
    # (imu2's axis negated: link_2 turned half a turn about the vertical) fits the data of
    # a parent that turns only about the vertical as well; it was taken before, so that
    # estimate's q2 (and the joints after it) ran 90-165 deg RMS off
    assert float(q2.axis_units["imu1"] @ q2.axis_units["imu2"]) > 0.99
    q_1, q_2 = (result.initial_orientations[b] for b in ("link_1", "link_2"))
    relative_deg = np.degrees(2.0 * np.arccos(min(1.0, abs(float(np.dot(q_1, q_2))))))
    assert relative_deg < 10.0, relative_deg
    # the σ says the heading is not the data's: a sketch guess's, not the fit's
    assert q2.axis_sigmas_deg["imu1"] >= AXIS_PRIOR_DEG
    # ... or how far it is from the data's own (weak) heading, when that is further
    change = q2.excitation["axis_heading_held_change_deg"]
    assert change > 0.0 and q2.axis_sigmas_deg["imu1"] >= change
    # honest on 3 s of slow motion too: one window, so its halves are compared
    assert err_imu2 < 2.0 * q2.axis_sigmas_deg["imu2"]
    assert q2.excitation["axis_split_half_deg"] > 0.0
    assert any(
        "heading of the axis about gravity in the frame of imu1" in u for u in q2.unobservable
    )
    assert any("taken from the sketch's initial orientations" in w for w in q2.warnings)
    assert any("half turn of link_2's side" in w for w in q2.warnings)
    # q1 (to the ground) has nothing to hold
    assert not any("heading" in u for u in result.joints["q1"].unobservable)


def test_vectors_beyond_the_motion_get_the_priors_sigma(tmp_path: Path) -> None:
    """The KUKA's slow motion (0.1-0.26 rad/s) does not locate its joints: the joints say
    so, and every u of such a joint is written with at least the prior's σ across the
    axis (on the full recording the fit's own σ were up to 5x below the distance to the
    model's u), which estimate reads as its starting σ."""
    path, _ = _sketch(tmp_path)
    mechanism = load_sketch(path)
    inputs = load_inputs(mechanism)
    result = identify(mechanism, inputs.units, inputs.t_ns)
    beyond = [j for j in result.joints.values() if j.identified and not j.vectors_identified]
    assert beyond, {n: j.vector_sigmas_m for n, j in result.joints.items()}
    for joint in beyond:
        for unit, sigma in joint.vector_sigmas_m.items():
            axis = joint.axis_units[unit]
            # across the axis (2 directions) the variance is at least the prior's
            across = float(np.sum(sigma**2)) - float((sigma**2) @ (axis**2))
            assert across >= 0.9 * VECTOR_PRIOR_M**2, (joint.name, unit, sigma)
        assert any("NOT identifiable" in w for w in joint.warnings)


def test_guessed_vectors_beyond_the_motion_are_kept_with_the_guess_sigma(tmp_path: Path) -> None:
    """The same slice with the trial file's vectors as the sketch's guesses: the joints
    the motion does not locate are still "NOT identifiable" (judged on the data alone),
    their u are the guesses and their σ the guess's (default 0.05 m), not 0.5 m."""
    path, _ = _sketch(tmp_path)
    data = yaml.safe_load(path.read_text())
    trial = yaml.safe_load((SLICE / "mechanism.yaml").read_text())
    for name, joint in data["joints"].items():
        joint["vectors"] = trial["joints"][name]["vectors"]
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    mechanism = load_sketch(path)
    inputs = load_inputs(mechanism)
    result = identify(mechanism, inputs.units, inputs.t_ns)
    assert result.vector_guess_sigma_m == VECTOR_GUESS_SIGMA_M
    beyond = [j for j in result.joints.values() if j.identified and not j.vectors_identified]
    assert beyond
    for joint in beyond:
        assert joint.vectors_at_guesses
        assert joint.excitation["vectors_data_sigma_m"] > 0.05
        assert any("the sketch's guesses are kept" in w for w in joint.warnings)
        for unit, sigma in joint.vector_sigmas_m.items():
            np.testing.assert_allclose(
                joint.vectors_m[unit], mechanism.joints[joint.name].vectors_m[unit]
            )
            axis = joint.axis_units[unit]
            across = float(np.sum(sigma**2)) - float((sigma**2) @ (axis**2))
            assert 0.9 * VECTOR_GUESS_SIGMA_M**2 <= across <= 2.2 * VECTOR_GUESS_SIGMA_M**2


def test_pendulum_slice_axes_within_a_degree_and_two_sigma(tmp_path: Path) -> None:
    """The real pendulum's first 3 s (tests/data/tcma/pend4), sketch with no axes and no
    vectors: every unit-frame axis within 1 deg (the issue's target) and within 2σ of
    the trial's mechanism file (an independent fit to the whole recording), sign aside
    (without a sketch axis it is the convention's)."""
    folder = SLICE.parent / "pend4"
    data = yaml.safe_load((folder / "mechanism.yaml").read_text())
    axes = {j: np.asarray(v["axis"], dtype=float) for j, v in data["joints"].items()}
    for joint in data["joints"].values():
        joint.pop("axis")
        joint.pop("vectors")
    data["logs"] = {u: str(folder / p) for u, p in data["logs"].items()}
    data.pop("reference", None)
    path = tmp_path / "sketch.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    mechanism = load_sketch(path)
    inputs = load_inputs(mechanism)
    result = identify(mechanism, inputs.units, inputs.t_ns)
    assert len(result.joints) == 3
    for name, joint in result.joints.items():
        assert joint.identified and joint.axis_units
        for unit, axis in joint.axis_units.items():
            err = _angle_deg(axis, axes[name])
            assert err < 1.0, (name, unit, err)
            assert err < 2.0 * joint.axis_sigmas_deg[unit], (name, unit, err)
