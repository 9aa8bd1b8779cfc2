"""Errors of an estimated trajectory against a joint-angle reference (encoders).

The reference angles (SPEC §2) go through the nominal geometry of the mechanism
(:func:`imucal.kinematics.forward.forward_kinematics`) to reference positions,
velocities and orientations, as the paper's Figs. 8-10 do; the estimate is compared
with them sample by sample:

- joint angle error: wrap(θ_est + φ0 − θ_ref) to (−π, π], per revolute joint, where the
  estimate's angle is zero at the initial pose and φ0 is the initial pose's angle
  (:func:`~imucal.kinematics.forward.initial_joint_angles`, zero when the frames are
  aligned with the reference frame at the start, the SPEC default);
- position and velocity error: est − ref in the reference frame, per unit; RMS and
  maximum of the error's norm (the paper's "absolute error");
- orientation error: the rotation vector of R_est R_refᵀ (reference frame) per body; its
  angle (RMS, maximum) and its signed component about the body's parent joint axis
  (the paper's Fig. 10 "angle error about zⁿ" for the planar pendulum).

Time bases: when the reference has the estimate's timestamps (within a tolerance) they
are used as they are. Otherwise the unwrapped reference angles are interpolated linearly
onto the estimate's timestamps inside the reference's span; samples outside it are left
out; both facts are stated in ``notes``.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
import numpy.typing as npt

from imucal.errors import InputError
from imucal.io.reference import JointAngles
from imucal.kinematics.forward import (
    DERIVATIVE_WINDOW_S,
    ForwardKinematics,
    forward_kinematics,
    initial_joint_angles,
)
from imucal.kinematics.mechanism import GROUND, Mechanism
from imucal.kinematics.rotations import matrix_to_rotvec, quat_to_matrix

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]


class Trajectory(Protocol):
    """What an estimate must provide to be compared (``EstimateResult`` does)."""

    @property
    def t_ns(self) -> IntArray: ...  # (K,)
    @property
    def positions_m(self) -> dict[str, FloatArray]: ...  # unit -> (K, 3)
    @property
    def velocities_m_s(self) -> dict[str, FloatArray]: ...  # unit -> (K, 3)
    @property
    def orientations(self) -> dict[str, FloatArray]: ...  # body -> (K, 4) w, x, y, z
    @property
    def joint_angles_rad(self) -> dict[str, FloatArray]: ...  # revolute joint -> (K,)


@dataclass(frozen=True)
class JointError:
    """Angle error statistics of one joint, deg.

    ``*_offset_removed_deg``: after removing the mean error (a reference whose zero is
    arbitrary, such as marker inverse kinematics, differs from the estimate by a
    constant).
    """

    angle_rms_deg: float
    angle_max_deg: float
    angle_rms_offset_removed_deg: float = float("nan")
    angle_max_offset_removed_deg: float = float("nan")
    angle_offset_deg: float = float("nan")


@dataclass(frozen=True)
class UnitError:
    """Position (m) and velocity (m/s) error statistics of one unit (norm of the error).

    ``position_*_across_axis_m`` leave out the error's component along the axis of the
    unit's body's parent joint (revolute joints; the full error otherwise): along a
    revolute axis the joint vectors are not observable, so that component of the
    position is only as good as the mechanism's initial vectors.
    """

    position_rms_m: float
    position_max_m: float
    velocity_rms_m_s: float
    velocity_max_m_s: float
    position_rms_across_axis_m: float
    position_max_across_axis_m: float


@dataclass(frozen=True)
class BodyError:
    """Orientation error statistics of one body (angle of the error rotation), deg."""

    orientation_rms_deg: float
    orientation_max_deg: float


@dataclass(frozen=True)
class ReferenceComparison:
    """An estimate against the reference.

    Attributes
    ----------
    t_ns
        Shape (M,), the estimate's timestamps the comparison covers.
    index
        Shape (M,), their indices in the estimate.
    reference
        Reference kinematics on ``t_ns``.
    angle_error_rad
        Revolute joint -> (M,) θ_est − θ_ref, wrapped, rad.
    position_error_m
        Unit -> (M, 3) est − ref, m, reference frame.
    position_error_across_axis_m
        Unit -> (M, 3) the position error without its component along the axis of the
        unit's body's parent joint (revolute; the full error otherwise), m.
    velocity_error_m_s
        Unit -> (M, 3) est − ref, m/s, reference frame.
    orientation_error_rad
        Body -> (M, 3) rotation vector of R_est R_refᵀ, rad, reference frame.
    axis_angle_error_rad
        Body -> (M,) its component about the body's parent joint axis (revolute), rad.
    joints, units, bodies
        Statistics per joint, unit and body.
    notes
        How the time bases were matched, which geometry was used.
    """

    t_ns: IntArray
    index: IntArray
    reference: ForwardKinematics
    angle_error_rad: dict[str, FloatArray]
    position_error_m: dict[str, FloatArray]
    position_error_across_axis_m: dict[str, FloatArray]
    velocity_error_m_s: dict[str, FloatArray]
    orientation_error_rad: dict[str, FloatArray]
    axis_angle_error_rad: dict[str, FloatArray]
    joints: dict[str, JointError]
    units: dict[str, UnitError]
    bodies: dict[str, BodyError]
    notes: list[str] = field(default_factory=list)

    def summary(self) -> dict[str, dict[str, dict[str, float]]]:
        """Plain mappings for ``summary.yaml``: ``joints``, ``units`` and ``bodies``."""
        return {
            "joints": {k: vars(v).copy() for k, v in self.joints.items()},
            "units": {k: vars(v).copy() for k, v in self.units.items()},
            "bodies": {k: vars(v).copy() for k, v in self.bodies.items()},
        }


def wrap_angle(angle_rad: FloatArray) -> FloatArray:
    """Angles wrapped to (−π, π], rad."""
    wrapped: FloatArray = np.pi - np.mod(np.pi - angle_rad, 2.0 * np.pi)
    return wrapped


def reference_on(
    reference: JointAngles, t_ns: IntArray, *, tolerance_ns: int = 0
) -> tuple[JointAngles, IntArray, list[str]]:
    """The reference on the timestamps ``t_ns`` (see the module notes).

    Returns
    -------
    angles
        The reference on the covered timestamps.
    index
        Indices into ``t_ns`` of the covered timestamps.
    notes
        What was done.

    Raises
    ------
    InputError
        No overlap between the reference and ``t_ns``.
    """
    t_ns = np.asarray(t_ns, dtype=np.int64)
    t_ref = reference.t_ns
    if t_ref.shape == t_ns.shape and np.all(np.abs(t_ref - t_ns) <= tolerance_ns):
        return (
            JointAngles(t_ns=t_ns.copy(), angles_rad=dict(reference.angles_rad)),
            np.arange(t_ns.size),
            [],
        )
    inside = (t_ns >= t_ref[0]) & (t_ns <= t_ref[-1])
    index = np.flatnonzero(inside)
    if index.size < 2:
        raise InputError(
            f"the reference ({t_ref[0]} .. {t_ref[-1]} ns) does not overlap the logs "
            f"({t_ns[0]} .. {t_ns[-1]} ns)"
        )
    x = (t_ref - t_ref[0]).astype(np.float64)
    xi = (t_ns[index] - t_ref[0]).astype(np.float64)
    angles = {
        name: np.interp(xi, x, np.unwrap(values)) for name, values in reference.angles_rad.items()
    }
    notes = [
        "reference timestamps differ from the logs': reference angles interpolated "
        "linearly onto the logs' timestamps"
    ]
    if index.size < t_ns.size:
        notes.append(
            f"{t_ns.size - index.size} of {t_ns.size} samples lie outside the reference's "
            "time span and are not compared"
        )
    return JointAngles(t_ns=t_ns[index].copy(), angles_rad=angles), index, notes


def compare_to_reference(
    mechanism: Mechanism,
    estimate: Trajectory,
    reference: JointAngles,
    *,
    vectors_m: Mapping[str, Mapping[str, FloatArray]] | None = None,
    alignments: Mapping[str, FloatArray] | None = None,
    tolerance_ns: int = 0,
    derivative_window_s: float = DERIVATIVE_WINDOW_S,
    source: str | None = None,
) -> ReferenceComparison:
    """Errors of ``estimate`` against the reference angles through the nominal geometry.

    Parameters
    ----------
    mechanism
        The mechanism.
    estimate
        The estimated trajectory (e.g. ``EstimateResult``).
    reference
        Joint angles from encoders (SPEC §2).
    vectors_m
        Joint -> unit -> (3,) vectors for the nominal geometry, m, unit frame; default
        the mechanism's ``vectors``.
    alignments
        Unit -> (3, 3) A_1n; identity for units missing here.
    tolerance_ns
        Largest timestamp difference accepted as "the same time base", ns.
    derivative_window_s
        Savitzky-Golay window of the reference joint rates, s.
    source
        Name of the reference (file) for messages.

    Raises
    ------
    InputError
        The reference lacks a revolute joint's column or does not overlap the estimate.
    """
    angles, index, notes = reference_on(reference, estimate.t_ns, tolerance_ns=tolerance_ns)
    extra = sorted(set(reference.angles_rad) - set(mechanism.joints))
    if extra:
        notes.append(f"reference columns not in the mechanism ignored: {', '.join(extra)}")
    notes.append(
        "reference positions and velocities through "
        + ("the given vectors" if vectors_m else "the mechanism's vectors (initial estimates)")
    )
    ref = forward_kinematics(
        mechanism,
        angles,
        vectors_m=vectors_m,
        alignments=alignments,
        derivative_window_s=derivative_window_s,
        source=source,
    )
    # Within half a window of either end the Savitzky-Golay derivative is a one-sided
    # extrapolation (its noise gain there is many times the centred one's): not compared.
    t_s = (ref.t_ns - ref.t_ns[0]).astype(np.float64) * 1e-9
    half = 0.5 * derivative_window_s
    keep = (t_s >= half - 1e-9) & (t_s[-1] - t_s >= half - 1e-9)
    if np.count_nonzero(keep) >= 2 and not keep.all():
        notes.append(
            f"the first and last {half:g} s are not compared: the reference velocities there "
            "would be a one-sided extrapolation of the Savitzky-Golay derivative"
        )
        ref, index = _subset(ref, keep), index[keep]
    return compare_kinematics(mechanism, estimate, ref, index, notes)


def _subset(ref: ForwardKinematics, keep: npt.NDArray[np.bool_]) -> ForwardKinematics:
    """The samples ``keep`` (shape (K,), bool) of ``ref``."""

    def cut(values: dict[str, FloatArray]) -> dict[str, FloatArray]:
        return {name: array[keep] for name, array in values.items()}

    return ForwardKinematics(
        t_ns=ref.t_ns[keep],
        joint_angles_rad=cut(ref.joint_angles_rad),
        joint_rates_rad_s=cut(ref.joint_rates_rad_s),
        positions_m=cut(ref.positions_m),
        velocities_m_s=cut(ref.velocities_m_s),
        orientations=cut(ref.orientations),
        angular_velocities_rad_s=cut(ref.angular_velocities_rad_s),
        joint_centres_m=cut(ref.joint_centres_m),
    )


def compare_kinematics(
    mechanism: Mechanism,
    estimate: Trajectory,
    ref: ForwardKinematics,
    index: IntArray,
    notes: list[str],
) -> ReferenceComparison:
    """Errors of ``estimate`` (its samples ``index``, (M,)) against reference kinematics
    ``ref`` on those samples (the encoders' through the geometry, or a simulation's truth).
    """
    angle_error: dict[str, FloatArray] = {}
    joints: dict[str, JointError] = {}
    phi0 = initial_joint_angles(mechanism)
    for name, ref_angle in ref.joint_angles_rad.items():
        if name not in estimate.joint_angles_rad:
            continue
        est_angle = np.asarray(estimate.joint_angles_rad[name])[index] + phi0[name]
        err = wrap_angle(est_angle - ref_angle)
        angle_error[name] = err
        centred = err - float(np.mean(err))
        joints[name] = JointError(
            angle_rms_deg=float(np.degrees(np.sqrt(np.mean(err**2)))),
            angle_max_deg=float(np.degrees(np.max(np.abs(err)))),
            angle_rms_offset_removed_deg=float(np.degrees(np.sqrt(np.mean(centred**2)))),
            angle_max_offset_removed_deg=float(np.degrees(np.max(np.abs(centred)))),
            angle_offset_deg=float(np.degrees(np.mean(err))),
        )
    position_error: dict[str, FloatArray] = {}
    position_across: dict[str, FloatArray] = {}
    velocity_error: dict[str, FloatArray] = {}
    units: dict[str, UnitError] = {}
    for unit in mechanism.units():
        dp = np.asarray(estimate.positions_m[unit])[index] - ref.positions_m[unit]
        dv = np.asarray(estimate.velocities_m_s[unit])[index] - ref.velocities_m_s[unit]
        position_error[unit] = dp
        velocity_error[unit] = dv
        p, v = np.linalg.norm(dp, axis=1), np.linalg.norm(dv, axis=1)
        joint = mechanism.parent_joint(mechanism.body_of(unit))
        across = dp
        if joint.type == "revolute" and joint.axis is not None:
            axis_n = _axis_in_reference(mechanism, ref, joint.parent, joint.axis)
            across = dp - np.einsum("ki,ki->k", dp, axis_n)[:, None] * axis_n
        position_across[unit] = across
        pa = np.linalg.norm(across, axis=1)
        units[unit] = UnitError(
            position_rms_m=float(np.sqrt(np.mean(p**2))),
            position_max_m=float(np.max(p)),
            velocity_rms_m_s=float(np.sqrt(np.mean(v**2))),
            velocity_max_m_s=float(np.max(v)),
            position_rms_across_axis_m=float(np.sqrt(np.mean(pa**2))),
            position_max_across_axis_m=float(np.max(pa)),
        )
    orientation_error: dict[str, FloatArray] = {}
    axis_error: dict[str, FloatArray] = {}
    bodies: dict[str, BodyError] = {}
    for body in mechanism.bodies:
        r_est = quat_to_matrix(np.asarray(estimate.orientations[body])[index])
        r_ref = quat_to_matrix(ref.orientations[body])
        rotvec = matrix_to_rotvec(r_est @ np.swapaxes(r_ref, -1, -2))
        orientation_error[body] = rotvec
        angle = np.linalg.norm(rotvec, axis=1)
        bodies[body] = BodyError(
            orientation_rms_deg=float(np.degrees(np.sqrt(np.mean(angle**2)))),
            orientation_max_deg=float(np.degrees(np.max(angle))),
        )
        joint = mechanism.parent_joint(body)
        if joint.type == "revolute" and joint.axis is not None:
            axis_n = _axis_in_reference(mechanism, ref, joint.parent, joint.axis)
            axis_error[body] = np.einsum("ki,ki->k", rotvec, axis_n)
    return ReferenceComparison(
        t_ns=ref.t_ns,
        index=index,
        reference=ref,
        angle_error_rad=angle_error,
        position_error_m=position_error,
        position_error_across_axis_m=position_across,
        velocity_error_m_s=velocity_error,
        orientation_error_rad=orientation_error,
        axis_angle_error_rad=axis_error,
        joints=joints,
        units=units,
        bodies=bodies,
        notes=notes,
    )


def _axis_in_reference(
    mechanism: Mechanism, ref: ForwardKinematics, parent: str, axis0: FloatArray
) -> FloatArray:
    """The joint axis in the reference frame over time, (M, 3)."""
    n = ref.t_ns.shape[0]
    if parent == GROUND:
        return np.broadcast_to(axis0, (n, 3)).copy()
    q0 = mechanism.bodies[parent].initial_orientation
    r_p0 = np.eye(3) if q0 is None else quat_to_matrix(q0)
    axis_p = r_p0.T @ axis0
    out: FloatArray = np.einsum("kij,j->ki", quat_to_matrix(ref.orientations[parent]), axis_p)
    return out


@dataclass(frozen=True)
class VectorErrors:
    """Errors of the estimated joint vectors ū against known (true) vectors.

    The error of each vector (est − true, unit frame) is split into its component along
    the joint axis (revolute joints: that component is unobservable from the joint's
    constraints) and the rest. Sums are of absolute components over all vectors, as the
    paper's Fig. 11 ("sum of the absolute errors of the components").

    Attributes
    ----------
    initial_sum_m
        Σ |components| of the errors of the mechanism's (initial) vectors, m.
    initial_sum_observable_m
        The same without the along-axis components, m.
    sum_m
        Shape (K,), Σ |components| of all errors, m (one value when the vectors were
        held fixed).
    sum_observable_m
        Shape (K,), Σ |components| of the errors with the along-axis part removed, m.
    sum_along_axis_m
        Shape (K,), Σ |along-axis component|, m (zero for non-revolute joints).
    final_m
        Joint -> unit -> (3,) final error, m, unit frame.
    axis_in_unit
        Joint -> unit -> (3,) the joint axis in the unit's frame (revolute joints).
    """

    initial_sum_m: float
    initial_sum_observable_m: float
    sum_m: FloatArray
    sum_observable_m: FloatArray
    sum_along_axis_m: FloatArray
    final_m: dict[str, dict[str, FloatArray]]
    axis_in_unit: dict[str, dict[str, FloatArray]]

    def summary(self) -> dict[str, Any]:
        """Plain mapping for ``summary.yaml``."""
        return {
            "initial_sum_m": self.initial_sum_m,
            "final_sum_m": float(self.sum_m[-1]),
            "initial_sum_observable_m": self.initial_sum_observable_m,
            "final_sum_observable_m": float(self.sum_observable_m[-1]),
            "final_sum_along_axis_m": float(self.sum_along_axis_m[-1]),
            "final_errors": {j: dict(units) for j, units in self.final_m.items()},
        }


def _split(err: FloatArray, axis: FloatArray | None) -> tuple[FloatArray, FloatArray]:
    """(along-axis component (K,), the rest (K, 3)) of errors (K, 3)."""
    if axis is None:
        return np.zeros(err.shape[0]), err
    along = err @ axis
    return along, err - along[:, None] * axis


def unit_axes(
    mechanism: Mechanism, alignments: Mapping[str, FloatArray] | None = None
) -> dict[str, dict[str, FloatArray]]:
    """Joint -> unit -> (3,) the revolute joint's axis in each unit's frame.

    At the initial pose the unit frame of unit n on body b is R_b0 A_1n (body -> n), so
    the axis a (reference frame, initial pose) is (R_b0 A_1n)ᵀ a in it.
    """
    out: dict[str, dict[str, FloatArray]] = {}
    for name, joint in mechanism.joints.items():
        if joint.type != "revolute" or joint.axis is None:
            continue
        per_unit: dict[str, FloatArray] = {}
        for unit in joint.vectors_m:
            body = mechanism.bodies[mechanism.body_of(unit)]
            q0 = body.initial_orientation
            r0 = np.eye(3) if q0 is None else quat_to_matrix(q0)
            a_1n = np.eye(3) if alignments is None else alignments.get(unit, np.eye(3))
            axis = (r0 @ a_1n).T @ joint.axis
            per_unit[unit] = axis / np.linalg.norm(axis)
        out[name] = per_unit
    return out


def vector_errors(
    mechanism: Mechanism,
    vectors_m: Mapping[str, Mapping[str, FloatArray]],
    true_vectors_m: Mapping[str, Mapping[str, FloatArray]],
    *,
    alignments: Mapping[str, FloatArray] | None = None,
) -> VectorErrors:
    """Errors of estimated vectors over time against the true ones (see
    :class:`VectorErrors`).

    Parameters
    ----------
    vectors_m
        Joint -> unit -> (K, 3) (or (3,) for a fixed vector) estimate, m, unit frame.
    true_vectors_m
        Joint -> unit -> (3,) true vector, m, unit frame.
    alignments
        Unit -> A_1n, for the axis in each unit frame (identity by default).

    Raises
    ------
    InputError
        A true vector is missing for an estimated one.
    """
    axes = unit_axes(mechanism, alignments)
    initial_total = 0.0
    initial_observable = 0.0
    total: FloatArray | None = None
    observable: FloatArray | None = None
    along_sum: FloatArray | None = None
    final: dict[str, dict[str, FloatArray]] = {}
    for joint, units in vectors_m.items():
        for unit, estimate in units.items():
            if unit not in true_vectors_m.get(joint, {}):
                raise InputError(f"no true vector for joint {joint!r}, unit {unit!r}")
            true = np.asarray(true_vectors_m[joint][unit], dtype=np.float64)
            est = np.atleast_2d(np.asarray(estimate, dtype=np.float64))
            err = est - true
            axis = axes.get(joint, {}).get(unit)
            along, perp = _split(err, axis)
            if joint in mechanism.joints and unit in mechanism.joints[joint].vectors_m:
                err0 = np.atleast_2d(mechanism.joints[joint].vectors_m[unit] - true)
                _, perp0 = _split(err0, axis)
                initial_total += float(np.abs(err0).sum())
                initial_observable += float(np.abs(perp0).sum())
            t = np.abs(err).sum(axis=1)
            o = np.abs(perp).sum(axis=1)
            a = np.abs(along)
            total = t if total is None else total + t
            observable = o if observable is None else observable + o
            along_sum = a if along_sum is None else along_sum + a
            final.setdefault(joint, {})[unit] = err[-1]
    if total is None or observable is None or along_sum is None:
        raise InputError("no vectors to compare")
    return VectorErrors(
        initial_sum_m=initial_total,
        initial_sum_observable_m=initial_observable,
        sum_m=total,
        sum_observable_m=observable,
        sum_along_axis_m=along_sum,
        final_m=final,
        axis_in_unit=axes,
    )
