"""The pendulum's motion: the drive torque, the integration of the equations of motion
(DOP853) and the kinematics and sensor truth at the sample times. See
:mod:`imucal.simulate.pendulum`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from scipy.integrate import solve_ivp

from imucal.errors import SimulationError
from imucal.simulate.dynamics import DoublePendulum
from imucal.simulate.pendulum_config import (
    BODIES,
    GRAVITY_N,
    UNITS_OF_BODY,
    PendulumConfig,
    PendulumTruth,
    _smoothstep,
)

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]


def drive_torque(
    config: PendulumConfig, model: DoublePendulum
) -> Callable[[float, float, float, float, float], float]:
    """The base torque τ(t, θ₁, θ₂, θ̇₁, θ̇₂) (N·m) of ``config``'s drive (t in s)."""
    drive = config.drive
    if drive is None:
        return lambda t, th1, th2, w1, w2: 0.0
    start = config.rest_s
    end = start + drive.duration_s

    def torque(t: float, th1: float, th2: float, w1: float, w2: float) -> float:
        if t <= start or t >= end + drive.ramp_s:
            return 0.0
        s = t - start
        kick = 0.0
        if s < drive.kick_s:
            kick = drive.kick_torque_n_m * math.sin(math.pi * s / drive.kick_s) ** 4
        envelope = _smoothstep(s / drive.ramp_s) * (1.0 - _smoothstep((t - end) / drive.ramp_s))
        target = model.static_energy_j(drive.amplitude_rad(s))
        error = target - model.energy_scalar_j(th1, th2, w1, w2)
        push = math.tanh(error / drive.energy_scale_j) * math.tanh(w1 / drive.rate_scale_rad_s)
        return kick + drive.max_torque_n_m * envelope * push

    return torque


@dataclass(frozen=True)
class JointMotion:
    """The integrated motion of both rods at the sample times.

    Attributes
    ----------
    theta
        (K, 2) absolute angles θ₁, θ₂ of rod 1 and rod 2 about z from hanging, rad.
    rate
        (K, 2) their rates, rad/s.
    accel
        (K, 2) their angular accelerations from the equations of motion, rad/s².
    torque
        (K,) drive torque on rod 1, N·m.
    """

    theta: FloatArray
    rate: FloatArray
    accel: FloatArray
    torque: FloatArray


def integrate_motion(config: PendulumConfig, t_s: FloatArray) -> JointMotion:
    """Integrate the equations of motion and evaluate them at ``t_s`` (s), shape (K,)."""
    model = config.pendulum()
    torque = drive_torque(config, model)

    def rhs(t: float, y: FloatArray) -> list[float]:
        th1, th2, w1, w2 = float(y[0]), float(y[1]), float(y[2]), float(y[3])
        tau = torque(t, th1, th2, w1, w2)
        acc1, acc2 = model.angular_accelerations_scalar(th1, th2, w1, w2, tau)
        return [w1, w2, acc1, acc2]

    y0 = np.array([*config.initial_angles_rad, *config.initial_rates_rad_s], dtype=np.float64)
    solution = solve_ivp(
        rhs,
        (float(t_s[0]), float(t_s[-1])),
        y0,
        method="DOP853",
        t_eval=t_s,
        rtol=1e-10,
        atol=1e-12,
        max_step=0.05,
    )
    if not solution.success:
        raise SimulationError(f"integration of the pendulum failed: {solution.message}")
    y = solution.y.T
    theta, rate = y[:, :2].copy(), y[:, 2:].copy()
    tau = np.array(
        [torque(float(t), *map(float, row)) for t, row in zip(t_s, y, strict=True)],
        dtype=np.float64,
    )
    acc1, acc2 = model.angular_accelerations(theta[:, 0], theta[:, 1], rate[:, 0], rate[:, 1], tau)
    return JointMotion(theta=theta, rate=rate, accel=np.column_stack([acc1, acc2]), torque=tau)


def _rotate(theta: FloatArray, v: FloatArray) -> FloatArray:
    """R_z(θ) @ v for θ (K,) and v (3,) or (K, 3): (K, 3)."""
    c, s = np.cos(theta), np.sin(theta)
    v = np.broadcast_to(v, (theta.shape[0], 3))
    return np.column_stack([c * v[:, 0] - s * v[:, 1], s * v[:, 0] + c * v[:, 1], v[:, 2]])


