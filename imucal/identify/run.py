"""``imucal identify``: joint axes and joint vectors of a mechanism from its recording.

:func:`identify` takes a mechanism *sketch* (bodies, units, joints, logs; axes and
vectors missing or rough guesses) and the calibrated unit data, fits every joint with
:mod:`imucal.identify.joint`, and returns the geometry with 1σ, the excitation of each
quantity and warnings. :func:`mechanism_mapping` turns the result into a complete
``imucal.mechanism/1`` mapping that ``imucal estimate`` reads unchanged.

Layout: :mod:`~imucal.identify.results` (settings, thresholds, result types),
:mod:`~imucal.identify.bodies` (per-body signals, orientation helpers),
:mod:`~imucal.identify.joint` (one joint's fit), :mod:`~imucal.identify.report` (its σ,
excitation and warnings), :mod:`~imucal.identify.output` (the mechanism mapping); this
module runs them and re-exports their public names.

Conventions (``docs/identify.md``):

- Body frame = the body's first unit's frame (SPEC §5); the body's rate comes from its
  first unit with a gyroscope, rotated with the alignment A_1g.
- The reference frame n is the sketch's: ``gravity`` in n is kept; each body's
  ``initial_orientation`` is written so that the first unit's specific force at the
  start maps onto −g. The heading of n about gravity (not observable) follows the
  sketch's initial orientation (identity when absent: the frames as the sketch
  believes them), corrected by the shortest rotation that levels it.
- Axis sign: the axis in n (through those orientations) has a positive dot product
  with the sketch's axis guess when one is given; otherwise its largest component is
  positive. Joint angles of ``estimate`` and of a reference are right-handed about the
  axis so written. The sign can only mean what the sketch means when the sketch's
  orientations are right to within 90° (SPEC §5: absent = aligned with n).
- u of a revolute joint: the point on the axis closest to the midpoint of the parent's
  and child's first units (Seel's convention; closest to the child's first unit for a
  joint to the ground). Its along-axis component is unobservable and reported so.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from imucal.errors import IdentifyError
from imucal.estimation.run import UnitInput
from imucal.identify.bodies import (
    _angle_deg,
    _Body,
    _guess_rotation,
    _level,
    _prepare_bodies,
    _relative_at_start,
    _triad,
    _turned_only_about_gravity,
    _windows,
)
from imucal.identify.joint import (
    AXIS_PRIOR_DEG,
    JointFit,
    Side,
    VectorPrior,
    fit_revolute,
    fit_spherical,
    principal_directions,
)
from imucal.identify.output import _relative, _vec, mechanism_mapping
from imucal.identify.priors import _vector_priors, vector_guess_sigma
from imucal.identify.report import _report_joint
from imucal.identify.results import (
    AXIS_SIGMA_WARN_DEG,
    MAX_RESIDUAL_RATIO,
    MIN_MODEL_ERROR_M_S2,
    MIN_RANGE_DEG,
    NO_MOTION_RANGE_DEG,
    SIGMA_VECTOR_FLOOR_M,
    TRIAD_MIN_ANGLE_DEG,
    UNIT_FRAME_SIGMA_DEG,
    VECTOR_GUESS_SIGMA_KEY,
    VECTOR_GUESS_SIGMA_M,
    VECTOR_SIGMA_WARN_M,
    VECTOR_UNIDENTIFIABLE_M,
    YAW_ONLY_DEG,
    YAW_ONLY_RATIO,
    IdentifiedJoint,
    IdentifyResult,
    IdentifySettings,
)
from imucal.identify.signals import motion_stretch
from imucal.identify.split_half import _split_half_axes, _SplitHalf
from imucal.kinematics.mechanism import GROUND, Joint, Mechanism
from imucal.kinematics.rotations import matrix_to_quat

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

__all__ = [
    "AXIS_SIGMA_WARN_DEG",
    "IDENTIFIED_NAME",
    "MAX_RESIDUAL_RATIO",
    "MIN_MODEL_ERROR_M_S2",
    "MIN_RANGE_DEG",
    "NO_MOTION_RANGE_DEG",
    "SIGMA_VECTOR_FLOOR_M",
    "TRIAD_MIN_ANGLE_DEG",
    "UNIT_FRAME_SIGMA_DEG",
    "VECTOR_GUESS_SIGMA_KEY",
    "VECTOR_GUESS_SIGMA_M",
    "VECTOR_SIGMA_WARN_M",
    "VECTOR_UNIDENTIFIABLE_M",
    "YAW_ONLY_DEG",
    "YAW_ONLY_RATIO",
    "IdentifiedJoint",
    "IdentifyResult",
    "IdentifySettings",
    "_Body",
    "_angle_deg",
    "_guess_rotation",
    "_level",
    "_prepare_bodies",
    "_relative",
    "_relative_at_start",
    "_report_joint",
    "_triad",
    "_turned_only_about_gravity",
    "_vec",
    "_windows",
    "complete_mechanism",
    "identify",
    "mechanism_mapping",
    "vector_guess_sigma",
]


def identify(
    mechanism: Mechanism,
    units: dict[str, UnitInput],
    t_ns: IntArray,
    settings: IdentifySettings | None = None,
) -> IdentifyResult:
    """Identify the axes and vectors of every joint of a sketch from its recording.

    The steps, top-down: the per-body signals (:func:`_prepare_bodies`), the stretch of
    motion (:func:`_stretch`), every moving joint's fit (:func:`_fit_joints`), the
    initial orientations and axis signs ground outwards (:func:`_orient_bodies`), and
    each joint's σ, excitation and warnings (:func:`_report_joints`).

    Parameters
    ----------
    mechanism
        The sketch (:func:`imucal.kinematics.mechanism.load_sketch`); given axes and
        vectors are rough starting guesses.
    units
        Unit -> calibrated data on the common time base (``load_inputs(...).units``).
    t_ns
        Shape (K,), int64 ns, the common time base.
    settings
        Options; default :class:`IdentifySettings`.

    Raises
    ------
    IdentifyError
        No usable stretch (too short, nothing but bad samples), a fixed joint without
        vectors in the sketch.
    """
    settings = settings or IdentifySettings()
    notes: list[str] = []
    warnings: list[str] = []
    if t_ns.size < 10:
        raise IdentifyError(f"only {t_ns.size} samples; identify needs a recording of motion")
    rate_hz = 1e9 / float(np.median(np.diff(t_ns)))
    t_s = (t_ns - t_ns[0]) * 1e-9
    guess_sigma = vector_guess_sigma(mechanism, settings)
    bodies = _prepare_bodies(mechanism, units, rate_hz, settings, notes)
    start, stop = _stretch(settings, bodies, t_s, rate_hz, notes)
    priors = _vector_priors(mechanism, units, guess_sigma, notes)
    fitted = _fit_joints(mechanism, bodies, t_s, start, stop, rate_hz, settings, priors)
    oriented = _orient_bodies(mechanism, bodies, fitted, start, rate_hz, notes, warnings)
    joints = _report_joints(mechanism, units, fitted, oriented, settings, priors)
    for ident in joints.values():
        warnings += ident.warnings
    if settings.unit_frame_sigma_deg > 0.0 and any(j.type == "revolute" for j in joints.values()):
        notes.append(
            f"every axis 1 sigma includes a unit-frame accuracy of "
            f"{settings.unit_frame_sigma_deg:g} deg in quadrature (--unit-frame-sigma-deg: "
            "mounting and sensor axes, which no fit to one recording reveals); "
            "excitation.axis_data_sigma_deg is the data's alone"
        )
    quats = {b: matrix_to_quat(r) for b, r in oriented.rotation.items()}
    return IdentifyResult(
        joints=joints,
        initial_orientations=quats,
        stretch_s=(float(t_s[start]), float(t_s[stop - 1])),
        notes=notes,
        warnings=warnings,
        vector_guess_sigma_m=guess_sigma,
    )


def _stretch(
    settings: IdentifySettings,
    bodies: dict[str, _Body],
    t_s: FloatArray,
    rate_hz: float,
    notes: list[str],
) -> tuple[int, int]:
    """The stretch of the recording that identify fits: ``--from``/``--to`` when given,
    else the motion found in the bodies' rates (said in ``notes``).

    Parameters
    ----------
    settings
        ``from_s``/``to_s``, s from the first sample, or ``None``.
    bodies
        Body -> its signals (:func:`_prepare_bodies`).
    t_s
        Shape (K,), s from the first sample.
    rate_hz
        Sample rate, Hz.
    notes
        Appended to.

    Returns
    -------
    start, stop
        Sample range ``[start, stop)``.

    Raises
    ------
    IdentifyError
        The stretch is shorter than 2 s.
    """
    if settings.from_s is None and settings.to_s is None:
        start, stop = motion_stretch([b.omega for b in bodies.values()], rate_hz)
        notes.append(
            f"motion stretch found automatically: {t_s[start]:.2f} s to {t_s[stop - 1]:.2f} s"
        )
    else:
        start = 0 if settings.from_s is None else int(np.searchsorted(t_s, settings.from_s))
        stop = (
            t_s.size
            if settings.to_s is None
            else int(np.searchsorted(t_s, settings.to_s, side="right"))
        )
    if stop - start < max(int(2 * rate_hz), 20):
        raise IdentifyError(
            f"the stretch {t_s[min(start, t_s.size - 1)]:.2f} s to "
            f"{t_s[max(stop - 1, 0)]:.2f} s is shorter than 2 s; give --from/--to around the motion"
        )
    return start, stop


@dataclass
class _Fitted:
    """Every moving joint's fit and what it was fitted on (:func:`_fit_joints`).

    Attributes
    ----------
    fits
        Joint -> its fit (no entry for a fixed joint).
    split
        Revolute joint -> its split-half check (``None`` when too short).
    sides
        Joint -> (parent, child) signals on the stretch, rad/s, rad/s², m/s².
    windows
        Joint -> clean (start, stop) sample ranges, relative to the stretch's start.
    held
        Joint -> how far holding the parent's heading moved the parent's axis, deg
        (only joints whose parent turned only about gravity).
    """

    fits: dict[str, JointFit] = field(default_factory=dict)
    split: dict[str, _SplitHalf | None] = field(default_factory=dict)
    sides: dict[str, tuple[Side, Side]] = field(default_factory=dict)
    windows: dict[str, list[tuple[int, int]]] = field(default_factory=dict)
    held: dict[str, float] = field(default_factory=dict)


def _fit_joints(
    mechanism: Mechanism,
    bodies: dict[str, _Body],
    t_s: FloatArray,
    start: int,
    stop: int,
    rate_hz: float,
    settings: IdentifySettings,
    priors: dict[str, VectorPrior],
) -> _Fitted:
    """Fit every joint that moves (revolute, spherical) on the stretch, in sketch order.

    Parameters
    ----------
    mechanism
        The sketch.
    bodies
        Body -> its signals (:func:`_prepare_bodies`).
    t_s
        Shape (K,), s from the first sample (for messages).
    start, stop
        The stretch, samples ``[start, stop)``.
    rate_hz
        Sample rate, Hz.
    settings
        ``window_s``, the length of a fit window, s.
    priors
        Joint -> the prior of its u (:func:`_vector_priors`).

    Raises
    ------
    IdentifyError
        A joint has no clean stretch of 0.5 s.
    """
    g_n = mechanism.gravity_m_s2
    length = max(int(settings.window_s * rate_hz), 10)
    min_length = max(int(0.5 * rate_hz), 5)
    yaw_only = _turned_only_about_gravity(bodies, start, stop)
    out = _Fitted()
    for joint in mechanism.joints.values():
        if joint.type == "fixed":
            continue
        p_side, c_side, bad = _joint_sides(mechanism, joint, bodies, start, stop)
        windows = _windows(bad, 0, stop - start, length, min_length)
        if not windows:
            raise IdentifyError(
                f"joint {joint.name}: no stretch of 0.5 s without spikes or saturation in "
                f"{t_s[start]:.2f}-{t_s[stop - 1]:.2f} s"
            )
        prior = priors[joint.name]
        u_c0 = prior.child_mean
        u_p0 = None if joint.parent == GROUND else prior.parent_mean
        if joint.type == "revolute":
            fit, split, held = _fit_revolute_joint(
                mechanism, joint, (p_side, c_side), windows, rate_hz, prior, yaw_only
            )
            out.fits[joint.name] = fit
            if held is not None:
                out.held[joint.name] = held
            out.split[joint.name] = split
        else:
            out.fits[joint.name] = fit_spherical(
                p_side,
                c_side,
                windows,
                u_parent0=u_p0,
                u_child0=u_c0,
                gravity_norm=float(np.linalg.norm(g_n)),
                vector_prior=prior,
            )
        out.sides[joint.name] = (p_side, c_side)
        out.windows[joint.name] = windows
    return out


def _joint_sides(
    mechanism: Mechanism, joint: Joint, bodies: dict[str, _Body], start: int, stop: int
) -> tuple[Side, Side, npt.NDArray[np.bool_]]:
    """A joint's parent and child signals on the stretch and its bad samples.

    Parameters
    ----------
    mechanism
        The sketch (its gravity, m/s², frame n, is the ground's specific force's opposite).
    joint
        The joint.
    bodies
        Body -> its signals (:func:`_prepare_bodies`).
    start, stop
        The stretch, samples ``[start, stop)``.

    Returns
    -------
    parent, child
        The sides, N = stop - start samples (the ground: zero rate, −g).
    bad
        Shape (N,), a spike or saturation on either side.
    """
    g_n = mechanism.gravity_m_s2
    child = bodies[joint.child]
    sl = slice(start, stop)
    c_side = Side(child.omega[sl], child.domega[sl], child.force[sl])
    if joint.parent == GROUND:
        n = stop - start
        p_side = Side(np.zeros((n, 3)), np.zeros((n, 3)), np.tile(-g_n, (n, 1)), ground=True)
        bad = child.bad[sl]
    else:
        par = bodies[joint.parent]
        p_side = Side(par.omega[sl], par.domega[sl], par.force[sl])
        bad = child.bad[sl] | par.bad[sl]
    return p_side, c_side, bad


def _axis_guesses(
    mechanism: Mechanism, joint: Joint, parent: Side, child: Side
) -> tuple[list[FloatArray], list[FloatArray], tuple[FloatArray | None, FloatArray | None]]:
    """The starting axes and the axis priors of a revolute joint's fit.

    Parameters
    ----------
    mechanism
        The sketch (its initial orientations carry its axis into the bodies' frames).
    joint
        The revolute joint; its ``axis`` (frame n) is a guess or ``None``.
    parent, child
        The sides on the stretch (their rates, rad/s, give the principal directions).

    Returns
    -------
    parent_guesses, child_guesses
        Candidate axes, shape (3,) each (parent: frame n for the ground); the sketch's
        first when given.
    priors
        The sketch's axis in the parent's and child's frames, or ``(None, None)``.
    """
    r_c = _guess_rotation(mechanism, joint.child)
    priors: tuple[FloatArray | None, FloatArray | None] = (None, None)
    if joint.axis is not None:
        r_pg = np.eye(3) if joint.parent == GROUND else _guess_rotation(mechanism, joint.parent)
        priors = (r_pg.T @ joint.axis, r_c.T @ joint.axis)
    child_guesses = principal_directions(child.omega)
    if joint.axis is not None:
        child_guesses.insert(0, r_c.T @ joint.axis)
    if joint.parent == GROUND:
        parent_guesses = [joint.axis if joint.axis is not None else np.array([0.0, 0.0, 1.0])]
    else:
        r_p = _guess_rotation(mechanism, joint.parent)
        parent_guesses = principal_directions(parent.omega)
        if joint.axis is not None:
            parent_guesses.insert(0, r_p.T @ joint.axis)
    return parent_guesses, child_guesses, priors


def _fit_revolute_joint(
    mechanism: Mechanism,
    joint: Joint,
    sides: tuple[Side, Side],
    windows: list[tuple[int, int]],
    rate_hz: float,
    prior: VectorPrior,
    yaw_only: set[str],
) -> tuple[JointFit, _SplitHalf | None, float | None]:
    """Fit one revolute joint, hold its parent's heading when the parent turned only
    about gravity, and check the fit on the halves of its windows.

    Parameters
    ----------
    mechanism
        The sketch.
    joint
        The revolute joint.
    sides
        (parent, child) signals on the stretch.
    windows
        Clean (start, stop) sample ranges of the stretch.
    rate_hz
        Sample rate, Hz.
    prior
        The prior of u (:class:`VectorPrior`); its means are the starting u, m, the
        bodies' frames.
    yaw_only
        Bodies that turned only about gravity (:func:`_turned_only_about_gravity`).

    Returns
    -------
    fit
        The fit (the held one when the heading was held).
    split
        The split-half check (:func:`_split_half_axes`).
    held
        How far the hold moved the parent's axis, deg; ``None`` when not held.
    """
    p_side, c_side = sides
    g_n = mechanism.gravity_m_s2
    parent_guesses, child_guesses, priors = _axis_guesses(mechanism, joint, p_side, c_side)
    fit = fit_revolute(
        p_side,
        c_side,
        windows,
        rate_hz,
        axis_parent_guesses=parent_guesses,
        axis_child_guesses=child_guesses,
        u_parent0=None if joint.parent == GROUND else prior.parent_mean,
        u_child0=prior.child_mean,
        gravity_n=g_n,
        axis_priors=priors,
        vector_prior=prior,
    )
    hold = None
    held = None
    first = fit
    if joint.parent in yaw_only and first.axis_child is not None:
        hold = _sketch_heading(mechanism, joint.name, first, p_side)
        # the data are the same with the child's side mirrored about v (the child's
        # axis negated): the child's sign is the one the sketch's frames give
        child_axis = _sketch_child_sign(mechanism, joint, hold[2], first.axis_child)
        fit = fit_revolute(
            p_side,
            c_side,
            windows,
            rate_hz,
            axis_parent_guesses=[hold[2]],
            axis_child_guesses=[child_axis],
            u_parent0=first.u_parent,
            u_child0=first.u_child,
            gravity_n=g_n,
            axis_priors=priors,
            hold_parent_heading=hold[:2],
            vector_prior=prior,
            both_child_signs=False,
        )
        assert first.axis_parent is not None and fit.axis_parent is not None
        held = _angle_deg(first.axis_parent, fit.axis_parent)
    split = _split_half_axes(
        fit,
        p_side,
        c_side,
        windows,
        rate_hz,
        g_n,
        priors,
        None if hold is None else hold[:2],
        prior,
    )
    return fit, split, held


@dataclass
class _Oriented:
    """The bodies' initial orientations and the joints' axes in n (:func:`_orient_bodies`).

    Attributes
    ----------
    rotation
        Body -> shape (3, 3), body frame -> n at the start.
    axis_n
        Revolute joint that moved -> shape (3,), its unit axis in n, sign by the convention.
    flipped
        Revolute joint that moved -> whether the fitted axes were negated for that sign.
    """

    rotation: dict[str, FloatArray] = field(default_factory=dict)
    axis_n: dict[str, FloatArray] = field(default_factory=dict)
    flipped: dict[str, bool] = field(default_factory=dict)


def _orient_bodies(
    mechanism: Mechanism,
    bodies: dict[str, _Body],
    fitted: _Fitted,
    start: int,
    rate_hz: float,
    notes: list[str],
    warnings: list[str],
) -> _Oriented:
    """Initial orientations, ground outwards, and each moved revolute axis in n.

    Parameters
    ----------
    mechanism
        The sketch (bodies in parent-before-child order; its gravity, m/s², frame n).
    bodies
        Body -> its signals (:func:`_prepare_bodies`).
    fitted
        The joints' fits (:func:`_fit_joints`).
    start
        The stretch's first sample.
    rate_hz
        Sample rate, Hz.
    notes, warnings
        Appended to.
    """
    g_n = mechanism.gravity_m_s2
    up_n = -g_n / np.linalg.norm(g_n)
    out = _Oriented()
    for body_name in mechanism.bodies:
        joint = mechanism.parent_joint(body_name)
        body = bodies[body_name]
        fit = fitted.fits.get(joint.name)
        moved = fit is not None and (
            joint.type != "revolute" or fit.angle_range_deg >= NO_MOTION_RANGE_DEG
        )
        if joint.parent == GROUND:
            r = _level(_guess_rotation(mechanism, body_name), body.force_start, up_n)
        elif joint.type == "revolute" and fit is not None and moved:
            r_pc = _relative_from_fit(joint, fit, bodies, fitted, start, rate_hz, body_name, notes)
            r = out.rotation[joint.parent] @ r_pc
        else:
            r_pc = _guess_rotation(mechanism, joint.parent).T @ _guess_rotation(
                mechanism, body_name
            )
            r = _level(out.rotation[joint.parent] @ r_pc, body.force_start, up_n)
            warnings.append(
                f"body {body_name}: heading about gravity relative to {joint.parent} taken "
                f"from the sketch (not observable for a {joint.type} joint"
                + ("" if moved else " that did not move")
                + ")"
            )
        out.rotation[body_name] = r
        if joint.type == "revolute" and fit is not None and fit.axis_child is not None and moved:
            a = r @ fit.axis_child
            if joint.axis is not None:
                flip = bool(a @ joint.axis < 0)
            else:
                flip = bool(a[int(np.argmax(np.abs(a)))] < 0)
            out.flipped[joint.name] = flip
            out.axis_n[joint.name] = -a if flip else a
    return out


def _relative_from_fit(
    joint: Joint,
    fit: JointFit,
    bodies: dict[str, _Body],
    fitted: _Fitted,
    start: int,
    rate_hz: float,
    body_name: str,
    notes: list[str],
) -> FloatArray:
    """The child's frame -> the parent's at the start, from a moved revolute joint's fit.

    From the axis and the specific forces at the start (TRIAD) when both bodies rest
    there and the axis is away from gravity, else from the rates integrated from the
    fit's initial angle (said in ``notes``).

    Parameters
    ----------
    joint
        The revolute joint whose child is ``body_name``.
    fit
        Its fit (axes set).
    bodies
        Body -> its signals (:func:`_prepare_bodies`).
    fitted
        The joints' fits, sides and windows (:func:`_fit_joints`).
    start
        The stretch's first sample.
    rate_hz
        Sample rate, Hz.
    body_name
        The child body.
    notes
        Appended to.

    Returns
    -------
    r_pc
        Shape (3, 3), child frame -> parent frame.
    """
    body = bodies[body_name]
    par = bodies[joint.parent]
    assert fit.axis_child is not None and fit.axis_parent is not None
    ok = (
        body.rest_at_start
        and par.rest_at_start
        and _angle_deg(fit.axis_child, body.force_start) > TRIAD_MIN_ANGLE_DEG
    )
    if ok:
        return _triad(fit.axis_child, body.force_start, fit.axis_parent, par.force_start)
    r_cp = _relative_at_start(
        fit,
        fitted.sides[joint.name],
        fitted.windows[joint.name],
        start,
        rate_hz,
        bodies,
        joint.parent,
        body_name,
    )
    notes.append(
        f"joint {joint.name}: initial angle from the integrated rates (axis "
        "near gravity or no rest at the start)"
    )
    return r_cp.T


def _report_joints(
    mechanism: Mechanism,
    units: dict[str, UnitInput],
    fitted: _Fitted,
    oriented: _Oriented,
    settings: IdentifySettings,
    priors: dict[str, VectorPrior],
) -> dict[str, IdentifiedJoint]:
    """Every joint's identified geometry, σ, excitation and warnings, in sketch order.

    Parameters
    ----------
    mechanism
        The sketch.
    units
        Unit -> calibrated data (its alignment, unit frame -> body frame).
    fitted
        The joints' fits (:func:`_fit_joints`).
    oriented
        The initial orientations and axes in n (:func:`_orient_bodies`).
    settings
        ``unit_frame_sigma_deg``, deg, added to every axis σ in quadrature.
    priors
        Joint -> the prior of its u (:func:`_vector_priors`).
    """
    joints: dict[str, IdentifiedJoint] = {}
    for joint in mechanism.joints.values():
        sh = fitted.split.get(joint.name)
        ident = _report_joint(
            mechanism,
            joint.name,
            fitted.fits.get(joint.name),
            oriented.axis_n.get(joint.name),
            oriented.flipped.get(joint.name, False),
            oriented.rotation,
            units,
            None if sh is None else sh.axis_deg,
            held_parent_heading=fitted.held.get(joint.name),
            unit_frame_sigma_deg=settings.unit_frame_sigma_deg,
            split_half_vectors_m=None if sh is None else sh.vector_diff_m,
            vector_prior=priors.get(joint.name),
        )
        if joint.name in fitted.held and ident.identified:
            _say_heading_held(mechanism, joint, ident)
        joints[joint.name] = ident
    return joints


def _say_heading_held(mechanism: Mechanism, joint: Joint, ident: IdentifiedJoint) -> None:
    """Add to ``ident`` that the axis's heading in the parent came from the sketch.

    Parameters
    ----------
    mechanism
        The sketch.
    joint
        A revolute joint whose parent turned only about gravity.
    ident
        Its report; ``unobservable`` and ``warnings`` are appended to.
    """
    unit = mechanism.bodies[joint.parent].units[0]
    source = (
        "the sketch's axis"
        if joint.axis is not None
        else f"the sketch's initial orientations of {joint.parent} and {joint.child}"
    )
    ident.unobservable.append(
        f"the heading of the axis about gravity in the frame of {unit}: "
        f"{joint.parent} turned only about gravity; taken from {source} "
        f"(1 sigma {AXIS_PRIOR_DEG:g} deg, a sketch guess's), and so is which way round "
        f"{joint.child} sits on it (a half turn about the vertical leaves {unit}'s data "
        f"unchanged)"
    )
    ident.warnings.append(
        f"joint {joint.name}: {joint.parent} turned only about the vertical, so the "
        f"motion does not observe the axis's heading about gravity in {unit}'s frame "
        f"(its gyroscope sees nothing across the vertical, gravity lies along it), nor a "
        f"half turn of {joint.child}'s side about it: both are taken from {source} "
        f"(heading 1 sigma {AXIS_PRIOR_DEG:g} deg; the sketch's frames must be right to "
        f"within 90 deg); tilt or turn {joint.parent} about another axis, or give the "
        f"axis in the sketch with {joint.parent}'s initial_orientation"
    )


def _sketch_heading(
    mechanism: Mechanism, name: str, fit: JointFit, parent: Side
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """The sketch's heading of a joint's axis in a parent that turned only about one
    axis v (near gravity), where the motion does not observe it.

    The guess is the sketch's axis in the parent's frame when the sketch gives one, else
    the fitted child-frame axis carried into the parent's frame by the sketch's initial
    orientations (``R_pᵀ R_c j_c``; identity when absent: the frames as the sketch
    believes them). Returns ``(guess, v, start)``, shape (3,) each, parent frame:
    ``start`` keeps the fitted axis's (observable) tilt from v and takes the guess's
    heading about v.
    """
    joint = mechanism.joints[name]
    assert fit.axis_parent is not None and fit.axis_child is not None
    r_p = _guess_rotation(mechanism, joint.parent)
    if joint.axis is not None:
        guess = r_p.T @ joint.axis
    else:
        guess = r_p.T @ _guess_rotation(mechanism, joint.child) @ fit.axis_child
    guess = guess / np.linalg.norm(guess)
    v = principal_directions(parent.omega)[0]
    jp = fit.axis_parent if float(fit.axis_parent @ guess) >= 0.0 else -fit.axis_parent
    h = guess - (guess @ v) * v
    if np.linalg.norm(h) < 1e-6:  # the guess along v: no heading to take
        return guess, v, jp
    h /= np.linalg.norm(h)
    c = float(np.clip(jp @ v, -1.0, 1.0))
    return guess, v, c * v + math.sqrt(1.0 - c * c) * h


def _sketch_child_sign(
    mechanism: Mechanism, joint: Joint, parent_axis: FloatArray, child_axis: FloatArray
) -> FloatArray:
    """``child_axis`` (child frame) in the sign that makes it the same direction in n
    as ``parent_axis`` (parent frame) through the sketch's initial orientations
    (identity when absent): R_c j_c · R_p j_p ≥ 0.

    For a parent that turned only about one axis v near gravity, the motion cannot tell
    (j_p, j_c) from (j_p, −j_c): a half turn of the child's side about v leaves the
    parent's data unchanged. The sketch's frames decide, as they decide the heading
    (:func:`_sketch_heading`); wrong by more than 90° they choose the mirrored branch.
    """
    r_p = _guess_rotation(mechanism, joint.parent)
    r_c = _guess_rotation(mechanism, joint.child)
    sign = 1.0 if float((r_c @ child_axis) @ (r_p @ parent_axis)) >= 0.0 else -1.0
    return np.asarray(sign * child_axis, dtype=np.float64)


def complete_mechanism(
    mechanism: Mechanism,
    output_dir: Path,
    *,
    time_tolerance_ns: int = 0,
    settings: IdentifySettings | None = None,
) -> tuple[Mechanism, dict[str, Any], IdentifyResult]:
    """Identify a sketch's geometry and return the complete mechanism.

    For callers that hold a sketch in memory (``imucal pipeline``): the logs, noise
    and calibration it names (possibly replaced by the caller) are read with
    ``load_inputs``, identified, and the result is returned three ways: the
    :class:`Mechanism` (paths resolved against ``output_dir``, its ``source`` the file
    ``output_dir / "mechanism.identified.yaml"`` that the caller may write), the mapping
    to write there, and the :class:`IdentifyResult`.

    Raises
    ------
    IdentifyError, InputError
        As :func:`identify` and ``load_inputs``.
    """
    from imucal.estimation.inputs import load_inputs
    from imucal.io.yamlfile import read_yaml
    from imucal.kinematics.mechanism import SCHEMA, parse_mechanism

    inputs = load_inputs(mechanism, time_tolerance_ns=time_tolerance_ns)
    result = identify(mechanism, inputs.units, inputs.t_ns, settings)
    if mechanism.source is None:
        raise IdentifyError("the sketch has no source file to take its keys from")
    data = mechanism_mapping(
        read_yaml(mechanism.source, schema=SCHEMA), result, mechanism, output_dir
    )
    target = output_dir / IDENTIFIED_NAME
    # the relative paths go through output_dir ("../run/imu0.csv"): it must exist
    output_dir.mkdir(parents=True, exist_ok=True)
    complete = parse_mechanism(data, path=target, base_dir=output_dir)
    return complete, data, result


#: File name of the mechanism that ``complete_mechanism``'s callers write.
IDENTIFIED_NAME = "mechanism.identified.yaml"
