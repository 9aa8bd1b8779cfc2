"""Forward kinematics of a mechanism tree from joint angles, through its nominal geometry.

This is how the encoder reference (SPEC §2) becomes positions, velocities and
orientations of every unit and body, as the paper's Figs. 8-10 do.

Conventions
-----------
- Joints whose parent is ``ground`` are at the origin of the reference frame n, at rest.
- A body's orientation is that of its first unit's frame, R (body -> n). At the initial
  pose (the first sample) it is the mechanism's ``initial_orientation`` (identity when
  absent).
- A revolute joint's axis is fixed in both bodies; in the parent's frame it is
  a_p = R_p0ᵀ a, with a the axis in n at the initial pose. The joint angle θ is the
  rotation of the child relative to the parent about a_p (right-handed), zero when the
  two first-unit frames coincide up to the fixed, non-axial part of their initial
  relative orientation: with R_rel0 = R_p0ᵀ R_c0 = Rot(a_p, φ0) · Res (swing-twist),

      R_c(t) = R_p(t) · Rot(a_p, θ(t)) · Res.

  When every frame is aligned with n at the initial pose (the SPEC default), Res = I and
  θ is the encoder angle with zero at "frames aligned".
- A fixed joint keeps R_rel0; a spherical joint cannot be driven by one angle and is
  rejected.
- Unit n on body c hangs at r_n = c_l − R_c A_1n ū_n^l from the centre c_l of the body's
  parent joint l (ū from the mechanism's ``vectors`` or given ``vectors``; A_1n the
  alignment, identity by default). The centre of a joint l whose parent is body p is
  c_l = mean over p's units m of (r_m + R_p A_1m ū_m^l) — one point when the vectors are
  consistent.
- Velocities come from the joint rates θ̇ = dθ/dt by the chain rule
  (ω_c = ω_p + R_p a_p θ̇, v_n = v_c − ω_c × (R_c A_1n ū_n)), not by differencing
  positions. θ̇ is a Savitzky-Golay derivative (cubic, window ``derivative_window_s``)
  of the unwrapped angles on a uniform time base (central differences on a non-uniform
  one), which keeps encoder quantisation from dominating the velocities.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from imucal.errors import InputError, MechanismError
from imucal.io.reference import JointAngles
from imucal.kinematics.mechanism import GROUND, Mechanism
from imucal.kinematics.rotations import matrix_to_quat, quat_to_matrix, skew

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

#: Default width of the Savitzky-Golay derivative window for joint rates, s.
DERIVATIVE_WINDOW_S = 0.2
SAVGOL_ORDER = 3


@dataclass(frozen=True)
class ForwardKinematics:
    """Kinematics of every body and unit over time.

    Attributes
    ----------
    t_ns
        Shape (K,), int64 ns.
    joint_angles_rad
        Revolute joint -> shape (K,) angle θ, rad (as given).
    joint_rates_rad_s
        Revolute joint -> shape (K,) θ̇, rad/s.
    positions_m
        Unit -> shape (K, 3), m, in the reference frame.
    velocities_m_s
        Unit -> shape (K, 3), m/s, in the reference frame.
    orientations
        Body -> shape (K, 4), body-to-reference quaternion (w, x, y, z).
    angular_velocities_rad_s
        Body -> shape (K, 3), rad/s, in the reference frame.
    joint_centres_m
        Joint -> shape (K, 3), m, in the reference frame.
    """

    t_ns: IntArray
    joint_angles_rad: dict[str, FloatArray]
    joint_rates_rad_s: dict[str, FloatArray]
    positions_m: dict[str, FloatArray]
    velocities_m_s: dict[str, FloatArray]
    orientations: dict[str, FloatArray]
    angular_velocities_rad_s: dict[str, FloatArray]
    joint_centres_m: dict[str, FloatArray]


def axis_rotation(axis: FloatArray, angle_rad: FloatArray) -> FloatArray:
    """Rotation matrices about one unit ``axis`` (3,) by angles (K,) -> (K, 3, 3)."""
    k = skew(axis)
    k2 = k @ k
    s = np.sin(angle_rad)[:, None, None]
    c = np.cos(angle_rad)[:, None, None]
    out: FloatArray = np.eye(3) + s * k + (1.0 - c) * k2
    return out


def twist_angle(rotation: FloatArray, axis: FloatArray) -> float:
    """Angle (rad) of the twist of ``rotation`` (3, 3) about unit ``axis`` (swing-twist)."""
    q = matrix_to_quat(rotation)
    return float(2.0 * np.arctan2(float(np.dot(q[1:], axis)), float(q[0])))


def savgol_derivative(y: FloatArray, window: int, order: int, delta: float) -> FloatArray:
    """First derivative of ``y`` (K,) by a Savitzky-Golay filter, per unit of ``delta``.

    The numbers of ``scipy.signal.savgol_filter(y, window, order, deriv=1, delta=delta,
    mode="interp")`` (to round-off), without importing scipy.signal (0.4 s of CPU, with
    scipy.stats, at every ``imucal estimate`` that has a reference): in the interior
    the least-squares polynomial of degree ``order`` over the ``window`` (odd) samples
    centred on each sample, differentiated at the centre (one correlation); within half
    a window of either end the derivative of the polynomial fitted to the first (last)
    ``window`` samples. Requires ``order < window <= K``.
    """
    n, half = y.shape[0], window // 2
    offsets = np.arange(-half, half + 1, dtype=np.float64)
    weights = np.linalg.pinv(offsets[:, None] ** np.arange(order + 1))[1] / delta
    out = np.empty(n)
    out[half : n - half] = np.correlate(y, weights, mode="valid")
    x = np.arange(window, dtype=np.float64)
    poly = np.polynomial.polynomial
    for fit, at in ((slice(0, window), slice(0, half)), (slice(n - window, n), slice(n - half, n))):
        slope = poly.polyder(poly.polyfit(x, y[fit], order))
        out[at] = poly.polyval(x[:half] if at.start == 0 else x[window - half :], slope) / delta
    return out


def angle_rate(t_ns: IntArray, angle_rad: FloatArray, window_s: float) -> FloatArray:
    """Time derivative (rad/s) of an angle series (K,), see the module notes."""
    n = angle_rad.shape[0]
    if n < 2:
        return np.zeros(n)
    theta = np.unwrap(angle_rad)
    t_s = (t_ns - t_ns[0]).astype(np.float64) * 1e-9
    dt = np.diff(t_s)
    median = float(np.median(dt))
    window = round(window_s / median) if median > 0 else 0
    window += 1 - window % 2  # odd
    uniform = bool(np.all(np.abs(dt - median) <= 1e-3 * median))
    if uniform and window > SAVGOL_ORDER + 1 and n >= window:
        return savgol_derivative(theta, window, SAVGOL_ORDER, median)
    gradient: FloatArray = np.gradient(theta, t_s)
    return gradient


def forward_kinematics(
    mechanism: Mechanism,
    angles: JointAngles,
    *,
    vectors_m: Mapping[str, Mapping[str, FloatArray]] | None = None,
    alignments: Mapping[str, FloatArray] | None = None,
    derivative_window_s: float = DERIVATIVE_WINDOW_S,
    source: str | None = None,
) -> ForwardKinematics:
    """Positions, velocities and orientations from joint angles.

    Parameters
    ----------
    mechanism
        The mechanism (tree, axes, initial orientations, vectors).
    angles
        Joint angles (K,) per revolute joint, rad, on times ``angles.t_ns``.
    vectors_m
        Joint -> unit -> (3,) vector from the unit to the joint, m, unit frame, used
        instead of the mechanism's (e.g. the true or measured nominal geometry). Joints
        or units missing here keep the mechanism's.
    alignments
        Unit -> (3, 3) A_1n (unit frame -> body's first unit's frame); identity for
        units missing here.
    derivative_window_s
        Savitzky-Golay window for the joint rates, s.
    source
        Name of the angle source for messages (e.g. the reference file).

    Raises
    ------
    InputError
        A revolute joint without angles.
    MechanismError
        A spherical joint (one angle cannot drive it).
    """
    t_ns = np.asarray(angles.t_ns, dtype=np.int64)
    n = t_ns.shape[0]
    vectors = {
        name: {
            unit: np.asarray((vectors_m or {}).get(name, {}).get(unit, vec), dtype=np.float64)
            for unit, vec in joint.vectors_m.items()
        }
        for name, joint in mechanism.joints.items()
    }
    align = {u: np.asarray((alignments or {}).get(u, np.eye(3))) for u in mechanism.units()}

    rot: dict[str, FloatArray] = {}  # body -> (K, 3, 3)
    omega: dict[str, FloatArray] = {}  # body -> (K, 3)
    r0: dict[str, FloatArray] = {}  # body -> (3, 3), initial orientation
    positions: dict[str, FloatArray] = {}
    velocities: dict[str, FloatArray] = {}
    centres: dict[str, FloatArray] = {}
    used_angles: dict[str, FloatArray] = {}
    rates: dict[str, FloatArray] = {}

    for body_name, body in mechanism.bodies.items():
        joint = mechanism.parent_joint(body_name)
        q0 = body.initial_orientation
        r0[body_name] = np.eye(3) if q0 is None else quat_to_matrix(q0)
        if joint.parent == GROUND:
            r_p = np.broadcast_to(np.eye(3), (n, 3, 3))
            w_p = np.zeros((n, 3))
            r_p0 = np.eye(3)
            centre = np.zeros((n, 3))
            centre_v = np.zeros((n, 3))
        else:
            parent = mechanism.bodies[joint.parent]
            r_p, w_p, r_p0 = rot[parent.name], omega[parent.name], r0[parent.name]
            points = []
            point_v = []
            for unit in parent.units:
                arm = np.einsum("kij,j->ki", r_p, align[unit] @ vectors[joint.name][unit])
                points.append(positions[unit] + arm)
                point_v.append(velocities[unit] + np.cross(w_p, arm))
            centre = np.mean(points, axis=0)
            centre_v = np.mean(point_v, axis=0)
        rel0 = r_p0.T @ r0[body_name]
        if joint.type == "spherical":
            raise MechanismError(
                "a spherical joint cannot be driven by one joint angle; joint-angle "
                "references and forward kinematics need revolute or fixed joints",
                path=mechanism.source,
                key=f"joints.{joint.name}.type",
            )
        if joint.type == "fixed":
            r_c = np.einsum("kij,jl->kil", r_p, rel0)
            w_c = w_p.copy()
        else:
            if joint.name not in angles.angles_rad:
                raise InputError(
                    f"no angles for revolute joint {joint.name!r} (columns: "
                    f"{', '.join(angles.angles_rad) or 'none'})",
                    path=source,
                )
            assert joint.axis is not None
            theta = np.asarray(angles.angles_rad[joint.name], dtype=np.float64)
            axis_p = r_p0.T @ joint.axis
            axis_p = axis_p / np.linalg.norm(axis_p)
            phi0 = twist_angle(rel0, axis_p)
            residual = axis_rotation(axis_p, np.array([-phi0]))[0] @ rel0
            theta_dot = angle_rate(t_ns, theta, derivative_window_s)
            r_c = np.einsum("kij,kjl,lm->kim", r_p, axis_rotation(axis_p, theta), residual)
            w_c = w_p + np.einsum("kij,j->ki", r_p, axis_p) * theta_dot[:, None]
            used_angles[joint.name] = theta
            rates[joint.name] = theta_dot
        for unit in body.units:
            arm = np.einsum("kij,j->ki", r_c, align[unit] @ vectors[joint.name][unit])
            positions[unit] = centre - arm
            velocities[unit] = centre_v - np.cross(w_c, arm)
        rot[body_name] = r_c
        omega[body_name] = w_c
        centres[joint.name] = centre

    # Centres of joints to bodies without units further out are all computed above
    # (every body has a parent joint), so every joint has its centre.
    orientations = {name: matrix_to_quat(r) for name, r in rot.items()}
    return ForwardKinematics(
        t_ns=t_ns,
        joint_angles_rad=used_angles,
        joint_rates_rad_s=rates,
        positions_m=positions,
        velocities_m_s=velocities,
        orientations=orientations,
        angular_velocities_rad_s=omega,
        joint_centres_m=centres,
    )


def initial_joint_angles(mechanism: Mechanism) -> dict[str, float]:
    """Revolute joint -> the angle φ0 (rad) of the initial pose in this module's
    convention: the twist about the joint axis of the parent-to-child rotation given by
    the bodies' ``initial_orientation`` (zero when both are aligned with n).

    An angle measured "from the initial pose" (as the filter reports it) plus φ0 is the
    angle of :func:`forward_kinematics`.
    """
    out: dict[str, float] = {}
    for joint in mechanism.joints.values():
        if joint.type != "revolute" or joint.axis is None:
            continue
        q_c = mechanism.bodies[joint.child].initial_orientation
        r_c0 = np.eye(3) if q_c is None else quat_to_matrix(q_c)
        if joint.parent == GROUND:
            r_p0 = np.eye(3)
        else:
            q_p = mechanism.bodies[joint.parent].initial_orientation
            r_p0 = np.eye(3) if q_p is None else quat_to_matrix(q_p)
        axis_p = r_p0.T @ joint.axis
        out[joint.name] = twist_angle(r_p0.T @ r_c0, axis_p / np.linalg.norm(axis_p))
    return out
