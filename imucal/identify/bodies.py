"""Per-body signals of ``imucal identify`` and the orientation helpers built on them.

Each body is seen through its first unit (SPEC §5): its rate (from its first unit with
a gyroscope, rotated by the alignment), the rate's derivative and the first unit's
specific force, cleaned of spikes and saturation (:mod:`imucal.identify.signals`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from imucal.estimation.run import UnitInput
from imucal.identify.joint import JointFit, Side
from imucal.identify.results import YAW_ONLY_DEG, YAW_ONLY_RATIO, IdentifySettings
from imucal.identify.signals import clean_unit, derivative, rest_mask
from imucal.kinematics.mechanism import Mechanism
from imucal.kinematics.rotations import quat_from_two_vectors, quat_to_matrix

FloatArray = npt.NDArray[np.float64]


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
