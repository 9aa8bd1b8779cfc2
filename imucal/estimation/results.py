"""What the filter returns: :class:`EstimateResult`, the divergence error and the summaries.

:func:`_result` turns the loop's records into an :class:`EstimateResult` (joint angles,
u with its σ scaled by :func:`correlation_factor`, notes on what was not excited);
:func:`noise_adaptation_summary` is the ``noise_adaptation`` section of ``summary.yaml``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from imucal.errors import EstimationError
from imucal.estimation.model import FilterModel
from imucal.estimation.observations import (
    GROUND,
)
from imucal.estimation.settings import FilterSettings
from imucal.kinematics.rotations import (
    matrix_to_quat,
)

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]


@dataclass(frozen=True)
class EstimateResult:
    """Filter output, one row per time step (posterior after the constraint update).

    Attributes
    ----------
    t_ns
        Shape (K,), int64 ns.
    positions_m
        Unit -> (K, 3), position in the reference frame, m.
    velocities_m_s
        Unit -> (K, 3), velocity in the reference frame, m/s.
    orientations
        Body -> (K, 4), body (first unit) to reference quaternion, w first.
    joint_angles_rad
        Revolute joint -> (K,), rotation of the child relative to the parent about the
        axis (SPEC §2), zero at the mechanism's initial pose, unwrapped, rad.
    vectors_m
        Joint -> unit -> (K, 3), u in the unit frame, m.
    vector_sigma_m
        Joint -> unit -> (3,), final 1σ of u per unit-frame axis, m (held components
        keep their prior σ; the estimated ones are the filter's times
        ``vector_sigma_factor``).
    accel_bias_m_s2
        Unit -> (K, 3), accelerometer bias, unit frame, m/s².
    gyro_bias_rad_s
        Body -> (K, 3), bias of the body's rate gyroscope, in that unit's frame, rad/s.
    nis
        Shape (K,), normalised innovation squared of each step's update (NaN at a step
        without an update: ``FilterSettings.constraint_update_every`` > 1).
    nis_dof
        Shape (K,), its degrees of freedom (number of constraint rows; 0 without an
        update).
    unobservable
        Human-readable notes: held components, what the motion did not excite.
    runtime_s
        Wall-clock time of the filter loop, s.
    noise_added_sigma
        Constraint group -> (K,), the deviation added (in quadrature) to each of its rows
        at each step, in the rows' unit (m, m/s or rad; 0: the nominal R; see
        ``FilterSettings.adapt_measurement_noise``).
    start
        How the run was started (window, what each part of the initial state came from,
        initial σ); the ``start`` section of ``summary.yaml``.
    vectors_clipped
        Joint -> unit -> number of steps at which u was held at the edge of its
        plausible range (``FilterSettings.vector_range_sigmas``).
    vector_sigma_factor
        The factor (≥ 1, :func:`correlation_factor`) applied to the filter's σ of the
        estimated u directions in ``vector_sigma_m`` (at most up to the σ of the
        plausible range): the constraint errors' correlation in time.
    vector_sigma_misfit_m
        Joint -> the deviation, m, added in quadrature to each estimated component of its
        u in ``vector_sigma_m``: what the matching added to the joint's position rows,
        the median over the run (:func:`_joint_misfit_variance`).
    """

    t_ns: IntArray
    positions_m: dict[str, FloatArray]
    velocities_m_s: dict[str, FloatArray]
    orientations: dict[str, FloatArray]
    joint_angles_rad: dict[str, FloatArray]
    vectors_m: dict[str, dict[str, FloatArray]]
    vector_sigma_m: dict[str, dict[str, FloatArray]]
    accel_bias_m_s2: dict[str, FloatArray]
    gyro_bias_rad_s: dict[str, FloatArray]
    nis: FloatArray
    nis_dof: IntArray
    unobservable: list[str]
    runtime_s: float
    noise_added_sigma: dict[str, FloatArray] = field(default_factory=dict)
    start: dict[str, Any] = field(default_factory=dict)
    vectors_clipped: dict[str, dict[str, int]] = field(default_factory=dict)
    vector_sigma_factor: float = 1.0
    vector_sigma_misfit_m: dict[str, float] = field(default_factory=dict)


class FilterDivergedError(EstimationError):
    """The filter diverged; ``partial`` holds the result up to the last good step.

    Attributes
    ----------
    time_s
        Time of the failing step since the first sample, s.
    constraint
        Name of the constraint group with the largest NIS at that step.
    partial
        The :class:`EstimateResult` of the steps before the failure (``None`` when it
        failed at the first step).
    """

    def __init__(
        self, message: str, *, time_s: float, constraint: str, partial: EstimateResult | None
    ):
        super().__init__(message)
        self.time_s = time_s
        self.constraint = constraint
        self.partial = partial


@dataclass
class _Record:
    r: FloatArray
    v: FloatArray
    ba: FloatArray
    att: FloatArray
    bg: FloatArray
    u: FloatArray
    nis: FloatArray
    dof: int
    scale: FloatArray
    clipped: IntArray


def _joint_angles(model: FilterModel, att: FloatArray) -> dict[str, FloatArray]:
    """Revolute joint angles (K,) from recorded attitudes (K, nb, 3, 3)."""
    out: dict[str, FloatArray] = {}
    k = att.shape[0]
    for desc in model.joints:
        if desc.type != "revolute":
            continue
        a_c = att[:, desc.child]
        a_p = (
            np.broadcast_to(np.eye(3), (k, 3, 3)) if desc.parent == GROUND else att[:, desc.parent]
        )
        rel = np.swapaxes(a_p, 1, 2) @ a_c @ model.initial_rel[desc.name].T
        q = matrix_to_quat(rel)
        axis = desc.axis_parent / np.linalg.norm(desc.axis_parent)
        twist = 2.0 * np.arctan2(q[:, 1:] @ axis, q[:, 0])
        out[desc.name] = np.unwrap(twist)
    return out


def _result(
    model: FilterModel,
    rec: _Record,
    t_ns: IntArray,
    count: int,
    covariance: FloatArray,
    runtime_s: float,
    extra_notes: list[str],
) -> EstimateResult:
    layout = model.layout
    att = rec.att[:count]
    quats = matrix_to_quat(att.reshape(-1, 3, 3)).reshape(count, -1, 4)
    # keep quaternion sign continuous
    flips = np.where(np.sum(quats[1:] * quats[:-1], axis=-1) < 0, -1.0, 1.0)
    sign = np.concatenate((np.ones((1, quats.shape[1])), np.cumprod(flips, axis=0)))
    quats = np.asarray(quats * sign[..., None], dtype=np.float64)
    vectors: dict[str, dict[str, FloatArray]] = {}
    sigmas: dict[str, dict[str, FloatArray]] = {}
    n = layout.size
    prior_var = model.vector_prior_sigma_m**2
    factor = correlation_factor(rec.nis[:count])
    misfit = _joint_misfit_variance(model, rec, count)
    for i, spec in enumerate(layout.vectors):
        vectors.setdefault(spec.joint, {})[spec.unit] = rec.u[:count, i].copy()
        dims = spec.estimated_dims
        basis = layout.u_basis[i][:, :dims]
        idx = layout.u_index[i][:dims]
        cov = basis @ covariance[np.ix_(idx, idx)] @ basis.T if dims else np.zeros((3, 3))
        if dims:
            # correlated constraint errors: the information of n steps is that of
            # n / τ independent ones; at most the σ of the plausible range
            scaled = cov * factor**2
            if model.vector_range_m > 0:
                top = np.maximum(np.diag(cov), model.vector_range_m**2 / 3.0)
                ratio = np.sqrt(
                    np.minimum(np.diag(scaled), top) / np.maximum(np.diag(scaled), 1e-300)
                )
                scaled = scaled * np.outer(ratio, ratio)
            # the joint's misfit that matching took as constraint noise, not as u error
            cov = scaled + misfit.get(spec.joint, 0.0) * (basis @ basis.T)
        if dims == 2 and spec.axis_unit is not None:
            cov = cov + prior_var * np.outer(spec.axis_unit, spec.axis_unit)
        elif dims == 0:
            held = model.held_vector_sigmas_m
            cov = cov + (prior_var if held is None else float(held[i]) ** 2) * np.eye(3)
        sigmas.setdefault(spec.joint, {})[spec.unit] = np.sqrt(np.diag(cov))
    del n
    clipped: dict[str, dict[str, int]] = {}
    for i, spec in enumerate(layout.vectors):
        clipped.setdefault(spec.joint, {})[spec.unit] = int(rec.clipped[i])
    return EstimateResult(
        t_ns=np.asarray(t_ns[:count], dtype=np.int64),
        positions_m={u: rec.r[:count, i].copy() for i, u in enumerate(layout.units)},
        velocities_m_s={u: rec.v[:count, i].copy() for i, u in enumerate(layout.units)},
        orientations={b: quats[:, i].copy() for i, b in enumerate(layout.bodies)},
        joint_angles_rad=_joint_angles(model, att),
        vectors_m=vectors,
        vector_sigma_m=sigmas,
        accel_bias_m_s2={u: rec.ba[:count, i].copy() for i, u in enumerate(layout.units)},
        gyro_bias_rad_s={b: rec.bg[:count, i].copy() for i, b in enumerate(layout.bodies)},
        nis=rec.nis[:count].copy(),
        # a step without a constraint update (constraint_update_every > 1) has no NIS
        nis_dof=np.where(np.isfinite(rec.nis[:count]), rec.dof, 0).astype(np.int64),
        unobservable=list(model.notes) + extra_notes,
        runtime_s=runtime_s,
        noise_added_sigma={
            name: np.sqrt(rec.scale[:count, g])
            for g, name in enumerate(model.observations.group_names)
        },
        start=dict(model.start),
        vectors_clipped=clipped,
        vector_sigma_factor=factor,
        vector_sigma_misfit_m={joint: math.sqrt(var) for joint, var in misfit.items()},
    )


def _joint_misfit_variance(model: FilterModel, rec: _Record, count: int) -> dict[str, float]:
    """Joint -> the variance the matching added to its position rows, m², over the run.

    The median over the steps (robust to bursts). A joint's position rows compare the
    joint point seen from its two bodies: an error δ of one of its u moves that point by
    δ, and what the matching added to R is the part of that misfit the filter took as
    constraint noise instead of correcting u. It enters the σ of the joint's u (per
    estimated component) in quadrature.
    """
    out: dict[str, float] = {}
    if count == 0:
        return out
    names = model.observations.group_names
    for joint in model.joint_names:
        name = f"joint {joint} position"
        if name in names:
            out[joint] = float(np.median(rec.scale[:count, names.index(name)]))
    return out


#: Fewer steps than this: no correlation factor (the estimate would be noise).
_MIN_STEPS_FOR_CORRELATION = 100


def correlation_factor(nis: FloatArray) -> float:
    """√τ, τ the integrated autocorrelation time of the NIS sequence (steps), at least 1.

    The filter counts every update as independent information; when the constraint
    errors are correlated over τ steps, n updates carry the information of about n / τ
    independent ones (the effective sample size), so the σ of a quantity estimated from
    them is √τ times the filter's. τ = 1 + 2 Σ ρ_k over the autocorrelations ρ_k of the
    NIS sequence up to the first that is not positive (Geyer's initial positive sequence,
    simplified); 1 with fewer than 100 steps or a constant sequence.
    """
    x = np.asarray(nis, dtype=np.float64)
    x = x[np.isfinite(x)]
    if x.size < _MIN_STEPS_FOR_CORRELATION:
        return 1.0
    x = x - x.mean()
    n = x.size
    spec = np.fft.rfft(x, 2 * n)
    acf = np.fft.irfft(spec * np.conj(spec))[:n]
    if not acf[0] > 0:
        return 1.0
    acf = acf / acf[0]
    negative = np.nonzero(acf[1:] <= 0.0)[0]
    stop = int(negative[0]) + 1 if negative.size else n
    tau = 1.0 + 2.0 * float(np.sum(acf[1:stop]))
    return math.sqrt(max(1.0, tau))


def _excitation_notes(model: FilterModel, covariance: FloatArray) -> list[str]:
    """What the motion did not excite: states whose σ barely dropped from the prior."""
    layout = model.layout
    p0 = model.initial_covariance
    notes: list[str] = []
    for i, spec in enumerate(layout.vectors):
        dims = spec.estimated_dims
        if dims == 0:
            continue
        idx = layout.u_index[i][:dims]
        basis = layout.u_basis[i][:, :dims]
        c1 = covariance[np.ix_(idx, idx)]
        c0 = p0[np.ix_(idx, idx)]
        # generalised eigenproblem: directions where the variance kept > 25 % of the prior
        w0, v0 = np.linalg.eigh(c0)
        white = v0 / np.sqrt(w0)
        ratio, vecs = np.linalg.eigh(white.T @ c1 @ white)
        for j in np.nonzero(ratio > 0.25)[0]:
            direction = basis @ (v0 @ (np.sqrt(w0) * vecs[:, j]))
            direction /= np.linalg.norm(direction)
            notes.append(
                f"joint {spec.joint}, unit {spec.unit}: u along "
                f"[{direction[0]:+.2f}, {direction[1]:+.2f}, {direction[2]:+.2f}] (unit frame) "
                f"kept {100 * math.sqrt(ratio[j]):.0f}% of its prior σ: the motion did not "
                "excite it"
            )
    # biases and attitudes: axes whose σ kept over 90 % of the prior (the gyro biases
    # start from the rest mean, already near their floor, and are not listed)
    for kind, idx_all, names in (
        ("accelerometer bias", layout.ba, layout.units),
        ("attitude", layout.theta, layout.bodies),
    ):
        for i, name in enumerate(names):
            ratio = np.sqrt(np.diag(covariance)[idx_all[i]] / np.diag(p0)[idx_all[i]])
            axes = [a for a, r in zip("xyz", ratio, strict=True) if r > 0.9]
            if axes:
                notes.append(
                    f"{kind} of {name}: axis {', '.join(axes)} kept over 90% of its prior σ "
                    "(not excited)"
                )
    return notes


def noise_adaptation_summary(result: EstimateResult, settings: FilterSettings) -> dict[str, Any]:
    """The ``noise_adaptation`` section of ``summary.yaml``: when and how much R grew.

    Per constraint group (deviations in the rows' unit: m, m/s or rad): the largest and
    the final deviation added in quadrature to its rows, the fraction of steps at which
    one was added and the first time, s; and how often each u was held at the edge of
    its plausible range.
    """
    t = np.asarray(result.t_ns)
    groups: dict[str, Any] = {}
    for name, added in result.noise_added_sigma.items():
        if added.size == 0:
            continue
        on = np.nonzero(added > 0.0)[0]
        groups[name] = {
            "max_added_sigma": float(np.max(added)),
            "final_added_sigma": float(added[-1]),
            "fraction_adapted": float(on.size / added.size),
            "first_adapted_s": None if on.size == 0 else float((t[on[0]] - t[0]) * 1e-9),
        }
    return {
        "method": "covariance matching of the innovations per constraint group, "
        "where a chi-square test rejects the nominal R"
        if settings.adapt_measurement_noise
        else "off (nominal deviations)",
        "time_constant_s": settings.noise_adapt_time_s,
        "burst_time_constant_s": settings.noise_burst_time_s,
        "false_alarm": settings.noise_false_alarm,
        "sigma_max": {
            "position_m": settings.sigma_adapted_max_m,
            "velocity_m_s": settings.sigma_adapted_max_m_s,
            "orientation_deg": math.degrees(settings.sigma_adapted_max_rad),
        },
        "groups": groups,
        "vector_range": {
            "bound_m": _vector_bound(result, settings),
            "steps_at_bound": {j: dict(units) for j, units in result.vectors_clipped.items()},
        },
        "vector_sigma_correlation_factor": float(result.vector_sigma_factor),
        # per joint, m: the matched misfit of its position rows, in the σ of its u
        "vector_sigma_misfit_m": {j: float(v) for j, v in result.vector_sigma_misfit_m.items()},
    }


def _vector_bound(result: EstimateResult, settings: FilterSettings) -> float | None:
    """The plausible-range bound of u, m (``None`` for KF2): from the start section."""
    if not settings.estimate_vectors:
        return None
    if "vector_range_m" in result.start:
        bound = result.start["vector_range_m"]
        return None if bound is None else float(bound)
    return settings.vector_range_sigmas * settings.sigma_vector_initial_m
