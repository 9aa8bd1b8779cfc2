"""One joint's identified geometry, σ, excitation and warnings (:class:`IdentifiedJoint`)
from its fit (:mod:`imucal.identify.joint`)."""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from imucal.errors import IdentifyError
from imucal.estimation.run import UnitInput
from imucal.identify.joint import AXIS_PRIOR_DEG, VECTOR_PRIOR_M, JointFit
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
from imucal.kinematics.mechanism import GROUND, Mechanism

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
    data_sigmas: dict[str, float] = {}  # the 1σ the data give (no unit-frame floor)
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
        axis_sigma = max(axis_sigmas.values())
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
    if revolute and identified and max(data_sigmas.values(), default=0.0) > AXIS_SIGMA_WARN_DEG:
        worst_unit = max(data_sigmas, key=lambda u: data_sigmas[u])
        body_name = mechanism.body_of(worst_unit)
        warnings.append(
            f"joint {name}: axis poorly determined in the frame of {worst_unit} (1 sigma "
            f"{data_sigmas[worst_unit]:.2f} deg from the data): turn the joint through larger "
            "angles, faster, while "
            f"{body_name} also turns about axes other than gravity and the joint's"
        )
    vectors_identified = identified and u_sigma_max <= VECTOR_UNIDENTIFIABLE_M
    if identified and not vectors_identified:
        kept = all(u in joint.vectors_m for u in unit_list)
        if kept:
            vectors = {u: joint.vectors_m[u] for u in unit_list}
        unobservable.append(
            f"the vectors u (the fit's 1 sigma up to {1e3 * u_sigma_max:.0f} mm; written: "
            f"at least the prior's, {VECTOR_PRIOR_M:g} m): the motion's accelerations about "
            "the joint are too small to locate it"
        )
        # Once some u of the joint is beyond the motion's reach, the fit's σ of the others
        # is not trusted either (on the KUKA the fit's u were up to 5x their σ from the
        # model): every u gets at least the prior's σ across the axis.
        for body_name in per_body_u:
            j_b = per_body_axis.get(body_name)
            across = np.eye(3) if j_b is None else np.eye(3) - np.outer(j_b, j_b)
            for unit in mechanism.bodies[body_name].units:
                a = units[unit].alignment
                prior = np.sqrt(np.clip(np.diag(a.T @ across @ a), 0.0, None)) * VECTOR_PRIOR_M
                sigmas[unit] = np.maximum(sigmas[unit], prior)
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
            + f"; estimate starts from them with 1 sigma {VECTOR_PRIOR_M:g} m across the axis "
            "(identify.joints.<joint>.vector_sigmas_m, filter.sigma_vector_initial_m); "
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