def _rotate_back(theta: FloatArray, v: FloatArray) -> FloatArray:
    """R_z(θ)ᵀ @ v for θ (K,) and v (K, 3): (K, 3)."""
    c, s = np.cos(theta), np.sin(theta)
    return np.column_stack([c * v[:, 0] + s * v[:, 1], -s * v[:, 0] + c * v[:, 1], v[:, 2]])


def _z_cross(v: FloatArray) -> FloatArray:
    """ẑ × v for v (K, 3)."""
    return np.column_stack([-v[:, 1], v[:, 0], np.zeros(v.shape[0])])


def kinematics(config: PendulumConfig, t_ns: IntArray, motion: JointMotion) -> PendulumTruth:
    """Unit positions, velocities, accelerations and sensor truth from the joint motion."""
    k = t_ns.shape[0]
    offsets = config.unit_offsets_m()
    body_index = {"rod1": 0, "rod2": 1}
    theta = {b: motion.theta[:, i] for b, i in body_index.items()}
    rate = {b: motion.rate[:, i] for b, i in body_index.items()}
    accel = {b: motion.accel[:, i] for b, i in body_index.items()}
    elbow_body = np.array([0.0, -config.rod_length_m, 0.0])
    # Proximal joint of each body: position, velocity, acceleration in n.
    rho_elbow = _rotate(theta["rod1"], elbow_body)
    joint_pos = {"rod1": np.zeros((k, 3)), "rod2": rho_elbow}
    joint_vel = {"rod1": np.zeros((k, 3)), "rod2": rate["rod1"][:, None] * _z_cross(rho_elbow)}
    joint_acc = {
        "rod1": np.zeros((k, 3)),
        "rod2": accel["rod1"][:, None] * _z_cross(rho_elbow)
        + rate["rod1"][:, None] ** 2 * _z_cross(_z_cross(rho_elbow)),
    }
    positions: dict[str, FloatArray] = {}
    velocities: dict[str, FloatArray] = {}
    accelerations: dict[str, FloatArray] = {}
    specific_force: dict[str, FloatArray] = {}
    angular_rate: dict[str, FloatArray] = {}
    for body, units in UNITS_OF_BODY.items():
        th, w, dw = theta[body], rate[body][:, None], accel[body][:, None]
        for unit in units:
            rho = _rotate(th, offsets[unit])
            positions[unit] = joint_pos[body] + rho
            velocities[unit] = joint_vel[body] + w * _z_cross(rho)
            accelerations[unit] = (
                joint_acc[body] + dw * _z_cross(rho) + w**2 * _z_cross(_z_cross(rho))
            )
            # In the body (first unit's) frame, then in the unit's own: f_n = A_1nᵀ f_1.
            f_body = _rotate_back(th, accelerations[unit] - GRAVITY_N)
            w_body = np.column_stack([np.zeros(k), np.zeros(k), rate[body]])
            if unit in config.mountings:
                mounting = config.mountings[unit]
                f_body, w_body = f_body @ mounting, w_body @ mounting
            specific_force[unit] = f_body
            angular_rate[unit] = w_body
    orientations = {
        b: np.column_stack([np.cos(theta[b] / 2), np.zeros(k), np.zeros(k), np.sin(theta[b] / 2)])
        for b in BODIES
    }
    model = config.pendulum()
    energy = model.energy_j(theta["rod1"], theta["rod2"], rate["rod1"], rate["rod2"])
    return PendulumTruth(
        t_ns=t_ns,
        joint_angles_rad={"base": theta["rod1"].copy(), "elbow": theta["rod2"] - theta["rod1"]},
        positions_m=positions,
        velocities_m_s=velocities,
        orientations=orientations,
        vectors_m=config.true_vectors_m(),
        absolute_angles_rad={b: theta[b].copy() for b in BODIES},
        rates_rad_s={b: rate[b].copy() for b in BODIES},
        angular_accelerations_rad_s2={b: accel[b].copy() for b in BODIES},
        accelerations_m_s2=accelerations,
        specific_force_m_s2=specific_force,
        angular_rate_rad_s=angular_rate,
        joint_positions_m={"base": joint_pos["rod1"], "elbow": joint_pos["rod2"]},
        offsets_m=config.placement_offsets_m(),
        energy_j=energy,
        torque_base_n_m=motion.torque,
    )
