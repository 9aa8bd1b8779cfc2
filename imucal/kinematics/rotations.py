"""Rotation helpers: unit quaternions (scalar first), rotation matrices, exp/log maps.

Conventions used throughout imucal
----------------------------------
- A quaternion is an array ``(..., 4)`` ordered ``w, x, y, z`` (scalar first), Hamilton
  product, right-handed.
- An attitude quaternion ``q`` maps body-frame vectors to the reference frame:
  ``v_n = q ⊗ v_b ⊗ q*``, i.e. ``v_n = matrix(q) @ v_b`` ("body to reference").
- Rotation vectors (axis times angle, rad) map to quaternions with :func:`quat_exp`;
  ``quat_exp(theta) = [cos(|theta|/2), sin(|theta|/2) theta/|theta|]``.
- Attitude errors are local (right) perturbations: ``q_true = q ⊗ quat_exp(dtheta)``,
  so ``matrix(q_true) = matrix(q) @ (I + skew(dtheta)) + O(|dtheta|^2)`` (the paper's
  eq. 10).

Every function is vectorised over leading axes and returns new arrays.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]

_SMALL_ANGLE_RAD = 1e-8


def as_float(x: npt.ArrayLike) -> FloatArray:
    """The input as a float64 array (no copy when it already is one)."""
    return np.asarray(x, dtype=np.float64)


def skew(v: npt.ArrayLike) -> FloatArray:
    """Skew-symmetric cross-product matrix, ``skew(a) @ b == cross(a, b)``.

    Parameters
    ----------
    v
        Shape (..., 3).

    Returns
    -------
    Shape (..., 3, 3).
    """
    v = as_float(v)
    out = np.zeros((*v.shape[:-1], 3, 3))
    x, y, z = v[..., 0], v[..., 1], v[..., 2]
    out[..., 0, 1] = -z
    out[..., 0, 2] = y
    out[..., 1, 0] = z
    out[..., 1, 2] = -x
    out[..., 2, 0] = -y
    out[..., 2, 1] = x
    return out


def quat_identity(shape: tuple[int, ...] = ()) -> FloatArray:
    """Identity quaternions of the given leading shape, shape (*shape, 4)."""
    out = np.zeros((*shape, 4))
    out[..., 0] = 1.0
    return out


def quat_multiply(p: npt.ArrayLike, q: npt.ArrayLike) -> FloatArray:
    """Hamilton product ``p ⊗ q`` of quaternions (..., 4), broadcasting."""
    p = as_float(p)
    q = as_float(q)
    pw, px, py, pz = p[..., 0], p[..., 1], p[..., 2], p[..., 3]
    qw, qx, qy, qz = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return np.stack(
        (
            pw * qw - px * qx - py * qy - pz * qz,
            pw * qx + px * qw + py * qz - pz * qy,
            pw * qy - px * qz + py * qw + pz * qx,
            pw * qz + px * qy - py * qx + pz * qw,
        ),
        axis=-1,
    )


def quat_conjugate(q: npt.ArrayLike) -> FloatArray:
    """Conjugate (the inverse of a unit quaternion), shape (..., 4)."""
    out = np.array(as_float(q), copy=True)
    out[..., 1:] *= -1.0
    return out


def quat_normalize(q: npt.ArrayLike) -> FloatArray:
    """Unit quaternion with a non-negative scalar part, shape (..., 4)."""
    q = as_float(q)
    out = q / np.linalg.norm(q, axis=-1, keepdims=True)
    sign = np.where(out[..., :1] < 0.0, -1.0, 1.0)
    result: FloatArray = out * sign
    return result


def quat_exp(rotvec: npt.ArrayLike) -> FloatArray:
    """Quaternion of a rotation vector (axis·angle, rad), shape (..., 3) -> (..., 4)."""
    rotvec = as_float(rotvec)
    angle = np.linalg.norm(rotvec, axis=-1, keepdims=True)
    half = 0.5 * angle
    small = angle < _SMALL_ANGLE_RAD
    # sin(a/2)/a, with its Taylor series near zero
    safe = np.where(small, 1.0, angle)
    factor = np.where(small, 0.5 - angle**2 / 48.0, np.sin(half) / safe)
    return np.concatenate((np.cos(half), rotvec * factor), axis=-1)


def quat_log(q: npt.ArrayLike) -> FloatArray:
    """Rotation vector (rad) of a unit quaternion, shape (..., 4) -> (..., 3).

    The result has norm in [0, pi] (``q`` and ``-q`` give the same rotation vector).
    """
    q = as_float(q)
    w = q[..., :1]
    v = q[..., 1:]
    sign = np.where(w < 0.0, -1.0, 1.0)
    w = w * sign
    v = v * sign
    s = np.linalg.norm(v, axis=-1, keepdims=True)
    angle = 2.0 * np.arctan2(s, w)
    small = s < _SMALL_ANGLE_RAD
    safe = np.where(small, 1.0, s)
    factor = np.where(small, 2.0 / np.where(w == 0.0, 1.0, w), angle / safe)
    result: FloatArray = v * factor
    return result


def quat_to_matrix(q: npt.ArrayLike) -> FloatArray:
    """Rotation matrix of a unit quaternion, (..., 4) -> (..., 3, 3), ``v_n = R @ v_b``."""
    q = as_float(q)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    out = np.empty((*q.shape[:-1], 3, 3))
    out[..., 0, 0] = 1.0 - 2.0 * (y * y + z * z)
    out[..., 0, 1] = 2.0 * (x * y - w * z)
    out[..., 0, 2] = 2.0 * (x * z + w * y)
    out[..., 1, 0] = 2.0 * (x * y + w * z)
    out[..., 1, 1] = 1.0 - 2.0 * (x * x + z * z)
    out[..., 1, 2] = 2.0 * (y * z - w * x)
    out[..., 2, 0] = 2.0 * (x * z - w * y)
    out[..., 2, 1] = 2.0 * (y * z + w * x)
    out[..., 2, 2] = 1.0 - 2.0 * (x * x + y * y)
    return out


def matrix_to_quat(matrix: npt.ArrayLike) -> FloatArray:
    """Unit quaternion (w >= 0) of a rotation matrix, (..., 3, 3) -> (..., 4).

    Uses Shepperd's method (the largest of the four candidate pivots), so it is accurate
    for every rotation. The input is assumed orthonormal.
    """
    m = as_float(matrix)
    lead = m.shape[:-2]
    m = m.reshape(-1, 3, 3)
    trace = m[:, 0, 0] + m[:, 1, 1] + m[:, 2, 2]
    pivots = np.stack((trace, m[:, 0, 0], m[:, 1, 1], m[:, 2, 2]), axis=-1)
    choice = np.argmax(pivots, axis=-1)
    out = np.empty((m.shape[0], 4))
    for case in range(4):
        sel = choice == case
        if not np.any(sel):
            continue
        a = m[sel]
        if case == 0:
            s = 2.0 * np.sqrt(1.0 + trace[sel])
            out[sel] = np.stack(
                (
                    0.25 * s,
                    (a[:, 2, 1] - a[:, 1, 2]) / s,
                    (a[:, 0, 2] - a[:, 2, 0]) / s,
                    (a[:, 1, 0] - a[:, 0, 1]) / s,
                ),
                axis=-1,
            )
        elif case == 1:
            s = 2.0 * np.sqrt(1.0 + a[:, 0, 0] - a[:, 1, 1] - a[:, 2, 2])
            out[sel] = np.stack(
                (
                    (a[:, 2, 1] - a[:, 1, 2]) / s,
                    0.25 * s,
                    (a[:, 0, 1] + a[:, 1, 0]) / s,
                    (a[:, 0, 2] + a[:, 2, 0]) / s,
                ),
                axis=-1,
            )
        elif case == 2:
            s = 2.0 * np.sqrt(1.0 + a[:, 1, 1] - a[:, 0, 0] - a[:, 2, 2])
            out[sel] = np.stack(
                (
                    (a[:, 0, 2] - a[:, 2, 0]) / s,
                    (a[:, 0, 1] + a[:, 1, 0]) / s,
                    0.25 * s,
                    (a[:, 1, 2] + a[:, 2, 1]) / s,
                ),
                axis=-1,
            )
        else:
            s = 2.0 * np.sqrt(1.0 + a[:, 2, 2] - a[:, 0, 0] - a[:, 1, 1])
            out[sel] = np.stack(
                (
                    (a[:, 1, 0] - a[:, 0, 1]) / s,
                    (a[:, 0, 2] + a[:, 2, 0]) / s,
                    (a[:, 1, 2] + a[:, 2, 1]) / s,
                    0.25 * s,
                ),
                axis=-1,
            )
    return quat_normalize(out).reshape(*lead, 4)


def quat_rotate(q: npt.ArrayLike, v: npt.ArrayLike) -> FloatArray:
    """Rotate vectors by quaternions: ``matrix(q) @ v``, shapes (..., 4), (..., 3)."""
    q = as_float(q)
    v = as_float(v)
    w = q[..., :1]
    u = q[..., 1:]
    t = 2.0 * np.cross(u, v)
    result: FloatArray = v + w * t + np.cross(u, t)
    return result


def rotvec_to_matrix(rotvec: npt.ArrayLike) -> FloatArray:
    """Rodrigues' formula: rotation matrix of a rotation vector, (..., 3) -> (..., 3, 3)."""
    return quat_to_matrix(quat_exp(rotvec))


