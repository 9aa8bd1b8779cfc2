"""Equations of motion of a planar double compound pendulum (Lagrange).

Two rigid rods swing in the x-y plane of the reference frame (y up, gravity along −y)
about revolute joints parallel to z: rod 1 about the base joint at the origin, rod 2 about
the elbow at rod 1's far end. The generalised coordinates are the *absolute* angles
θ₁, θ₂ (rad) of the rods about +z, measured from hanging straight down, so a point at
distance s along rod i from its proximal joint has direction d(θᵢ) = (sin θᵢ, −cos θᵢ).

With a = m₁c₁² + I₁ + m₂L₁², b = m₂L₁c₂, d = m₂c₂² + I₂ (cᵢ: centre of mass distance from
the proximal joint, Iᵢ: moment of inertia about the centre of mass), Δ = θ₁ − θ₂::

    T = ½aθ̇₁² + b cos Δ θ̇₁θ̇₂ + ½dθ̇₂²
    V = −(m₁c₁ + m₂L₁) g cos θ₁ − m₂c₂ g cos θ₂
    a θ̈₁ + b cos Δ θ̈₂ + b sin Δ θ̇₂² + (m₁c₁ + m₂L₁) g sin θ₁ = Q₁
    b cos Δ θ̈₁ + d θ̈₂ − b sin Δ θ̇₁² + m₂c₂ g sin θ₂ = Q₂

The generalised forces are a base torque τ (on rod 1, about +z) and viscous joint
friction: Q₁ = τ − c_b θ̇₁ + c_e(θ̇₂ − θ̇₁), Q₂ = −c_e(θ̇₂ − θ̇₁), so that
dE/dt = τθ̇₁ − c_b θ̇₁² − c_e(θ̇₂ − θ̇₁)².
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from imucal.constants import STANDARD_GRAVITY
from imucal.errors import SimulationError

FloatArray = npt.NDArray[np.float64]
ArrayOrFloat = FloatArray | float

__all__ = ["STANDARD_GRAVITY", "DoublePendulum", "Rod"]


@dataclass(frozen=True)
class Rod:
    """Mass properties of one rigid rod swinging about its proximal joint.

    Attributes
    ----------
    length_m
        Distance from the proximal to the distal joint, m.
    mass_kg
        Mass, kg.
    com_m
        Distance of the centre of mass from the proximal joint along the rod, m.
    inertia_kg_m2
        Moment of inertia about the centre of mass, about z, kg·m².
    """

    length_m: float
    mass_kg: float
    com_m: float
    inertia_kg_m2: float

    def __post_init__(self) -> None:
        if not (self.length_m > 0 and self.mass_kg > 0 and self.inertia_kg_m2 >= 0):
            raise SimulationError(
                "a rod needs a positive length and mass and a non-negative inertia, got "
                f"L={self.length_m} m, m={self.mass_kg} kg, I={self.inertia_kg_m2} kg m^2"
            )

    @classmethod
    def uniform(cls, length_m: float, mass_kg: float) -> Rod:
        """A uniform slender bar: centre of mass at L/2, inertia mL²/12 about it."""
        return cls(length_m, mass_kg, length_m / 2.0, mass_kg * length_m**2 / 12.0)


@dataclass(frozen=True)
class DoublePendulum:
    """A planar double compound pendulum with viscous joint friction.

    Attributes
    ----------
    rod1, rod2
        The inner (base) and outer rod.
    gravity_m_s2
        Magnitude g of gravity, m/s² (acting along −y).
    damping_base_n_m_s
        Viscous friction c_b of the base joint, N·m·s/rad.
    damping_elbow_n_m_s
        Viscous friction c_e of the elbow joint, N·m·s/rad.
    """

    rod1: Rod
    rod2: Rod
    gravity_m_s2: float = STANDARD_GRAVITY
    damping_base_n_m_s: float = 0.0
    damping_elbow_n_m_s: float = 0.0

    def __post_init__(self) -> None:
        if self.damping_base_n_m_s < 0 or self.damping_elbow_n_m_s < 0:
            raise SimulationError("joint damping must be non-negative")

    @functools.cached_property
    def _coefficients(self) -> tuple[float, float, float, float, float]:
        r1, r2 = self.rod1, self.rod2
        a = r1.mass_kg * r1.com_m**2 + r1.inertia_kg_m2 + r2.mass_kg * r1.length_m**2
        b = r2.mass_kg * r1.length_m * r2.com_m
        d = r2.mass_kg * r2.com_m**2 + r2.inertia_kg_m2
        k1 = (r1.mass_kg * r1.com_m + r2.mass_kg * r1.length_m) * self.gravity_m_s2
        k2 = r2.mass_kg * r2.com_m * self.gravity_m_s2
        return a, b, d, k1, k2

    def angular_accelerations(
        self,
        theta1: ArrayOrFloat,
        theta2: ArrayOrFloat,
        rate1: ArrayOrFloat,
        rate2: ArrayOrFloat,
        torque_base_n_m: ArrayOrFloat = 0.0,
    ) -> tuple[FloatArray, FloatArray]:
        """θ̈₁, θ̈₂ (rad/s²) from the absolute angles (rad) and rates (rad/s).

        All arguments broadcast together (scalars or arrays of one shape); the base
        torque τ acts on rod 1 about +z, N·m.
        """
        a, b, d, k1, k2 = self._coefficients
        theta1, theta2 = np.asarray(theta1), np.asarray(theta2)
        rate1, rate2 = np.asarray(rate1), np.asarray(rate2)
        delta = theta1 - theta2
        cos_d, sin_d = np.cos(delta), np.sin(delta)
        relative = rate2 - rate1
        q1 = (
            torque_base_n_m
            - self.damping_base_n_m_s * rate1
            + self.damping_elbow_n_m_s * relative
            - b * sin_d * rate2**2
            - k1 * np.sin(theta1)
        )
        q2 = -self.damping_elbow_n_m_s * relative + b * sin_d * rate1**2 - k2 * np.sin(theta2)
        m12 = b * cos_d
        det = a * d - m12 * m12
        acc1 = (d * q1 - m12 * q2) / det
        acc2 = (a * q2 - m12 * q1) / det
        return np.asarray(acc1, dtype=np.float64), np.asarray(acc2, dtype=np.float64)

    def angular_accelerations_scalar(
        self, theta1: float, theta2: float, rate1: float, rate2: float, torque_base_n_m: float
    ) -> tuple[float, float]:
        """:meth:`angular_accelerations` for Python floats (fast path of the integrator)."""
        a, b, d, k1, k2 = self._coefficients
        delta = theta1 - theta2
        cos_d, sin_d = math.cos(delta), math.sin(delta)
        relative = rate2 - rate1
        q1 = (
            torque_base_n_m
            - self.damping_base_n_m_s * rate1
            + self.damping_elbow_n_m_s * relative
            - b * sin_d * rate2 * rate2
            - k1 * math.sin(theta1)
        )
        q2 = (
            -self.damping_elbow_n_m_s * relative + b * sin_d * rate1 * rate1 - k2 * math.sin(theta2)
        )
        m12 = b * cos_d
        det = a * d - m12 * m12
        return (d * q1 - m12 * q2) / det, (a * q2 - m12 * q1) / det

    def energy_scalar_j(self, theta1: float, theta2: float, rate1: float, rate2: float) -> float:
        """Total energy T + V (J) for Python floats, from the reduced Lagrangian's T and V."""
        a, b, d, k1, k2 = self._coefficients
        kinetic = 0.5 * a * rate1 * rate1 + b * math.cos(theta1 - theta2) * rate1 * rate2
        kinetic += 0.5 * d * rate2 * rate2
        return kinetic + k1 * (1.0 - math.cos(theta1)) + k2 * (1.0 - math.cos(theta2))

    def energy_j(
        self,
        theta1: ArrayOrFloat,
        theta2: ArrayOrFloat,
        rate1: ArrayOrFloat,
        rate2: ArrayOrFloat,
    ) -> FloatArray:
        """Total mechanical energy T + V, J, zero when hanging at rest.

        Computed from the centres of mass' velocity vectors and the rods' spin (not from
        the reduced Lagrangian), so it checks the equations of motion independently.
        """
        r1, r2 = self.rod1, self.rod2
        theta1, theta2 = np.asarray(theta1), np.asarray(theta2)
        rate1, rate2 = np.asarray(rate1), np.asarray(rate2)
        # Velocity of a point at distance s along a rod: s·θ̇·(cos θ, sin θ).
        v1 = r1.com_m * rate1 * np.stack([np.cos(theta1), np.sin(theta1)])
        v_elbow = r1.length_m * rate1 * np.stack([np.cos(theta1), np.sin(theta1)])
        v2 = v_elbow + r2.com_m * rate2 * np.stack([np.cos(theta2), np.sin(theta2)])
        kinetic = 0.5 * (
            r1.mass_kg * np.sum(v1**2, axis=0)
            + r1.inertia_kg_m2 * rate1**2
            + r2.mass_kg * np.sum(v2**2, axis=0)
            + r2.inertia_kg_m2 * rate2**2
        )
        # Heights of the centres of mass above their hanging-rest heights.
        y1 = r1.com_m * (1.0 - np.cos(theta1))
        y2 = r1.length_m * (1.0 - np.cos(theta1)) + r2.com_m * (1.0 - np.cos(theta2))
        potential = self.gravity_m_s2 * (r1.mass_kg * y1 + r2.mass_kg * y2)
        return np.asarray(kinetic + potential, dtype=np.float64)

    def static_energy_j(self, angle_rad: float) -> float:
        """Energy of the pendulum held still with both rods at ``angle_rad`` from hanging."""
        return self.energy_scalar_j(angle_rad, angle_rad, 0.0, 0.0)

    def small_angle_frequencies_hz(self) -> FloatArray:
        """Natural frequencies (Hz) of the undamped linearised pendulum, ascending, (2,)."""
        a, b, d, k1, k2 = self._coefficients
        mass = np.array([[a, b], [b, d]])
        stiffness = np.diag([k1, k2])
        omega2 = np.linalg.eigvals(np.linalg.solve(mass, stiffness)).real
        return np.asarray(np.sort(np.sqrt(omega2)) / (2.0 * np.pi), dtype=np.float64)
