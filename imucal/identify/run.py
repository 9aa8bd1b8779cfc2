"""``imucal identify``: joint axes and joint vectors of a mechanism from its recording.

:func:`identify` takes a mechanism *sketch* (bodies, units, joints, logs; axes and
vectors missing or rough guesses) and the calibrated unit data, fits every joint with
:mod:`imucal.identify.joint`, and returns the geometry with 1σ, the excitation of each
quantity and warnings. :func:`mechanism_mapping` turns the result into a complete
``imucal.mechanism/1`` mapping that ``imucal estimate`` reads unchanged.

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
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from imucal.errors import IdentifyError
from imucal.estimation.run import UnitInput
from imucal.identify.joint import (
    VECTOR_PRIOR_M,
    JointFit,
    Side,
    fit_revolute,
    fit_spherical,
    principal_directions,
)
from imucal.identify.signals import clean_unit, derivative, motion_stretch, rest_mask
from imucal.kinematics.mechanism import GROUND, Mechanism
from imucal.kinematics.rotations import matrix_to_quat, quat_from_two_vectors, quat_to_matrix

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

#: Warning thresholds: axis 1σ (deg), u 1σ (m), joint angle range (deg).
AXIS_SIGMA_WARN_DEG = 0.5
VECTOR_SIGMA_WARN_M = 0.005
MIN_RANGE_DEG = 5.0
#: Model check: warn when the accelerometer residual is above this fraction of the
#: residual with u = 0 and above this absolute level, m/s².
MAX_RESIDUAL_RATIO = 0.5
MIN_MODEL_ERROR_M_S2 = 0.1
#: A joint whose angle range is below this is not identified (the sketch is kept).
NO_MOTION_RANGE_DEG = 1.0
#: u with a 1σ above this are "not identifiable from this motion", m (twice the paper's
#: 25 mm initial error: the data then say less about u than a careful sketch would).
VECTOR_UNIDENTIFIABLE_M = 0.05
#: Floor of the filter's initial u deviation written to the mechanism, m.
SIGMA_VECTOR_FLOOR_M = 0.001
#: A body "turned only about gravity": second rate eigenvalue below this fraction of
#: the first, and the main rate direction within this angle of the vertical, deg.
YAW_ONLY_RATIO = 0.01
YAW_ONLY_DEG = 10.0
#: TRIAD needs the axis and gravity this far from parallel, deg.
TRIAD_MIN_ANGLE_DEG = 15.0


@dataclass(frozen=True)
class IdentifySettings:
    """Options of :func:`identify`.

    Attributes
    ----------
    from_s, to_s
        Stretch to fit, s since the first sample; ``None``: found automatically (from
        the first to the last sample where a body turns faster than 0.1 rad/s).
    window_s
        Length of the windows that each get their own rotation constant, s.
    derivative_s
        Width of the Savitzky-Golay window for ω̇, s.
    """

    from_s: float | None = None
    to_s: float | None = None
    window_s: float = 4.0
    derivative_s: float = 0.2


@dataclass(frozen=True)
class IdentifiedJoint:
    """The identified geometry of one joint.

    Attributes
    ----------
    name, type, parent, child
        As in the sketch.
    axis_n
        Shape (3,) unit axis in n at the initial pose (revolute), else ``None``.
    axis_units
        Unit -> shape (3,) axis in that unit's frame (revolute; units of both bodies).
    axis_sigma_deg
        1σ of the axis direction, deg (the largest over the tangent directions and both
        bodies), or ``None``.
    axis_sigmas_deg
        Unit -> that 1σ in the unit's body frame, deg.
    vectors_m
        Unit -> shape (3,) u, m, unit frame (every unit of the joint's bodies).
    vector_sigmas_m
        Unit -> shape (3,) 1σ per component of u, m (the along-axis part excluded for a
        revolute joint: it is unobservable).
    excitation
        Per quantity (``axis``, ``vectors``): the condition number (√ of the ratio of
        the largest to the smallest information singular value, 1 = every direction
        equally excited) and ``*_information_min``, the smallest singular value.
    angle_range_deg, rate_rms_rad_s
        Range of the joint angle over the stretch, deg, and its RMS rate, rad/s.
    residual_rms
        ``gyro`` (rad/s) and ``accel`` (m/s²) robust RMS of the fit's residuals.
    unobservable
        What the data cannot determine (e.g. the along-axis component of u).
    warnings
        Poor excitation, naming the joint and the motion that would fix it.
    identified
        ``False`` when the joint did not move enough and the sketch's guess was kept.
    vectors_identified
        ``False`` when the motion does not determine u (some 1σ above
        :data:`VECTOR_UNIDENTIFIABLE_M`): the u are the sketch's when it gives them, else
        the fit's, held near zero by the weak prior (``joint.VECTOR_PRIOR_M``); their σ
        says how little the data told.
    """

    name: str
    type: str
    parent: str
    child: str
    axis_n: FloatArray | None
    axis_units: dict[str, FloatArray]
    axis_sigma_deg: float | None
    vectors_m: dict[str, FloatArray]
    axis_sigmas_deg: dict[str, float]
    vector_sigmas_m: dict[str, FloatArray]
    excitation: dict[str, float]
    angle_range_deg: float
    rate_rms_rad_s: float
    residual_rms: dict[str, float]
    unobservable: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    identified: bool = True
    vectors_identified: bool = True


@dataclass(frozen=True)
class IdentifyResult:
    """Everything :func:`identify` found.

    Attributes
    ----------
    joints
        Joint name -> :class:`IdentifiedJoint`, sketch order.
    initial_orientations
        Body -> shape (4,) body-to-reference quaternion (w, x, y, z) at the first sample.
    stretch_s
        (from, to) of the fitted stretch, s since the first sample.
    notes
        What was assumed or cleaned (spikes, saturation, biases, the stretch).
    warnings
        Every joint's warnings, and orientation fallbacks.
    """

    joints: dict[str, IdentifiedJoint]
    initial_orientations: dict[str, FloatArray]
    stretch_s: tuple[float, float]
    notes: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)


@dataclass
class _Body:
    omega: FloatArray
    domega: FloatArray
    force: FloatArray
    bad: npt.NDArray[np.bool_]
    force_start: FloatArray
    rest_at_start: bool


def _windows(
    bad: npt.NDArray[np.bool_], start: int, stop: int, length: int, min_length: int
) -> list[tuple[int, int]]:
    out: list[tuple[int, int]] = []
    k = start
    while k < stop:
        if bad[k]:
            k += 1
            continue
        j = k
        while j < stop and not bad[j]:
            j += 1
        for s in range(k, j, length):
            e = min(s + length, j)
            if e - s >= min_length:
                out.append((s, e))
            elif out and out[-1][1] == s:
                out[-1] = (out[-1][0], e)
        k = j
    return out


def _prepare_bodies(
    mechanism: Mechanism,
    units: dict[str, UnitInput],
    rate_hz: float,
    settings: IdentifySettings,
    notes: list[str],
) -> dict[str, _Body]:
    g_norm = float(np.linalg.norm(mechanism.gravity_m_s2))
    width = max(round(settings.derivative_s * rate_hz) | 1, 5)
    out: dict[str, _Body] = {}
    for body in mechanism.bodies.values():
        first = body.units[0]
        rate_unit = next(u for u in body.units if units[u].gyro_rad_s is not None)
        cl_first = clean_unit(
            units[first].gyro_rad_s, units[first].accel_m_s2, rate_hz, width // 2, g_norm
        )
        cl_rate = (
            cl_first
            if rate_unit == first
            else clean_unit(
                units[rate_unit].gyro_rad_s,
                units[rate_unit].accel_m_s2,
                rate_hz,
                width // 2,
                g_norm,
            )
        )
        for unit, cl in {first: cl_first, rate_unit: cl_rate}.items():
            if cl.n_spikes or cl.n_saturated:
                notes.append(
                    f"{unit}: {cl.n_spikes} spike and {cl.n_saturated} saturated samples kept "
                    "out of the fit (bridged for integration)"
                )
            if np.any(cl.gyro_bias_rad_s):
                b = cl.gyro_bias_rad_s
                notes.append(
                    f"{unit}: gyro bias from the rests removed ({b[0]:.2e}, {b[1]:.2e}, "
                    f"{b[2]:.2e}) rad/s"
                )
            elif cl.gyro_rad_s is not None:
                notes.append(f"{unit}: no rest of 0.5 s found; gyro bias not removed")
        assert cl_rate.gyro_rad_s is not None
        omega_raw = cl_rate.gyro_rad_s @ units[rate_unit].alignment.T
        omega, domega = derivative(omega_raw, rate_hz, width)
        rest = rest_mask(cl_first.gyro_rad_s, cl_first.accel_m_s2, rate_hz, g_norm, min_rest_s=0.1)
        if rest[0]:
            n = int(np.argmin(rest)) if not rest.all() else rest.size
            n = min(n, int(2 * rate_hz))
            force_start = cl_first.accel_m_s2[:n].mean(axis=0)
        else:
            force_start = cl_first.accel_m_s2[: max(int(0.1 * rate_hz), 1)].mean(axis=0)
        out[body.name] = _Body(
            omega=omega,
            domega=domega,
            force=cl_first.accel_m_s2,
            bad=cl_first.bad | cl_rate.bad,
            force_start=force_start,
            rest_at_start=bool(rest[0]),
        )
    return out


def _guess_rotation(mechanism: Mechanism, body: str) -> FloatArray:
    q = mechanism.bodies[body].initial_orientation
    return np.eye(3) if q is None else quat_to_matrix(q)


def _angle_deg(a: FloatArray, b: FloatArray) -> float:
    c = float(abs(a @ b) / (np.linalg.norm(a) * np.linalg.norm(b)))
    return math.degrees(math.acos(min(c, 1.0)))


def _triad(a1: FloatArray, a2: FloatArray, b1: FloatArray, b2: FloatArray) -> FloatArray:
    """Rotation R with R a1 = b1 exactly and R a2 as close to b2 as possible."""

    def frame(v1: FloatArray, v2: FloatArray) -> FloatArray:
        t1 = v1 / np.linalg.norm(v1)
        t2 = np.cross(t1, v2)
        t2 /= np.linalg.norm(t2)
        return np.column_stack([t1, t2, np.cross(t1, t2)])

    return frame(b1, b2) @ frame(a1, a2).T


def _level(r_guess: FloatArray, force_body: FloatArray, up_n: FloatArray) -> FloatArray:
    """r_guess corrected by the shortest rotation that maps the body's force onto up."""
    correction = quat_to_matrix(quat_from_two_vectors(r_guess @ force_body, up_n))
    return correction @ r_guess


def identify(
    mechanism: Mechanism,
    units: dict[str, UnitInput],
    t_ns: IntArray,
    settings: IdentifySettings | None = None,
) -> IdentifyResult:
    """Identify the axes and vectors of every joint of a sketch from its recording.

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
    bodies = _prepare_bodies(mechanism, units, rate_hz, settings, notes)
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
    g_n = mechanism.gravity_m_s2
    up_n = -g_n / np.linalg.norm(g_n)
    length = max(int(settings.window_s * rate_hz), 10)
    min_length = max(int(0.5 * rate_hz), 5)
    fits: dict[str, JointFit] = {}
    split: dict[str, tuple[float, float] | None] = {}
    sides: dict[str, tuple[Side, Side]] = {}
    wins_of: dict[str, list[tuple[int, int]]] = {}
    for joint in mechanism.joints.values():
        child = bodies[joint.child]
        if joint.type == "fixed":
            continue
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
        windows = _windows(bad, 0, stop - start, length, min_length)
        if not windows:
            raise IdentifyError(
                f"joint {joint.name}: no stretch of 0.5 s without spikes or saturation in "
                f"{t_s[start]:.2f}-{t_s[stop - 1]:.2f} s"
            )
        first_c = mechanism.bodies[joint.child].units[0]
        u_c0 = joint.vectors_m.get(first_c, np.zeros(3))
        u_p0 = None
        if joint.parent != GROUND:
            u_p0 = joint.vectors_m.get(mechanism.bodies[joint.parent].units[0], np.zeros(3))
        if joint.type == "revolute":
            r_c = _guess_rotation(mechanism, joint.child)
            priors: tuple[FloatArray | None, FloatArray | None] = (None, None)
            if joint.axis is not None:
                r_pg = (
                    np.eye(3)
                    if joint.parent == GROUND
                    else _guess_rotation(mechanism, joint.parent)
                )
                priors = (r_pg.T @ joint.axis, r_c.T @ joint.axis)
            child_guesses = principal_directions(c_side.omega)
            if joint.axis is not None:
                child_guesses.insert(0, r_c.T @ joint.axis)
            if joint.parent == GROUND:
                parent_guesses = [
                    joint.axis if joint.axis is not None else np.array([0.0, 0.0, 1.0])
                ]
            else:
                r_p = _guess_rotation(mechanism, joint.parent)
                parent_guesses = principal_directions(p_side.omega)
                if joint.axis is not None:
                    parent_guesses.insert(0, r_p.T @ joint.axis)
            fits[joint.name] = fit_revolute(
                p_side,
                c_side,
                windows,
                rate_hz,
                axis_parent_guesses=parent_guesses,
                axis_child_guesses=child_guesses,
                u_parent0=u_p0,
                u_child0=u_c0,
                gravity_n=g_n,
                axis_priors=priors,
            )
            split[joint.name] = _split_half_axes(
                fits[joint.name], p_side, c_side, windows, rate_hz, g_n, priors
            )
        else:
            fits[joint.name] = fit_spherical(
                p_side,
                c_side,
                windows,
                u_parent0=u_p0,
                u_child0=u_c0,
                gravity_norm=float(np.linalg.norm(g_n)),
            )
        sides[joint.name] = (p_side, c_side)
        wins_of[joint.name] = windows

    # Initial orientations, ground outwards.
    rotation: dict[str, FloatArray] = {}
    axis_n: dict[str, FloatArray] = {}
    flipped: dict[str, bool] = {}
    for body_name in mechanism.bodies:
        joint = mechanism.parent_joint(body_name)
        body = bodies[body_name]
        r_guess = _guess_rotation(mechanism, body_name)
        fit = fits.get(joint.name)
        moved = fit is not None and (
            joint.type != "revolute" or fit.angle_range_deg >= NO_MOTION_RANGE_DEG
        )
        if joint.parent == GROUND:
            r = _level(r_guess, body.force_start, up_n)
        else:
            r_p = rotation[joint.parent]
            par = bodies[joint.parent]
            if joint.type == "revolute" and fit is not None and moved:
                assert fit.axis_child is not None and fit.axis_parent is not None
                ok = (
                    body.rest_at_start
                    and par.rest_at_start
                    and _angle_deg(fit.axis_child, body.force_start) > TRIAD_MIN_ANGLE_DEG
                )
                if ok:
                    r_pc = _triad(
                        fit.axis_child, body.force_start, fit.axis_parent, par.force_start
                    )
                else:
                    r_pc = _relative_at_start(
                        fit,
                        sides[joint.name],
                        wins_of[joint.name],
                        start,
                        rate_hz,
                        bodies,
                        joint.parent,
                        body_name,
                    ).T
                    notes.append(
                        f"joint {joint.name}: initial angle from the integrated rates (axis "
                        "near gravity or no rest at the start)"
                    )
                r = r_p @ r_pc
            else:
                r_pc = _guess_rotation(mechanism, joint.parent).T @ r_guess
                r = _level(r_p @ r_pc, body.force_start, up_n)
                warnings.append(
                    f"body {body_name}: heading about gravity relative to {joint.parent} taken "
                    f"from the sketch (not observable for a {joint.type} joint"
                    + ("" if moved else " that did not move")
                    + ")"
                )
        rotation[body_name] = r
        if joint.type == "revolute" and fit is not None and fit.axis_child is not None and moved:
            a = r @ fit.axis_child
            if joint.axis is not None:
                flip = bool(a @ joint.axis < 0)
            else:
                flip = bool(a[int(np.argmax(np.abs(a)))] < 0)
            flipped[joint.name] = flip
            axis_n[joint.name] = -a if flip else a

    yaw_only = _turned_only_about_gravity(bodies, start, stop)
    joints: dict[str, IdentifiedJoint] = {}
    for joint in mechanism.joints.values():
        ident = _report_joint(
            mechanism,
            joint.name,
            fits.get(joint.name),
            axis_n.get(joint.name),
            flipped.get(joint.name, False),
            rotation,
            units,
            split.get(joint.name),
        )
        if joint.type == "revolute" and joint.parent in yaw_only and ident.identified:
            unit = mechanism.bodies[joint.parent].units[0]
            ident.unobservable.append(
                f"the heading of the axis about gravity in the frame of {unit}: "
                f"{joint.parent} turned only about gravity"
            )
            ident.warnings.append(
                f"joint {joint.name}: {joint.parent} turned only about the vertical, so the "
                f"axis's direction about gravity in {unit}'s frame rests on small dynamic "
                "accelerations and its sigma is optimistic: tilt or turn "
                f"{joint.parent} about another axis, or give the axis in the sketch with "
                f"{joint.parent}'s initial_orientation"
            )
        joints[joint.name] = ident
        warnings += ident.warnings
    quats = {b: matrix_to_quat(r) for b, r in rotation.items()}
    return IdentifyResult(
        joints=joints,
        initial_orientations=quats,
        stretch_s=(float(t_s[start]), float(t_s[stop - 1])),
        notes=notes,
        warnings=warnings,
    )


def _split_half_axes(
    fit: JointFit,
    parent: Side,
    child: Side,
    windows: list[tuple[int, int]],
    rate_hz: float,
    gravity_n: FloatArray,
    priors: tuple[FloatArray | None, FloatArray | None],
) -> tuple[float, float] | None:
    """Angle between the axes fitted on the first and on the second half of the windows,
    in the parent's and in the child's frame, deg (``None`` with fewer than 2 windows).

    An empirical check of the axis 1σ: the halves see different motion, so model errors
    that the information matrix of the whole fit cannot reveal (a u the motion does not
    determine, an axis direction excited only through them) make them disagree. Each
    half starts from the whole fit's axes and u.
    """
    if len(windows) < 2 or fit.axis_parent is None or fit.axis_child is None:
        return None
    half = len(windows) // 2
    axes: list[tuple[FloatArray, FloatArray]] = []
    for part in (windows[:half], windows[half:]):
        f = fit_revolute(
            parent,
            child,
            part,
            rate_hz,
            axis_parent_guesses=[fit.axis_parent],
            axis_child_guesses=[fit.axis_child],
            u_parent0=fit.u_parent,
            u_child0=fit.u_child,
            gravity_n=gravity_n,
            axis_priors=priors,
        )
        assert f.axis_parent is not None and f.axis_child is not None
        axes.append((f.axis_parent, f.axis_child))

    def angle(a: FloatArray, b: FloatArray) -> float:  # sign-free
        return math.degrees(math.acos(min(1.0, abs(float(a @ b)))))

    return angle(axes[0][0], axes[1][0]), angle(axes[0][1], axes[1][1])


def _turned_only_about_gravity(bodies: dict[str, _Body], start: int, stop: int) -> set[str]:
    """Bodies whose rate over the stretch is along one direction within
    :data:`YAW_ONLY_DEG` of the (mean) vertical in their frame."""
    out: set[str] = set()
    for name, body in bodies.items():
        omega = body.omega[start:stop]
        vals, vecs = np.linalg.eigh(omega.T @ omega)
        if vals[-1] <= 0.0 or vals[-2] > YAW_ONLY_RATIO * vals[-1]:
            continue
        up = body.force[start:stop].mean(axis=0)
        if np.linalg.norm(up) > 0 and _angle_deg(vecs[:, -1], up) < YAW_ONLY_DEG:
            out.add(name)
    return out


def _relative_at_start(
    fit: JointFit,
    sides: tuple[Side, Side],
    windows: list[tuple[int, int]],
    start: int,
    rate_hz: float,
    bodies: dict[str, _Body],
    parent: str,
    child: str,
) -> FloatArray:
    """R_cp (parent -> child) at the first sample, from window 0's φ and the rates."""
    assert fit.basis_parent is not None and fit.basis_child is not None
    jp, jc = fit.basis_parent[:, 0], fit.basis_child[:, 0]
    s0 = start + windows[0][0]
    rel = bodies[child].omega[: s0 + 1] @ jc - bodies[parent].omega[: s0 + 1] @ jp
    theta = float(np.trapezoid(rel, dx=1.0 / rate_hz)) if rel.size > 1 else 0.0
    phi = float(fit.phi0_rad[0]) + theta  # φ(t0) = φ_w − (θ(t0) − θ(s0))
    c, s = math.cos(phi), math.sin(phi)
    rot = np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])
    return np.asarray(fit.basis_child @ rot @ fit.basis_parent.T)


