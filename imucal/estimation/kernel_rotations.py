"""3 × 3 and rotation helpers of the compiled filter loop (numba, in place).

Each mirrors a numpy function of :mod:`imucal.kinematics.rotations`,
:mod:`imucal.estimation.process` or :mod:`imucal.estimation.state` (named in its
docstring); see :mod:`imucal.estimation.kernel`.
"""

from __future__ import annotations

import math

import numba
import numpy as np

import imucal.estimation.kernel_cache  # noqa: F401  (numba's cache of all kernel files)
from imucal.estimation.kernel_model import FloatArray


@numba.njit(cache=True)
def _matvec(a: FloatArray, x: FloatArray, out: FloatArray) -> None:
    """out = a @ x for a (3, 3), x (3,)."""
    for i in range(3):
        out[i] = a[i, 0] * x[0] + a[i, 1] * x[1] + a[i, 2] * x[2]


@numba.njit(cache=True)
def _matmul3(a: FloatArray, b: FloatArray, out: FloatArray) -> None:
    """out = a @ b for (3, 3) matrices (out must not alias a or b)."""
    for i in range(3):
        for j in range(3):
            out[i, j] = a[i, 0] * b[0, j] + a[i, 1] * b[1, j] + a[i, 2] * b[2, j]


@numba.njit(cache=True)
def _copy3(a: FloatArray, out: FloatArray) -> None:
    """out = a for (3, 3) matrices (a loop: cheaper to compile than a slice assignment)."""
    for i in range(3):
        for j in range(3):
            out[i, j] = a[i, j]


@numba.njit(cache=True)
def _matmul3t(a: FloatArray, b: FloatArray, out: FloatArray) -> None:
    """out = a @ bᵀ for (3, 3) matrices (out must not alias a or b)."""
    for i in range(3):
        for j in range(3):
            out[i, j] = a[i, 0] * b[j, 0] + a[i, 1] * b[j, 1] + a[i, 2] * b[j, 2]


@numba.njit(cache=True)
def _skew(x: FloatArray, out: FloatArray) -> None:
    """out = [x]× (3, 3)."""
    out[0, 0] = 0.0
    out[0, 1] = -x[2]
    out[0, 2] = x[1]
    out[1, 0] = x[2]
    out[1, 1] = 0.0
    out[1, 2] = -x[0]
    out[2, 0] = -x[1]
    out[2, 1] = x[0]
    out[2, 2] = 0.0


@numba.njit(cache=True)
def _sinc(x: float) -> float:
    """numpy.sinc: sin(π x) / (π x)."""
    y = math.pi * (1.0e-20 if x == 0.0 else x)
    return math.sin(y) / y


@numba.njit(cache=True)
def _matrix_to_quat(a: FloatArray, q: FloatArray) -> None:
    """Unit quaternion (w ≥ 0) of a rotation matrix (Shepperd), as rotations.matrix_to_quat."""
    trace = a[0, 0] + a[1, 1] + a[2, 2]
    choice = 0
    best = trace
    for c in range(3):
        if a[c, c] > best:
            best = a[c, c]
            choice = c + 1
    if choice == 0:
        s = 2.0 * math.sqrt(1.0 + trace)
        q[0] = 0.25 * s
        q[1] = (a[2, 1] - a[1, 2]) / s
        q[2] = (a[0, 2] - a[2, 0]) / s
        q[3] = (a[1, 0] - a[0, 1]) / s
    elif choice == 1:
        s = 2.0 * math.sqrt(1.0 + a[0, 0] - a[1, 1] - a[2, 2])
        q[0] = (a[2, 1] - a[1, 2]) / s
        q[1] = 0.25 * s
        q[2] = (a[0, 1] + a[1, 0]) / s
        q[3] = (a[0, 2] + a[2, 0]) / s
    elif choice == 2:
        s = 2.0 * math.sqrt(1.0 + a[1, 1] - a[0, 0] - a[2, 2])
        q[0] = (a[0, 2] - a[2, 0]) / s
        q[1] = (a[0, 1] + a[1, 0]) / s
        q[2] = 0.25 * s
        q[3] = (a[1, 2] + a[2, 1]) / s
    else:
        s = 2.0 * math.sqrt(1.0 + a[2, 2] - a[0, 0] - a[1, 1])
        q[0] = (a[1, 0] - a[0, 1]) / s
        q[1] = (a[0, 2] + a[2, 0]) / s
        q[2] = (a[1, 2] + a[2, 1]) / s
        q[3] = 0.25 * s
    norm = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    sign = -1.0 if q[0] / norm < 0.0 else 1.0
    for i in range(4):
        q[i] = q[i] / norm * sign


