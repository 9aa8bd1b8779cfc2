"""One joint's identified geometry, σ, excitation and warnings (:class:`IdentifiedJoint`)
from its fit (:mod:`imucal.identify.joint`)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from imucal.errors import IdentifyError
from imucal.estimation.run import UnitInput
from imucal.identify.joint import AXIS_PRIOR_DEG, VECTOR_PRIOR_M, JointFit, VectorPrior
from imucal.identify.results import (
    AXIS_SIGMA_WARN_DEG,
    MAX_RESIDUAL_RATIO,
    MIN_MODEL_ERROR_M_S2,
    MIN_RANGE_DEG,
    NO_MOTION_RANGE_DEG,
    VECTOR_SIGMA_WARN_M,
    VECTOR_UNIDENTIFIABLE_M,
    IdentifiedJoint,
)
from imucal.kinematics.mechanism import GROUND, Joint, Mechanism

FloatArray = npt.NDArray[np.float64]


def _report_joint(
    mechanism: Mechanism,
    name: str,
    fit: JointFit | None,
    axis_n: FloatArray | None,
    flipped: bool,
    rotation: dict[str, FloatArray],
    units: dict[str, UnitInput],
    split_half_deg: tuple[float, float] | None = None,
    *,
    held_parent_heading: float | None = None,
    unit_frame_sigma_deg: float = 0.0,
    split_half_vectors_m: dict[str, FloatArray] | None = None,
    vector_prior: VectorPrior | None = None,
) -> IdentifiedJoint:
    """One joint's geometry in its units' frames, its σ, excitation and warnings.

    The steps, top-down: the fit's axes and u per body (:func:`_per_body`) carried into
    every unit's frame (:func:`_in_unit_frames`), the axis σ (:func:`_axis_sigmas`) and
    excitation (:func:`_axis_excitation`, :func:`_vectors_excitation`), the warnings on
    the motion (:func:`_motion_warnings`) and on the vectors (:func:`_vectors_beyond`,
    :func:`_poor_vectors_warning`); a joint that did not move keeps the sketch's.

    Parameters
    ----------
    mechanism
        The sketch.
    name
        The joint.
    fit
        Its fit, ``None`` for a fixed joint (the sketch's vectors are taken).
    axis_n
        Shape (3,), the axis in n with the convention's sign, or ``None``.
    flipped
        Whether the fit's axes are negated for that sign.
    rotation
        Body -> shape (3, 3), body frame -> n at the start (not used: kept for callers).
    units
        Unit -> calibrated data (its alignment, unit frame -> body frame).
    split_half_deg
        The split-half angles between the halves' axes in the parent's and the child's
        frame, deg, or ``None``.
    held_parent_heading
        How far holding the parent's heading moved its axis, deg; ``None`` when not held.
    unit_frame_sigma_deg
        Unit-frame accuracy, deg, added to every axis σ in quadrature.
    split_half_vectors_m
        ``"u_parent"``/``"u_child"`` -> shape (3,), the halves' u difference across the
        axis, m, body frame (reported, not added to the σ).
    vector_prior
        The prior of u in the fit (:class:`VectorPrior`; default the weak one): a u
        the motion does not locate is written with at least its σ.

    Raises
    ------
    IdentifyError
        A fixed joint without its vectors in the sketch.
    """
    joint = mechanism.joints[name]
    unit_list = _joint_units(mechanism, joint)
    if fit is None:
        return _fixed_joint(joint, unit_list)
    unobservable: list[str] = []
    revolute = joint.type == "revolute"
    identified = not (revolute and fit.angle_range_deg < NO_MOTION_RANGE_DEG)
    geo = _in_unit_frames(mechanism, units, *_per_body(joint, fit, flipped))
    vectors, sigmas = geo.vectors, geo.sigmas
    axis_sigma = None
    excitation: dict[str, float] = {}
    axis_sigmas: dict[str, float] = {}
    data_sigmas: dict[str, float] = {}  # the 1σ the data give (no unit-frame floor)
    if revolute:
        axis_sigmas, data_sigmas = _axis_sigmas(
            mechanism,
            joint,
            fit,
            split_half_deg,
            held_parent_heading,
            unit_frame_sigma_deg,
            excitation,
        )
        axis_sigma = max(axis_sigmas.values())
        _axis_excitation(joint, fit, split_half_deg, data_sigmas, excitation, unobservable)
    _vectors_excitation(fit, split_half_vectors_m, excitation)
    # what the data locate (the weak prior in place of the sketch's guesses) decides
    u_sigma_max = max(float(np.max(s)) for s in _data_vector_sigmas(mechanism, units, joint, fit))
    excitation["vectors_data_sigma_m"] = u_sigma_max
    warnings = _motion_warnings(mechanism, joint, fit, identified, data_sigmas, excitation)
    vectors_identified = identified and u_sigma_max <= VECTOR_UNIDENTIFIABLE_M
    if identified and not vectors_identified:
        vectors = _vectors_beyond(
            mechanism,
            units,
            joint,
            fit,
            geo,
            u_sigma_max,
            vector_prior or VectorPrior(),
            unobservable,
            warnings,
        )
    elif identified and u_sigma_max > VECTOR_SIGMA_WARN_M:
        warnings.append(_poor_vectors_warning(joint, u_sigma_max))
    if not identified:
        vectors = {u: joint.vectors_m[u] for u in unit_list if u in joint.vectors_m} or vectors
        axis_n = joint.axis if joint.axis is not None else axis_n
    prior = vector_prior or VectorPrior()
    # the motion is blind to u and every side's u is the sketch's guess (estimate holds them)
    vectors_at_guesses = (
        identified
        and not vectors_identified
        and prior.child_guess
        and (prior.parent_guess or joint.parent == GROUND)
    )
    return IdentifiedJoint(
        name=name,
        type=joint.type,
        parent=joint.parent,
        child=joint.child,
        axis_n=axis_n,
        axis_units=geo.axis_units,
        axis_sigma_deg=axis_sigma,
        axis_sigmas_deg=axis_sigmas,
        vectors_m=vectors,
        vector_sigmas_m=sigmas,
        excitation=excitation,
        angle_range_deg=fit.angle_range_deg,
        rate_rms_rad_s=fit.rate_rms_rad_s,
        residual_rms=fit.residual_rms,
        unobservable=unobservable,
        warnings=warnings,
        identified=identified,
        vectors_identified=vectors_identified,
        vectors_at_guesses=vectors_at_guesses,
    )


def _joint_units(mechanism: Mechanism, joint: Joint) -> list[str]:
    """The units of a joint's parent (none for the ground), then of its child."""
    unit_list: list[str] = []
    if joint.parent != GROUND:
        unit_list += list(mechanism.bodies[joint.parent].units)
    unit_list += list(mechanism.bodies[joint.child].units)
    return unit_list


def _fixed_joint(joint: Joint, unit_list: list[str]) -> IdentifiedJoint:
    """A fixed joint's report: the sketch's vectors, nothing identified.

    Parameters
    ----------
    joint
        The fixed joint.
    unit_list
        The units of its parent (none for the ground) and child.

    Raises
    ------
    IdentifyError
        A unit's vector is not in the sketch.
    """
    name = joint.name
    missing = [u for u in unit_list if u not in joint.vectors_m]
    if missing:
        raise IdentifyError(
            f"joint {name} (fixed): give joints.{name}.vectors.{missing[0]} in the sketch; "
            "any point of a rigid connection is a valid joint point, so it is not identified"
        )
    return IdentifiedJoint(
        name=name,
        type=joint.type,
        parent=joint.parent,
        child=joint.child,
        axis_n=None,
        axis_units={},
        axis_sigma_deg=None,
        axis_sigmas_deg={},
        vectors_m=dict(joint.vectors_m),
        vector_sigmas_m={},
        excitation={},
        angle_range_deg=float("nan"),
        rate_rms_rad_s=float("nan"),
        residual_rms={},
        unobservable=["all of u (fixed joint: any point of the rigid connection)"],
        identified=False,
    )


def _per_body(
    joint: Joint, fit: JointFit, flipped: bool
) -> tuple[dict[str, tuple[FloatArray, FloatArray]], dict[str, FloatArray]]:
    """The fit's u (with its covariance) and axis per body, child first.

    Parameters
    ----------
    joint
        The joint.
    fit
        Its fit.
    flipped
        Negate the axes (the convention's sign).

    Returns
    -------
    per_body_u
        Body -> (u, m, shape (3,); its covariance, m², shape (3, 3)), body frame.
    per_body_axis
        Body -> shape (3,), the unit axis in the body frame (revolute only).
    """
    sign = -1.0 if flipped else 1.0
    per_body_u: dict[str, tuple[FloatArray, FloatArray]] = {}
    per_body_axis: dict[str, FloatArray] = {}
    per_body_u[joint.child] = (fit.u_child, fit.cov["u_child"])
    if fit.axis_child is not None:
        per_body_axis[joint.child] = sign * fit.axis_child
    if joint.parent != GROUND:
        assert fit.u_parent is not None
        per_body_u[joint.parent] = (fit.u_parent, fit.cov["u_parent"])
        if fit.axis_parent is not None:
            per_body_axis[joint.parent] = sign * fit.axis_parent
    return per_body_u, per_body_axis


@dataclass
class _Geometry:
    """A joint's fitted geometry per body and in its units' frames (:func:`_in_unit_frames`).

    Attributes
    ----------
    per_body_u
        Body -> (u, m, shape (3,); its covariance, m², shape (3, 3)), body frame.
    per_body_axis
        Body -> shape (3,), the unit axis in the body frame (revolute only).
    vectors
        Unit -> shape (3,), u, m, unit frame.
    sigmas
        Unit -> shape (3,), u's 1σ per component, m, unit frame.
    axis_units
        Unit -> shape (3,), the unit axis in the unit frame (bodies with an axis).
    """

    per_body_u: dict[str, tuple[FloatArray, FloatArray]]
    per_body_axis: dict[str, FloatArray]
    vectors: dict[str, FloatArray]
    sigmas: dict[str, FloatArray]
    axis_units: dict[str, FloatArray]


def _in_unit_frames(
    mechanism: Mechanism,
    units: dict[str, UnitInput],
    per_body_u: dict[str, tuple[FloatArray, FloatArray]],
    per_body_axis: dict[str, FloatArray],
) -> _Geometry:
    """The per-body u, its σ and the axis carried into every unit's frame.

    Parameters
    ----------
    mechanism
        The sketch (the units' offsets from the body's first unit, m, body frame).
    units
        Unit -> calibrated data (its alignment, unit frame -> body frame).
    per_body_u, per_body_axis
        From :func:`_per_body`.

    """
    vectors: dict[str, FloatArray] = {}
    sigmas: dict[str, FloatArray] = {}
    axis_units: dict[str, FloatArray] = {}
    for body_name, (u1, cov1) in per_body_u.items():
        body = mechanism.bodies[body_name]
        for unit in body.units:
            a = units[unit].alignment  # unit frame -> body frame
            vectors[unit] = a.T @ (u1 - body.offsets_m[unit])
            sigmas[unit] = np.sqrt(np.clip(np.diag(a.T @ cov1 @ a), 0.0, None))
            if body_name in per_body_axis:
                axis_units[unit] = a.T @ per_body_axis[body_name]
    return _Geometry(per_body_u, per_body_axis, vectors, sigmas, axis_units)


def _data_vector_sigmas(
    mechanism: Mechanism, units: dict[str, UnitInput], joint: Joint, fit: JointFit
) -> list[FloatArray]:
    """The 1σ per unit-frame component of every u of the joint that the data give
    (``fit.cov_data``: the weak prior in place of the sketch's guesses), m.

    Parameters
    ----------
    mechanism, units, joint, fit
        The sketch, the units' data (alignments, unit frame -> body frame), the joint,
        its fit.
    """
    out: list[FloatArray] = []
    sides = [("u_child", joint.child)]
    if joint.parent != GROUND:
        sides.append(("u_parent", joint.parent))
    for key, body_name in sides:
        cov = fit.cov_data.get(key, fit.cov[key])
        for unit in mechanism.bodies[body_name].units:
            a = units[unit].alignment
            out.append(np.sqrt(np.clip(np.diag(a.T @ cov @ a), 0.0, None)))
    return out


def _axis_sides(joint: Joint) -> list[tuple[str, str]]:
    """``(fit key, body)`` of a revolute joint's axes: the child's, then the parent's
    (none for the ground)."""
    sides = [("axis_child", joint.child)]
    if joint.parent != GROUND:
        sides.append(("axis_parent", joint.parent))
    return sides


def _axis_sigmas(
    mechanism: Mechanism,
    joint: Joint,
    fit: JointFit,
    split_half_deg: tuple[float, float] | None,
    held_parent_heading: float | None,
    unit_frame_sigma_deg: float,
    excitation: dict[str, float],
) -> tuple[dict[str, float], dict[str, float]]:
    """A revolute joint's axis 1σ in every unit's frame.

    The fit's worst direction, at least half the split-half angle, with the unit-frame
    accuracy in quadrature; a held parent heading gets at least a sketch guess's σ
    (:data:`AXIS_PRIOR_DEG`) and at least how far the hold moved it
    (``excitation["axis_heading_held_change_deg"]``).

    Parameters
    ----------
    mechanism, joint, fit
        The sketch, the revolute joint, its fit.
    split_half_deg
        The halves' axis angles in the parent's and child's frame, deg, or ``None``.
    held_parent_heading
        How far the hold moved the parent's axis, deg; ``None`` when not held.
    unit_frame_sigma_deg
        Unit-frame accuracy, deg.
    excitation
        Appended to.

    Returns
    -------
    axis_sigmas
        Unit -> the axis 1σ written, deg.
    data_sigmas
        Unit -> the 1σ the data give (no unit-frame floor, no held heading), deg.
    """
    axis_sigmas: dict[str, float] = {}
    data_sigmas: dict[str, float] = {}
    for key, body_name in _axis_sides(joint):
        worst = float(np.linalg.eigvalsh(fit.cov[key]).max())
        sigma_deg = math.degrees(math.sqrt(max(worst, 0.0)))
        if split_half_deg is not None:
            # the two halves' estimates differ by ~2σ of the whole's (each half has
            # √2 σ): model errors the information matrix does not see show up here
            half = split_half_deg[0 if key == "axis_parent" else 1]
            sigma_deg = max(sigma_deg, 0.5 * half)
        held = held_parent_heading is not None and key == "axis_parent"
        if not held:
            data_sigmas.update((u, sigma_deg) for u in mechanism.bodies[body_name].units)
        sigma_deg = math.hypot(sigma_deg, unit_frame_sigma_deg)
        if held_parent_heading is not None and held:
            # the heading is the sketch's, not the data's: a sketch guess's σ, or how
            # far the sketch's is from the data's weak one when that is further
            sigma_deg = max(sigma_deg, AXIS_PRIOR_DEG, held_parent_heading)
            excitation["axis_heading_held_change_deg"] = held_parent_heading
        for unit in mechanism.bodies[body_name].units:
            axis_sigmas[unit] = sigma_deg
    return axis_sigmas, data_sigmas


def _axis_excitation(
    joint: Joint,
    fit: JointFit,
    split_half_deg: tuple[float, float] | None,
    data_sigmas: dict[str, float],
    excitation: dict[str, float],
    unobservable: list[str],
) -> None:
    """A revolute axis's excitation (condition, smallest information, the data's σ,
    deg, the split-half angle, deg) and its unobservable along-axis u.

    Parameters
    ----------
    joint, fit
        The revolute joint and its fit.
    split_half_deg
        The halves' axis angles in the parent's and child's frame, deg, or ``None``.
    data_sigmas
        Unit -> the data's axis 1σ, deg (:func:`_axis_sigmas`).
    excitation, unobservable
        Appended to.
    """
    sides = _axis_sides(joint)
    sv = np.concatenate([fit.information_sv[k] for k, _ in sides])
    excitation["axis_condition"] = float(math.sqrt(sv.max() / max(sv.min(), 1e-300)))
    excitation["axis_information_min"] = float(sv.min())
    excitation["axis_data_sigma_deg"] = max(data_sigmas.values(), default=0.0)
    if split_half_deg is not None:  # the frames reported (not n for the ground)
        excitation["axis_split_half_deg"] = float(
            max(split_half_deg[0 if k == "axis_parent" else 1] for k, _ in sides)
        )
    unobservable.append(
        "the component of every u along the axis (Seel's convention: the point on the "
        "axis closest to the "
        + ("unit" if joint.parent == GROUND else "midpoint of the units")
        + ")"
    )


def _vectors_excitation(
    fit: JointFit,
    split_half_vectors_m: dict[str, FloatArray] | None,
    excitation: dict[str, float],
) -> None:
    """The vectors' excitation (condition, smallest information, the split-half u
    difference, m) and the residual ratio (with u / with u = 0).

    Parameters
    ----------
    fit
        The joint's fit.
    split_half_vectors_m
        ``"u_parent"``/``"u_child"`` -> shape (3,), m, or ``None``.
    excitation
        Appended to.
    """
    keys = [k for k in ("u_parent", "u_child") if k in fit.information_sv]
    svs = np.concatenate([fit.information_sv[k] for k in keys])
    excitation["vectors_condition"] = float(math.sqrt(svs.max() / max(svs.min(), 1e-300)))
    excitation["vectors_information_min"] = float(svs.min())
    if split_half_vectors_m:
        # Reported, not added to the σ: widening the real pendulum's u σ with it (up to
        # 9.7 mm) made identify -> estimate's median final u 15 mm instead of 12 mm.
        excitation["vectors_split_half_m"] = max(
            float(np.linalg.norm(d)) for d in split_half_vectors_m.values()
        )
    ratio = fit.residual_rms["accel"] / max(fit.residual_rms["accel_without_u"], 1e-12)
    excitation["residual_ratio"] = ratio


def _motion_warnings(
    mechanism: Mechanism,
    joint: Joint,
    fit: JointFit,
    identified: bool,
    data_sigmas: dict[str, float],
    excitation: dict[str, float],
) -> list[str]:
    """Warnings on the data: a joint model that explains little (swapped logs, wrong
    type), a joint that hardly moved, an axis poorly determined by the data.

    Parameters
    ----------
    mechanism, joint, fit
        The sketch, the joint, its fit.
    identified
        Whether the joint moved enough to be identified.
    data_sigmas
        Unit -> the data's axis 1σ, deg (empty for a spherical joint).
    excitation
        Its ``residual_ratio`` (:func:`_vectors_excitation`).
    """
    name = joint.name
    revolute = joint.type == "revolute"
    warnings: list[str] = []
    ratio = excitation["residual_ratio"]
    if ratio > MAX_RESIDUAL_RATIO and fit.residual_rms["accel"] > MIN_MODEL_ERROR_M_S2:
        warnings.append(
            f"joint {name}: the joint model explains little of the accelerometer data "
            f"(residual {fit.residual_rms['accel']:.3f} m/s^2, {100 * ratio:.0f} % of that "
            f"with u = 0): check that the logs belong to the units of {joint.parent} and "
            f"{joint.child} (not swapped) and that the joint type is right"
        )
    if revolute and fit.angle_range_deg < MIN_RANGE_DEG:
        warnings.append(
            f"joint {name} hardly moved (angle range {fit.angle_range_deg:.1f} deg, RMS rate "
            f"{fit.rate_rms_rad_s:.3f} rad/s): swing it through 20 deg or more, at varying "
            "speed" + ("" if identified else "; the sketch's axis and vectors are kept")
        )
    if revolute and identified and max(data_sigmas.values(), default=0.0) > AXIS_SIGMA_WARN_DEG:
        worst_unit = max(data_sigmas, key=lambda u: data_sigmas[u])
        body_name = mechanism.body_of(worst_unit)
        warnings.append(
            f"joint {name}: axis poorly determined in the frame of {worst_unit} (1 sigma "
            f"{data_sigmas[worst_unit]:.2f} deg from the data): turn the joint through larger "
            "angles, faster, while "
            f"{body_name} also turns about axes other than gravity and the joint's"
        )
    return warnings


def _vectors_beyond(
    mechanism: Mechanism,
    units: dict[str, UnitInput],
    joint: Joint,
    fit: JointFit,
    geo: _Geometry,
    u_sigma_max: float,
    prior: VectorPrior,
    unobservable: list[str],
    warnings: list[str],
) -> dict[str, FloatArray]:
    """An identified joint whose u the motion does not locate (the data's 1σ above
    :data:`VECTOR_UNIDENTIFIABLE_M`): a body the sketch gives u for keeps the guess (each
    unit's own, else the body's guess carried through the offsets), a body without keeps
    the fit's (held near the unit by the weak prior); every u's σ is at least its
    prior's across the axis (the guess's σ for a guessed body, else
    :data:`VECTOR_PRIOR_M`).

    The fit's weak information is not trusted once the motion cannot reach some u of
    the joint: on the real KUKA it moved the guessed u from 28-68 mm (median 46) to
    31-114 mm (median 69) from the model's (prior 50 mm, docs/identify.md), and without
    a guess it put the fit's own σ up to 5x below the distance to the model's u.

    Parameters
    ----------
    mechanism, units, joint, fit
        The sketch, the units' data (alignments), the joint, its fit.
    geo
        The fitted geometry (:func:`_in_unit_frames`); its sigmas are widened in place.
    u_sigma_max
        The data's largest u 1σ, m (the weak prior).
    prior
        The prior of u in the fit (:class:`VectorPrior`).
    unobservable, warnings
        Appended to.

    Returns
    -------
    vectors
        Unit -> shape (3,), the u written, m, unit frame.
    """
    sigmas = geo.sigmas
    vectors = dict(geo.vectors)
    name = joint.name
    side_prior = {joint.child: (prior.child_sigma, prior.child_guess)}
    if joint.parent != GROUND:
        side_prior[joint.parent] = (prior.parent_sigma, prior.parent_guess)
    guessed = [b for b, (_, g) in side_prior.items() if g]
    means = {joint.child: prior.child_mean, joint.parent: prior.parent_mean}
    for body_name in guessed:
        body = mechanism.bodies[body_name]
        for unit in body.units:
            if unit in joint.vectors_m:
                vectors[unit] = np.asarray(joint.vectors_m[unit], dtype=float)
            else:
                a = units[unit].alignment  # unit frame -> body frame
                vectors[unit] = a.T @ (means[body_name] - body.offsets_m[unit])
    floor_m = max(sigma for sigma, _ in side_prior.values())
    unobservable.append(
        f"the vectors u (the data's 1 sigma up to {1e3 * u_sigma_max:.0f} mm; written: "
        f"at least the prior's, {floor_m:g} m): the motion's accelerations about "
        "the joint are too small to locate it"
    )
    # Once some u of the joint is beyond the motion's reach, the fit's σ of the others
    # is not trusted either (on the KUKA the fit's u were up to 5x their σ from the
    # model): every u gets at least its prior's σ across the axis.
    for body_name in geo.per_body_u:
        j_b = geo.per_body_axis.get(body_name)
        across = np.eye(3) if j_b is None else np.eye(3) - np.outer(j_b, j_b)
        sigma_b = side_prior[body_name][0]
        for unit in mechanism.bodies[body_name].units:
            a = units[unit].alignment
            floor = np.sqrt(np.clip(np.diag(a.T @ across @ a), 0.0, None)) * sigma_b
            sigmas[unit] = np.maximum(sigmas[unit], floor)
    if len(guessed) == len(side_prior):
        source = f"the sketch's guesses are kept (1 sigma {prior.child_sigma:g} m per component)"
    elif guessed:
        source = (
            f"the sketch's guesses of {', '.join(guessed)} are kept, the others are the "
            f"fit's held near the units by a weak prior (0 +- {VECTOR_PRIOR_M:g} m), so "
            "give them in the sketch if you know them"
        )
    else:
        source = (
            "they are the fit's, held near the units by a weak prior "
            f"(0 +- {VECTOR_PRIOR_M:g} m), so give them in the sketch if you know them"
        )
    warnings.append(
        f"joint {name}: the vectors u are NOT identifiable from this motion (1 sigma up "
        f"to {1e3 * u_sigma_max:.0f} mm from the data, above "
        f"{1e3 * VECTOR_UNIDENTIFIABLE_M:.0f} mm; RMS rate {fit.rate_rms_rad_s:.3f} "
        f"rad/s): {source}; estimate starts from them with 1 sigma up to {floor_m:g} m "
        "across the axis (identify.joints.<joint>.vector_sigmas_m, "
        "filter.sigma_vector_initial_m); swing the joint faster and change speed often "
        "to identify them"
    )
    return vectors


def _poor_vectors_warning(joint: Joint, u_sigma_max: float) -> str:
    """The warning for vectors identified but poorly determined.

    Parameters
    ----------
    joint
        The joint (its type says which motion would help).
    u_sigma_max
        The largest u 1σ, m.
    """
    motion = (
        "rotate it about all three axes, with changes of speed"
        if joint.type == "spherical"
        else "swing it faster and change speed often (centripetal and tangential "
        "acceleration about the joint)"
    )
    return (
        f"joint {joint.name}: vectors poorly determined (1 sigma up to "
        f"{1e3 * u_sigma_max:.1f} mm): " + motion
    )