def _report_joint(
    mechanism: Mechanism,
    name: str,
    fit: JointFit | None,
    axis_n: FloatArray | None,
    flipped: bool,
    rotation: dict[str, FloatArray],
    units: dict[str, UnitInput],
    split_half_deg: tuple[float, float] | None = None,
) -> IdentifiedJoint:
    joint = mechanism.joints[name]
    unit_list: list[str] = []
    if joint.parent != GROUND:
        unit_list += list(mechanism.bodies[joint.parent].units)
    unit_list += list(mechanism.bodies[joint.child].units)
    if fit is None:  # fixed joint: the sketch's vectors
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
    warnings: list[str] = []
    unobservable: list[str] = []
    identified = True
    revolute = joint.type == "revolute"
    if revolute and fit.angle_range_deg < NO_MOTION_RANGE_DEG:
        identified = False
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
    axis_sigma = None
    excitation: dict[str, float] = {}
    axis_sigmas: dict[str, float] = {}
    if revolute:
        sides = [("axis_child", joint.child)]
        if joint.parent != GROUND:
            sides.append(("axis_parent", joint.parent))
        for key, body_name in sides:
            worst = float(np.linalg.eigvalsh(fit.cov[key]).max())
            sigma_deg = math.degrees(math.sqrt(max(worst, 0.0)))
            if split_half_deg is not None:
                # the two halves' estimates differ by ~2σ of the whole's (each half has
                # √2 σ): model errors the information matrix does not see show up here
                half = split_half_deg[0 if key == "axis_parent" else 1]
                sigma_deg = max(sigma_deg, 0.5 * half)
            for unit in mechanism.bodies[body_name].units:
                axis_sigmas[unit] = sigma_deg
        axis_sigma = max(axis_sigmas.values())
        sv = np.concatenate([fit.information_sv[k] for k, _ in sides])
        excitation["axis_condition"] = float(math.sqrt(sv.max() / max(sv.min(), 1e-300)))
        excitation["axis_information_min"] = float(sv.min())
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
    keys = [k for k in ("u_parent", "u_child") if k in fit.information_sv]
    svs = np.concatenate([fit.information_sv[k] for k in keys])
    excitation["vectors_condition"] = float(math.sqrt(svs.max() / max(svs.min(), 1e-300)))
    excitation["vectors_information_min"] = float(svs.min())
    u_sigma_max = max(float(np.max(s)) for s in sigmas.values())
    ratio = fit.residual_rms["accel"] / max(fit.residual_rms["accel_without_u"], 1e-12)
    excitation["residual_ratio"] = ratio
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
    if revolute and identified and axis_sigma is not None and axis_sigma > AXIS_SIGMA_WARN_DEG:
        worst_unit = max(axis_sigmas, key=lambda u: axis_sigmas[u])
        body_name = mechanism.body_of(worst_unit)
        warnings.append(
            f"joint {name}: axis poorly determined in the frame of {worst_unit} (1 sigma "
            f"{axis_sigma:.2f} deg): turn the joint through larger angles, faster, while "
            f"{body_name} also turns about axes other than gravity and the joint's"
        )
    vectors_identified = identified and u_sigma_max <= VECTOR_UNIDENTIFIABLE_M
    if identified and not vectors_identified:
        kept = all(u in joint.vectors_m for u in unit_list)
        if kept:
            vectors = {u: joint.vectors_m[u] for u in unit_list}
        unobservable.append(
            f"the vectors u (1 sigma up to {1e3 * u_sigma_max:.0f} mm): the motion's "
            "accelerations about the joint are too small to locate it"
        )
        warnings.append(
            f"joint {name}: the vectors u are NOT identifiable from this motion (1 sigma up "
            f"to {1e3 * u_sigma_max:.0f} mm, above {1e3 * VECTOR_UNIDENTIFIABLE_M:.0f} mm; RMS "
            f"rate {fit.rate_rms_rad_s:.3f} rad/s): "
            + (
                "the sketch's vectors are kept"
                if kept
                else "they are the fit's, held near the units by a weak prior "
                f"(0 +- {VECTOR_PRIOR_M:g} m), so give them in the sketch if you know them"
            )
            + "; estimate starts from them with that sigma (filter.sigma_vector_initial_m); "
            "swing the joint faster and change speed often to identify them"
        )
    elif identified and u_sigma_max > VECTOR_SIGMA_WARN_M:
        motion = (
            "rotate it about all three axes, with changes of speed"
            if joint.type == "spherical"
            else "swing it faster and change speed often (centripetal and tangential "
            "acceleration about the joint)"
        )
        warnings.append(
            f"joint {name}: vectors poorly determined (1 sigma up to {1e3 * u_sigma_max:.1f} mm): "
            + motion
        )
    if not identified:
        vectors = {u: joint.vectors_m[u] for u in unit_list if u in joint.vectors_m} or vectors
        axis_n = joint.axis if joint.axis is not None else axis_n
    return IdentifiedJoint(
        name=name,
        type=joint.type,
        parent=joint.parent,
        child=joint.child,
        axis_n=axis_n,
        axis_units=axis_units,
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
    )