@numba.njit(cache=True)
def _quat_to_matrix(q: FloatArray, out: FloatArray) -> None:
    """Rotation matrix of a unit quaternion, as rotations.quat_to_matrix."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    out[0, 0] = 1.0 - 2.0 * (y * y + z * z)
    out[0, 1] = 2.0 * (x * y - w * z)
    out[0, 2] = 2.0 * (x * z + w * y)
    out[1, 0] = 2.0 * (x * y + w * z)
    out[1, 1] = 1.0 - 2.0 * (x * x + z * z)
    out[1, 2] = 2.0 * (y * z - w * x)
    out[2, 0] = 2.0 * (x * z - w * y)
    out[2, 1] = 2.0 * (y * z + w * x)
    out[2, 2] = 1.0 - 2.0 * (x * x + y * y)


@numba.njit(cache=True)
def _matrix_to_rotvec(a: FloatArray, out: FloatArray) -> None:
    """Rotation vector of a rotation matrix: quat_log(matrix_to_quat(a))."""
    q = np.empty(4)
    _matrix_to_quat(a, q)
    w = q[0]
    sign = -1.0 if w < 0.0 else 1.0
    w = w * sign
    vx, vy, vz = q[1] * sign, q[2] * sign, q[3] * sign
    s = math.sqrt(vx * vx + vy * vy + vz * vz)
    angle = 2.0 * math.atan2(s, w)
    factor = 2.0 / (1.0 if w == 0.0 else w) if s < 1e-8 else angle / s
    out[0] = vx * factor
    out[1] = vy * factor
    out[2] = vz * factor


@numba.njit(cache=True)
def _rodrigues(phi: FloatArray, rot: FloatArray, jr: FloatArray) -> None:
    """exp([φ]×) and J_r(φ) for φ of shape (B, 3), as process.rodrigues (batch branch)."""
    count = phi.shape[0]
    th2 = np.empty(count)
    th2max = 0.0
    for i in range(count):
        th2[i] = phi[i, 0] * phi[i, 0] + phi[i, 1] * phi[i, 1] + phi[i, 2] * phi[i, 2]
        th2max = max(th2max, th2[i])
    k = np.empty((3, 3))
    k2 = np.empty((3, 3))
    for i in range(count):
        t2 = th2[i]
        if th2max < 0.04:
            a = 1.0 - t2 / 6.0 * (1.0 - t2 / 20.0 * (1.0 - t2 / 42.0 * (1.0 - t2 / 72.0)))
            b = 0.5 - t2 / 24.0 * (1.0 - t2 / 30.0 * (1.0 - t2 / 56.0 * (1.0 - t2 / 90.0)))
            c = 1.0 / 6.0 - t2 / 120.0 * (1.0 - t2 / 42.0 * (1.0 - t2 / 72.0 * (1.0 - t2 / 110.0)))
        else:
            th = math.sqrt(t2)
            if th < 1e-4:
                a = 1.0 - t2 / 6.0
                b = 0.5 - t2 / 24.0
                c = 1.0 / 6.0 - t2 / 120.0
            else:
                a = math.sin(th) / th
                b = (1.0 - math.cos(th)) / (th * th)
                c = (1.0 - a) / (th * th)
        _skew(phi[i], k)
        _matmul3(k, k, k2)
        for r in range(3):
            for s in range(3):
                eye = 1.0 if r == s else 0.0
                rot[i, r, s] = eye + a * k[r, s] + b * k2[r, s]
                jr[i, r, s] = eye - b * k[r, s] + c * k2[r, s]


@numba.njit(cache=True)
def _exp_so3(phi: FloatArray, out: FloatArray) -> None:
    """exp([φ]×) for φ (B, 3), as state.exp_so3 (batch branch)."""
    count = phi.shape[0]
    th2 = np.empty(count)
    th2max = 0.0
    for i in range(count):
        th2[i] = phi[i, 0] * phi[i, 0] + phi[i, 1] * phi[i, 1] + phi[i, 2] * phi[i, 2]
        th2max = max(th2max, th2[i])
    k = np.empty((3, 3))
    k2 = np.empty((3, 3))
    for i in range(count):
        t2 = th2[i]
        if th2max < 1e-4:
            a = 1.0 - t2 / 6.0 * (1.0 - t2 / 20.0)
            b = 0.5 - t2 / 24.0 * (1.0 - t2 / 30.0)
        else:
            th = math.sqrt(t2)
            a = _sinc(th / math.pi)
            half = _sinc(th / (2.0 * math.pi))
            b = 0.5 * half * half
        _skew(phi[i], k)
        _matmul3(k, k, k2)
        for r in range(3):
            for s in range(3):
                out[i, r, s] = (1.0 if r == s else 0.0) + a * k[r, s] + b * k2[r, s]