def matrix_to_rotvec(matrix: npt.ArrayLike) -> FloatArray:
    """Rotation vector (rad) of a rotation matrix, (..., 3, 3) -> (..., 3)."""
    return quat_log(matrix_to_quat(matrix))


def right_jacobian(rotvec: npt.ArrayLike) -> FloatArray:
    """Right Jacobian of SO(3), (..., 3) -> (..., 3, 3).

    ``exp(theta + d) = exp(theta) exp(J_r(theta) d) + O(|d|^2)``; ``J_r(0) = I``.
    """
    theta = as_float(rotvec)
    angle = np.linalg.norm(theta, axis=-1)[..., None, None]
    k = skew(theta)
    k2 = k @ k
    small = angle < 1e-5
    safe = np.where(small, 1.0, angle)
    a = np.where(small, 0.5 - angle**2 / 24.0, (1.0 - np.cos(safe)) / safe**2)
    b = np.where(small, 1.0 / 6.0 - angle**2 / 120.0, (safe - np.sin(safe)) / safe**3)
    eye = np.broadcast_to(np.eye(3), k.shape)
    result: FloatArray = eye - a * k + b * k2
    return result


def quat_from_two_vectors(a: npt.ArrayLike, b: npt.ArrayLike) -> FloatArray:
    """Shortest-arc rotation taking the direction of ``a`` onto that of ``b``.

    Parameters
    ----------
    a, b
        Shape (..., 3), any non-zero length.

    Returns
    -------
    Quaternion (..., 4) with ``quat_rotate(q, a / |a|) == b / |b|``. For opposite vectors
    the rotation is by pi about an axis perpendicular to ``a``.
    """
    a_unit = as_float(a)
    b_unit = as_float(b)
    a_unit = a_unit / np.linalg.norm(a_unit, axis=-1, keepdims=True)
    b_unit = b_unit / np.linalg.norm(b_unit, axis=-1, keepdims=True)
    dot = np.sum(a_unit * b_unit, axis=-1, keepdims=True)
    axis = np.cross(a_unit, b_unit)
    q: FloatArray = np.concatenate((1.0 + dot, axis), axis=-1)
    opposite = (1.0 + dot[..., 0]) < 1e-12
    if np.any(opposite):
        a_opp = a_unit[opposite] if a_unit.ndim > 1 else a_unit
        # a perpendicular axis: cross with the coordinate axis least aligned with a
        helper = np.eye(3)[np.argmin(np.abs(a_opp), axis=-1)]
        perp = np.cross(a_opp, helper)
        perp = perp / np.linalg.norm(perp, axis=-1, keepdims=True)
        fill = np.concatenate((np.zeros((*perp.shape[:-1], 1)), perp), axis=-1)
        if a_unit.ndim > 1:
            q[opposite] = fill
        else:
            q = fill
    return quat_normalize(q)


def rotation_angle(q: npt.ArrayLike) -> FloatArray:
    """Rotation angle (rad, in [0, pi]) of unit quaternions, shape (..., 4) -> (...)."""
    q = as_float(q)
    result: FloatArray = 2.0 * np.arctan2(np.linalg.norm(q[..., 1:], axis=-1), np.abs(q[..., 0]))
    return result