def _vec(v: FloatArray, digits: int = 6) -> list[float]:
    return [round(float(x), digits) + 0.0 for x in v]


def _relative(path: Path, output_dir: Path) -> str:
    return os.path.relpath(path.resolve(), output_dir.resolve())


def mechanism_mapping(
    sketch_data: dict[str, Any], result: IdentifyResult, mechanism: Mechanism, output_dir: Path
) -> dict[str, Any]:
    """The complete ``imucal.mechanism/1`` mapping: the sketch with the identified
    geometry filled in.

    Written: every body's ``initial_orientation``, every revolute joint's ``axis``,
    every joint's ``vectors``; ``filter.sigma_vector_initial_m`` (the largest
    observable 1σ of u, at least 1 mm) unless the sketch sets it; and an ``identify:``
    section with the σ, excitation, unobservable parts and warnings per joint. Paths
    (logs, reference, noise, calibration) are rewritten relative to ``output_dir``, the
    folder the file will be written to.
    """
    data: dict[str, Any] = {"schema": "imucal.mechanism/1"}
    data.update((k, v) for k, v in sketch_data.items() if k != "schema")
    data["logs"] = {u: _relative(p, output_dir) for u, p in mechanism.logs.items()}
    for key in ("reference", "calibration"):
        value = getattr(mechanism, key)
        if value is not None:
            data[key] = _relative(value, output_dir)
    if mechanism.noise is not None:
        data["noise"] = _relative(mechanism.noise, output_dir)
    elif mechanism.noise_files:
        data["noise"] = {u: _relative(p, output_dir) for u, p in mechanism.noise_files.items()}
    bodies = {k: dict(v) for k, v in data["bodies"].items()}
    for name, q in result.initial_orientations.items():
        bodies[name]["initial_orientation"] = _vec(q, 9)
    data["bodies"] = bodies
    joints = {k: dict(v) for k, v in data["joints"].items()}
    section: dict[str, Any] = {
        "stretch_s": [round(result.stretch_s[0], 3), round(result.stretch_s[1], 3)],
        "joints": {},
    }
    sigma_max = 0.0
    for name, ident in result.joints.items():
        if ident.axis_n is not None:
            joints[name]["axis"] = _vec(ident.axis_n, 9)
        joints[name]["vectors"] = {u: _vec(v) for u, v in ident.vectors_m.items()}
        entry: dict[str, Any] = {
            "identified": ident.identified,
            "vectors_identified": ident.vectors_identified,
        }
        if ident.axis_sigma_deg is not None:
            entry["axis_sigma_deg"] = round(ident.axis_sigma_deg, 4)
            entry["axis_sigmas_deg"] = {u: round(v, 4) for u, v in ident.axis_sigmas_deg.items()}
        if ident.axis_units:
            entry["axis_units"] = {u: _vec(v, 6) for u, v in ident.axis_units.items()}
        if ident.vector_sigmas_m:
            entry["vector_sigmas_m"] = {u: _vec(s, 6) for u, s in ident.vector_sigmas_m.items()}
            if ident.identified:
                sigma_max = max(
                    sigma_max, *(float(np.max(s)) for s in ident.vector_sigmas_m.values())
                )
        if ident.excitation:
            entry["excitation"] = {k: float(f"{v:.4g}") for k, v in ident.excitation.items()}
        if not math.isnan(ident.angle_range_deg):
            entry["angle_range_deg"] = round(ident.angle_range_deg, 2)
            entry["rate_rms_rad_s"] = round(ident.rate_rms_rad_s, 4)
        if ident.residual_rms:
            entry["residual_rms"] = {k: float(f"{v:.4g}") for k, v in ident.residual_rms.items()}
        if ident.unobservable:
            entry["unobservable"] = list(ident.unobservable)
        if ident.warnings:
            entry["warnings"] = list(ident.warnings)
        section["joints"][name] = entry
    data["joints"] = joints
    filt = dict(data.get("filter") or {})
    if "sigma_vector_initial_m" not in filt:
        filt["sigma_vector_initial_m"] = round(max(sigma_max, SIGMA_VECTOR_FLOOR_M), 6)
    data["filter"] = filt
    if result.notes:
        section["notes"] = list(result.notes)
    if result.warnings:
        section["warnings"] = list(result.warnings)
    data["identify"] = section
    return data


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
