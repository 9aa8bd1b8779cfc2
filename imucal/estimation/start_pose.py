"""The initial pose search: the joint angles that explain the first samples of a moving start.

A recording that starts without a quasi-static window (or with one too short to give the
tilt from gravity) starts in an unknown pose: the mechanism file's frames are its zero
pose (SPEC §5), and a log cut in the middle of a swing is tens of degrees away from it.
:func:`search_initial_pose` finds the revolute joint angles q (one per joint, in the
mechanism's zero-pose frames) that best explain the accelerometers over the first
``pose_search_s`` seconds through the chain's kinematics:

    f̃_n(t) = A_1nᵀ [A_b(t)ᵀ (a_J(t) − g) + ω̇_b × ρ_n + ω_b × (ω_b × ρ_n)] + noise

with A_b(t) = A_b(q) G_b(t) (the forward kinematics at the first sample, then the body's
own gyro integrated), ρ_n = −A_1n u_n the unit's arm from its body's joint point (body
frame), ω_b and ω̇_b the body's measured rate and its smoothed derivative, and a_J the
acceleration of the joint point, from the parent's motion the same way (zero at a ground
joint). Each joint's angle is first found globally on a grid, down the tree (a body's
accelerometers depend only on its own and its ancestors' angles); the grid's best
combinations start a least-squares fit of the angles (multi-start, the lowest residual
wins), refined with the errors of the vectors u and the accelerometer biases as nuisance
parameters (their priors: ``sigma_vector_initial_m``, the noise's bias σ). The covariance
of q is the Gauss-Newton one with the nuisances marginalised, the residual's σ scaled to
what the fit leaves and widened for its correlation in time: it is taken from the data,
not invented. A joint whose σ exceeds :data:`MAX_SEARCHED_SIGMA_RAD` is not pinned by the
first samples (a rotation about the vertical, say): it is held at the zero pose with the
no-window prior (``sigma_tilt_no_window_rad``), and the others are searched again.

When the found angles are consistent with the zero pose (χ² against it with the search's
covariance plus that prior, :data:`ZERO_POSE_CONFIDENCE`), the start is the one without
a search. Otherwise the filter's initial attitudes are ``A_b(q)``, and their covariance is
the one of q mapped through the chain (correlated, ``δθ_b = Σ_j A_bᵀ n_j δq_j`` over the
joints up to the body, n_j the joint axis in the reference frame at the found pose) plus,
in the directions perpendicular to the body's joint axes (which the search does not move),
the no-window prior: P0 is widened exactly where the search could not pin the pose.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from itertools import product
from typing import Any

import numpy as np
import numpy.typing as npt

from imucal import chi2
from imucal.estimation.settings import FilterSettings, UnitInput
from imucal.estimation.start import InitialWindow
from imucal.kinematics.mechanism import Mechanism
from imucal.kinematics.rotations import quat_to_matrix, rotvec_to_matrix, skew

FloatArray = npt.NDArray[np.float64]

#: Grid of the global search per joint angle, rad (5°).
GRID_STEP_RAD = math.radians(5.0)
#: Smallest number of samples the search uses (a low rate or a short log).
MIN_SEARCH_SAMPLES = 5
#: A joint angle whose σ from the search exceeds this is not pinned by the first samples
#: (a rotation about the vertical, say): held at the mechanism's zero pose, rad (30°).
MAX_SEARCHED_SIGMA_RAD = math.radians(30.0)
#: The zero pose is kept unless the found angles differ from it at this confidence (χ² of
#: the angles with the search's covariance plus the no-window prior, their number of
#: degrees of freedom).
ZERO_POSE_CONFIDENCE = 0.999
#: At most this many combinations of grid minima are refined (multi-start).
MAX_STARTS = 32


@dataclass(frozen=True)
class InitialPose:
    """The result of :func:`search_initial_pose`.

    Attributes
    ----------
    attitudes
        Shape (nb, 3, 3), body-to-reference attitudes at the first sample (body order).
    theta_covariance
        Shape (3 nb, 3 nb), covariance of the attitude errors δθ (body frames), rad².
    angles_rad
        Joint -> angle at the first sample from the mechanism's zero pose, rad (revolute
        joints; a held joint 0).
    sigma_rad
        Joint -> 1σ of that angle, rad.
    how
        Joint -> ``"searched"`` or why it was not (``"held: not pinned ..."``, ``"fixed"``,
        ``"spherical: mechanism frames"``).
    residual_rms_m_s2
        RMS of the accelerometer residual at the found pose with the mechanism's u (the
        nuisances not applied), m/s².
    residual_normalised_rms
        The same divided by the residual's σ the fit settled on (the sensors' white noise
        scaled to what the best fit left).
    residual_at_zero_rms_m_s2
        RMS of the residual at the mechanism's zero pose, m/s² (for comparison).
    samples
        Samples used.
    starts
        Number of least-squares starts.
    correlation_factor
        The factor by which the residual's correlation in time widened the covariance.
    delta_chi2, delta_chi2_bound
        χ² of the found angles against the zero pose (covariance: the search's plus the
        no-window prior ``sigma_tilt_no_window_rad``² per angle), and the bound it must
        pass (:data:`ZERO_POSE_CONFIDENCE`).
    moved
        The found pose is used (``delta_chi2 > delta_chi2_bound``); otherwise the start
        is the one without a search (the zero pose is consistent with the data).
    """

    attitudes: FloatArray
    theta_covariance: FloatArray
    angles_rad: dict[str, float]
    sigma_rad: dict[str, float]
    how: dict[str, str]
    residual_rms_m_s2: float
    residual_normalised_rms: float
    residual_at_zero_rms_m_s2: float
    samples: int
    starts: int
    correlation_factor: float
    delta_chi2: float
    delta_chi2_bound: float
    moved: bool

    def summary(self) -> dict[str, Any]:
        """The ``start.pose`` entry of ``summary.yaml`` (angles and σ in degrees)."""
        return {
            "how": "search: the joint angles that best explain the first samples' "
            "accelerometers through the chain's kinematics (multi-start least squares)",
            "samples": self.samples,
            "starts": self.starts,
            "residual_rms_m_s2": self.residual_rms_m_s2,
            "residual_normalised_rms": self.residual_normalised_rms,
            "residual_at_zero_pose_rms_m_s2": self.residual_at_zero_rms_m_s2,
            "correlation_factor": self.correlation_factor,
            "chi2_vs_zero_pose": self.delta_chi2,
            "chi2_bound": self.delta_chi2_bound,
            "used": self.moved,
            "angle_deg": {j: math.degrees(v) for j, v in self.angles_rad.items()},
            "sigma_deg": {j: math.degrees(v) for j, v in self.sigma_rad.items()},
            "joints": dict(self.how),
        }


def pose_start_entries(pose: InitialPose) -> dict[str, Any]:
    """The entries of ``summary.yaml``'s ``start`` section for a searched pose: ``pose``
    (how, residual, angles and σ per joint, whether it was used) and, when it was, the
    attitude and accel-bias sources."""
    if not pose.moved:
        return {"pose": pose.summary()}
    return {
        "attitude": "pose search over the first samples (start.pose), in the mechanism's "
        "frames; no window long enough for the tilt",
        "accel_bias": "prior (no window long enough)",
        "pose": pose.summary(),
    }


def pose_outcome_line(start: dict[str, Any]) -> str | None:
    """One line on the pose search of a run's ``start`` section (``summary.yaml``), for
    the command's stderr; ``None`` when the start did not search its pose.

    Parameters
    ----------
    start
        The ``start`` section; its ``pose`` entry (:meth:`InitialPose.summary`: angles and
        σ in degrees, the χ² against the zero pose and its bound) when the pose was
        searched, and ``burn_in`` (its length ``s``, s) when the run burned in.
    """
    pose = start.get("pose")
    if not pose:
        return None
    angles = ", ".join(
        f"{joint} {angle:+.1f}±{pose['sigma_deg'][joint]:.1f}°"
        for joint, angle in pose["angle_deg"].items()
    )
    verdict = (
        "used: the run starts at the found pose"
        if pose["used"]
        else "consistent with the zero pose, which is kept"
    )
    line = (
        f"start: pose search over {pose['samples']} samples found {angles or 'no angle'} "
        f"(chi2 vs the zero pose {pose['chi2_vs_zero_pose']:.1f}, bound "
        f"{pose['chi2_bound']:.1f}; residual {pose['residual_rms_m_s2']:.2f} m/s2 against "
        f"{pose['residual_at_zero_pose_rms_m_s2']:.2f} at the zero pose); {verdict}"
    )
    burn = start.get("burn_in")
    if burn:
        line += (
            f"; burn-in over the first {burn['s']:.2f} s to learn the constraints' R, "
            "then restarted (start.burn_in)"
        )
    return line


def needs_pose_search(window: InitialWindow, settings: FilterSettings) -> bool:
    """Whether the start searches its pose: a detected window shorter than
    ``settings.pose_search_below_s`` (0 switches the search off); never for a declared
    rest (``initial_rest_s``)."""
    if settings.pose_search_below_s <= 0 or settings.initial_rest_s > 0:
        return False
    return window.how == "detected" and window.duration_s < settings.pose_search_below_s


@dataclass(frozen=True)
class _Chain:
    """The precomputed kinematics of the search window (body order)."""

    bodies: list[str]
    parent: list[int]  # parent body index, -1 for ground
    joint: list[str]  # parent joint name per body
    joint_type: list[str]
    axis_parent: list[FloatArray]  # revolute axis in the parent's zero-pose frame
    rel0: list[FloatArray]  # zero-pose A_pᵀ A_c
    gyro_rot: FloatArray  # (K, nb, 3, 3): G_b(k), attitude change since the first sample
    arm_acc: list[FloatArray]  # per body (K, n_units, 3): ω̇×ρ + ω×(ω×ρ), body frame
    joint_acc: list[FloatArray]  # per body (K, 3): the same for its joint point in the parent
    unit_align: list[FloatArray]  # per body (n_units, 3, 3) A_1n
    measured: list[FloatArray]  # per body (K, n_units, 3) f̃_n
    row_sigma: list[FloatArray]  # per body (K, n_units, 3): 1σ of each residual, m/s²
    lev: list[FloatArray]  # per body (K, 3, 3): L = [ω̇]× + [ω]×², 1/s²
    n_vectors: int  # vectors u the search adjusts (nuisance parameters)
    bias_sigma: FloatArray  # (Σ units, 3): prior σ of the accel biases (nuisance), m/s²
    arm_vec: list[list[int]]  # per body and unit: index of its parent joint's u
    rho_vec: list[list[tuple[float, int, FloatArray]]]  # per body: (weight, u index, A_1m)
    gravity: FloatArray


def _lever_matrices(w: FloatArray, dw: FloatArray) -> FloatArray:
    """L = [ω̇]× + [ω]×[ω]× per sample, (K, 3, 3), 1/s², for rates (K, 3) rad/s."""
    return np.asarray([skew(a) + skew(b) @ skew(b) for a, b in zip(dw, w, strict=True)])


def _rot_axis(axis: FloatArray, angle: float) -> FloatArray:
    return rotvec_to_matrix(axis * angle)


def _chain(
    mechanism: Mechanism,
    inputs: dict[str, UnitInput],
    gyro_units: list[str],
    nominal: FloatArray,
    rate_hz: float,
    samples: int,
    sigma_ba: float,
) -> _Chain:
    """The search window's kinematics: rates and their derivatives, the gyro-integrated
    attitude changes, the lever-arm accelerations of every unit and joint point for the
    mechanism's u, the measured specific forces and their noise σ (body order)."""
    names = list(mechanism.bodies)
    dt = 1.0 / rate_hz
    total = inputs[gyro_units[0]].accel_m_s2.shape[0]
    # the rate and its derivative: a local quadratic (Savitzky-Golay, 7 samples) over a
    # few more samples than the window, so the window's end is not an edge
    span = min(total, samples + 4)
    parents: list[int] = []
    joints: list[str] = []
    types: list[str] = []
    axes: list[FloatArray] = []
    rels: list[FloatArray] = []
    gyro_rot = np.empty((samples, len(names), 3, 3))
    arm_acc, joint_acc, aligns, measured, row_sigma = [], [], [], [], []
    levs: list[FloatArray] = []
    bias_sigma: list[FloatArray] = []
    arm_vec: list[list[int]] = []
    rho_vec: list[list[tuple[float, int, FloatArray]]] = []
    vec_keys: dict[tuple[str, str], int] = {}

    def vec_index(joint: str, unit: str) -> int:
        return vec_keys.setdefault((joint, unit), len(vec_keys))

    omega_all, domega_all = [], []
    for b in range(len(names)):
        g_in = inputs[gyro_units[b]]
        assert g_in.gyro_rad_s is not None
        w = g_in.gyro_rad_s[:span] @ g_in.alignment.T
        if span >= 7:
            from scipy.signal import savgol_filter  # only a moving start needs scipy

            dw = savgol_filter(w, 7, 2, deriv=1, delta=dt, axis=0)
        else:
            dw = np.gradient(w, dt, axis=0) if span > 1 else np.zeros_like(w)
        omega_all.append(w[:samples])
        domega_all.append(dw[:samples])
        rot = np.eye(3)
        gyro_rot[0, b] = rot
        for k in range(1, samples):
            rot = rot @ rotvec_to_matrix(0.5 * (w[k - 1] + w[k]) * dt)
            gyro_rot[k, b] = rot
    for b, name in enumerate(names):
        body = mechanism.bodies[name]
        joint = mechanism.parent_joint(name)
        p = -1 if joint.parent == "ground" else names.index(joint.parent)
        n_p = np.eye(3) if p < 0 else nominal[p]
        parents.append(p)
        joints.append(joint.name)
        types.append(joint.type)
        axis = np.zeros(3) if joint.axis is None else np.asarray(joint.axis, dtype=np.float64)
        if np.linalg.norm(axis) > 0:
            axis = axis / np.linalg.norm(axis)
        axes.append(n_p.T @ axis)
        rels.append(n_p.T @ nominal[b])
        w, dw = omega_all[b], domega_all[b]

        def lever(x: FloatArray, w: FloatArray = w, dw: FloatArray = dw) -> FloatArray:
            """ω̇ × x + ω × (ω × x), (K, 3) for body-frame arms x (3,) or (K, 3)."""
            return np.cross(dw, x) + np.cross(w, np.cross(w, x))

        align = np.asarray([inputs[u].alignment for u in body.units])
        arms = [-align[i] @ np.asarray(joint.vectors_m[u]) for i, u in enumerate(body.units)]
        arm_acc.append(np.stack([lever(a) for a in arms], axis=1))
        aligns.append(align)
        measured.append(np.stack([inputs[u].accel_m_s2[:samples] for u in body.units], axis=1))
        # the accelerometers' own noise (white and bias prior); the search scales it to
        # the residual it finds (model errors of a real rig dominate)
        lev = _lever_matrices(w, dw)
        var = []
        for u in body.units:
            noise = inputs[u].accel_noise
            base = np.asarray(noise.white_noise_density) ** 2 * rate_hz
            var.append(np.broadcast_to(base, (samples, 3)))
            gm = np.asarray(noise.gm_sigma, dtype=np.float64)
            bias_sigma.append(np.where(gm > 0, gm, sigma_ba))
        row_sigma.append(np.sqrt(np.stack(var, axis=1)))
        levs.append(lev)
        arm_vec.append([vec_index(joint.name, u) for u in body.units])
        if p >= 0:
            pj = mechanism.parent_joint(joint.parent)
            p_units = mechanism.bodies[joint.parent].units
            weight = 1.0 / len(p_units)
            rho_vec.append(
                [(weight, vec_index(joint.name, m), inputs[m].alignment) for m in p_units]
                + [(-weight, vec_index(pj.name, m), inputs[m].alignment) for m in p_units]
            )
        else:
            rho_vec.append([])
        if p >= 0:
            # the joint point on the parent, from the parent's own joint point (body frame):
            # the mean over the parent's units of A_1m (u_m^joint − u_m^parent joint)
            pj = mechanism.parent_joint(joint.parent)
            p_units = mechanism.bodies[joint.parent].units
            p_align = [inputs[m].alignment for m in p_units]
            rho = np.mean(
                [
                    a @ (np.asarray(joint.vectors_m[m]) - np.asarray(pj.vectors_m[m]))
                    for a, m in zip(p_align, p_units, strict=True)
                ],
                axis=0,
            )
            joint_acc.append(
                np.cross(domega_all[p], rho) + np.cross(omega_all[p], np.cross(omega_all[p], rho))
            )
        else:
            joint_acc.append(np.zeros((samples, 3)))
    return _Chain(
        bodies=names,
        parent=parents,
        joint=joints,
        joint_type=types,
        axis_parent=axes,
        rel0=rels,
        gyro_rot=gyro_rot,
        arm_acc=arm_acc,
        joint_acc=joint_acc,
        unit_align=aligns,
        measured=measured,
        row_sigma=row_sigma,
        lev=levs,
        n_vectors=len(vec_keys),
        bias_sigma=np.asarray(bias_sigma).reshape(-1, 3),
        arm_vec=arm_vec,
        rho_vec=rho_vec,
        gravity=np.asarray(mechanism.gravity_m_s2, dtype=np.float64),
    )


def _body_attitude(chain: _Chain, b: int, parent_att: FloatArray, angle: float) -> FloatArray:
    """A_b at the first sample from its parent's attitude and its joint angle."""
    if chain.joint_type[b] == "revolute":
        return parent_att @ _rot_axis(chain.axis_parent[b], angle) @ chain.rel0[b]
    return parent_att @ chain.rel0[b]


def _body_residual(
    chain: _Chain,
    b: int,
    att0: FloatArray,
    point_acc: FloatArray,
    du: FloatArray | None = None,
) -> tuple[FloatArray, FloatArray]:
    """Weighted residual (K, n_units, 3) of body b's accelerometers for its attitude at
    the first sample (3, 3), the acceleration of its joint point (K, 3) in n, m/s², and
    the vectors' errors δu (nvec, 3), m; also the body's attitudes (K, 3, 3)."""
    att = att0 @ chain.gyro_rot[:, b]  # (K, 3, 3)
    body_frame = np.einsum("kji,kj->ki", att, point_acc - chain.gravity)
    predicted = body_frame[:, None, :] + chain.arm_acc[b]
    if du is not None:
        # the units' arms −A_1n u_n moved by −A_1n δu_n
        shift = np.stack([-chain.unit_align[b][i] @ du[v] for i, v in enumerate(chain.arm_vec[b])])
        predicted = predicted + np.einsum("kij,nj->kni", chain.lev[b], shift)
    unit_frame = np.einsum("nji,knj->kni", chain.unit_align[b], predicted)
    return (unit_frame - chain.measured[b]) / chain.row_sigma[b], att


def _residuals(
    chain: _Chain, angles: FloatArray, weighted: bool = True, du: FloatArray | None = None
) -> FloatArray:
    """All accelerometer residuals (K, Σ units, 3) for joint angles (nb,), rad: divided by
    their 1σ (``weighted``), or in m/s²."""
    nb = len(chain.bodies)
    att0 = np.empty((nb, 3, 3))
    atts: list[FloatArray] = []
    point: list[FloatArray] = []
    out = []
    for b in range(nb):
        p = chain.parent[b]
        parent_att = np.eye(3) if p < 0 else att0[p]
        att0[b] = _body_attitude(chain, b, parent_att, float(angles[b]))
        acc = (
            np.zeros_like(chain.joint_acc[b])
            if p < 0
            else point[p] + np.einsum("kij,kj->ki", atts[p], chain.joint_acc[b])
        )
        if p >= 0 and du is not None:
            drho = np.sum([w * (a @ du[v]) for w, v, a in chain.rho_vec[b]], axis=0)
            acc = acc + np.einsum("kij,kjl,l->ki", atts[p], chain.lev[p], drho)
        res, att = _body_residual(chain, b, att0[b], acc, du)
        atts.append(att)
        point.append(acc)
        out.append(res if weighted else res * chain.row_sigma[b])
    return np.concatenate(out, axis=1)


def _du_jacobian(chain: _Chain, angles: FloatArray) -> FloatArray:
    """∂(weighted residual)/∂δu, (rows, 3 nvec), rows in the order of
    ``_residuals(...).ravel()``: the residual is linear in δu, so this is exact.

    A unit's own arm enters as ``A_1nᵀ L_b (−A_1n δu_n)``; a vector of a parent's unit
    through the joint point's acceleration ``A_p L_p A_1m δu_m`` (±, weighted over the
    parent's units), which every body below that joint carries.
    """
    nb, nvec = len(chain.bodies), chain.n_vectors
    att0 = _attitudes(chain, angles)
    samples = chain.gyro_rot.shape[0]
    point: list[FloatArray] = []  # per body (K, nvec, 3, 3): ∂ a_J / ∂ δu in n
    blocks = []
    for b in range(nb):
        p = chain.parent[b]
        att = att0[b] @ chain.gyro_rot[:, b]
        d_acc = np.zeros((samples, nvec, 3, 3)) if p < 0 else point[p].copy()
        if p >= 0:
            att_p = att0[p] @ chain.gyro_rot[:, p]
            lever_n = np.einsum("kij,kjl->kil", att_p, chain.lev[p])
            for w, v, a in chain.rho_vec[b]:
                d_acc[:, v] += w * lever_n @ a
        point.append(d_acc)
        n_units = len(chain.arm_vec[b])
        jac = np.einsum("kji,kvjl->kvil", att, d_acc)  # body frame
        per_unit = np.zeros((samples, n_units, 3, nvec, 3))
        for i, v in enumerate(chain.arm_vec[b]):
            align = chain.unit_align[b][i]
            unit = np.einsum("ji,kvjl->kvil", align, jac)
            unit[:, v] -= np.einsum("ji,kjl,lm->kim", align, chain.lev[b], align)
            per_unit[:, i] = np.moveaxis(unit, 1, 2)
        per_unit /= chain.row_sigma[b][:, :, :, None, None]
        blocks.append(per_unit)
    out: FloatArray = np.concatenate(blocks, axis=1).reshape(-1, 3 * nvec)
    return out


def _attitudes(chain: _Chain, angles: FloatArray) -> FloatArray:
    nb = len(chain.bodies)
    att0 = np.empty((nb, 3, 3))
    for b in range(nb):
        p = chain.parent[b]
        att0[b] = _body_attitude(chain, b, np.eye(3) if p < 0 else att0[p], float(angles[b]))
    return att0


def _grid_minima(costs: FloatArray, grid: FloatArray) -> list[float]:
    """The grid's local minima (circular), best first."""
    left, right = np.roll(costs, 1), np.roll(costs, -1)
    idx = np.nonzero((costs <= left) & (costs <= right))[0]
    return [float(grid[i]) for i in idx[np.argsort(costs[idx])]]


def _greedy(
    chain: _Chain, free: list[bool], held: FloatArray
) -> tuple[FloatArray, list[list[float]]]:
    """Each free joint's angle on the grid, down the tree, given its ancestors' (and the
    best two local minima per joint as alternative starts)."""
    from scipy.optimize import minimize_scalar  # only a moving start needs scipy

    nb = len(chain.bodies)
    grid = np.arange(-math.pi, math.pi, GRID_STEP_RAD)
    angles = held.copy()
    alternatives: list[list[float]] = [[] for _ in range(nb)]
    att0 = np.empty((nb, 3, 3))
    atts: list[FloatArray] = []
    point: list[FloatArray] = []
    for b in range(nb):
        p = chain.parent[b]
        parent_att = np.eye(3) if p < 0 else att0[p]
        acc = (
            np.zeros_like(chain.joint_acc[b])
            if p < 0
            else point[p] + np.einsum("kij,kj->ki", atts[p], chain.joint_acc[b])
        )
        if free[b]:

            def cost(
                q: float, b: int = b, parent_att: FloatArray = parent_att, acc: FloatArray = acc
            ) -> float:
                a0 = _body_attitude(chain, b, parent_att, q)
                res, _ = _body_residual(chain, b, a0, acc)
                return float(np.sum(res**2))

            costs = np.asarray([cost(float(q)) for q in grid])
            minima = _grid_minima(costs, grid)[:2]
            refined = []
            for q0 in minima:
                opt = minimize_scalar(
                    cost,
                    bounds=(q0 - GRID_STEP_RAD, q0 + GRID_STEP_RAD),
                    method="bounded",
                    options={"xatol": 1e-6},
                )
                refined.append(float(opt.x))
            angles[b] = refined[0]
            alternatives[b] = refined
        att0[b] = _body_attitude(chain, b, parent_att, float(angles[b]))
        _, att = _body_residual(chain, b, att0[b], acc)
        atts.append(att)
        point.append(acc)
    return angles, alternatives


def _wrap(angle: FloatArray) -> FloatArray:
    out: FloatArray = (angle + math.pi) % (2.0 * math.pi) - math.pi
    return out


def _solve(
    chain: _Chain, free: list[bool], held: FloatArray, sigma_u: float
) -> tuple[FloatArray, FloatArray, FloatArray, _Chain, int]:
    """Multi-start least squares over the free angles and the vectors' errors δu (prior
    σ_u per component, nuisance parameters: at a fast swing u's error shows as much as
    the pose); the residual's σ is scaled to what the best fit leaves. Returns the
    angles, the covariance of the free angles (from the Jacobian, all δu marginalised,
    widened for the residual's correlation in time), the correlation factor, the chain
    with its scaled σ and the number of starts."""
    from scipy.optimize import least_squares  # only a moving start needs scipy

    greedy, alternatives = _greedy(chain, free, held)
    free_idx = [b for b in range(len(free)) if free[b]]
    nq, nvec = len(free_idx), chain.n_vectors
    options = [alternatives[b] if alternatives[b] else [greedy[b]] for b in free_idx]
    starts = [np.asarray(c) for c in product(*options)][:MAX_STARTS]

    nu = chain.bias_sigma.shape[0]
    n_par = nq + 3 * nvec + 3 * nu

    def split(x: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        angles = held.copy()
        angles[free_idx] = x[:nq]
        return angles, x[nq : nq + 3 * nvec].reshape(nvec, 3), x[nq + 3 * nvec :]

    def accel_rows(chain: _Chain, x: FloatArray) -> FloatArray:
        """Weighted accelerometer residuals (K, Σ units, 3), the biases added."""
        angles, du, bias = split(x)
        sigma = np.concatenate(chain.row_sigma, axis=1)
        return _residuals(chain, angles, du=du) + bias.reshape(nu, 3) / sigma

    def fun(x: FloatArray, chain: _Chain) -> FloatArray:
        _, du, bias = split(x)
        return np.concatenate(
            (
                accel_rows(chain, x).ravel(),
                du.ravel() / sigma_u,
                bias / chain.bias_sigma.ravel(),
            )
        )

    def jac(x: FloatArray, chain: _Chain) -> FloatArray:
        # the angles' columns by central differences; δu's and the biases' exact (the
        # residual is linear in them)
        angles, du, _ = split(x)
        sigma = np.concatenate(chain.row_sigma, axis=1)
        samples = sigma.shape[0]
        rows = sigma.size
        out = np.zeros((rows + 3 * nvec + 3 * nu, n_par))
        for i, b in enumerate(free_idx):
            plus, minus = angles.copy(), angles.copy()
            plus[b] += 1e-6
            minus[b] -= 1e-6
            out[:rows, i] = (
                _residuals(chain, plus, du=du) - _residuals(chain, minus, du=du)
            ).ravel() / 2e-6
        out[:rows, nq : nq + 3 * nvec] = _du_jacobian(chain, angles)
        bias_block = np.zeros((samples, 3 * nu, 3 * nu))
        diag = np.arange(3 * nu)
        bias_block[:, diag, diag] = 1.0 / sigma.reshape(samples, 3 * nu)
        out[:rows, nq + 3 * nvec :] = bias_block.reshape(rows, 3 * nu)
        out[rows : rows + 3 * nvec, nq : nq + 3 * nvec] = np.eye(3 * nvec) / sigma_u
        out[rows + 3 * nvec :, nq + 3 * nvec :] = np.diag(1.0 / chain.bias_sigma.ravel())
        return out

    # the starts compete on the angles alone (cheap); the best is refined with the
    # nuisance parameters
    def fun_angles(q: FloatArray) -> FloatArray:
        angles = held.copy()
        angles[free_idx] = q
        return _residuals(chain, angles).ravel()

    first = None
    for x0 in starts:
        sol = least_squares(fun_angles, x0, method="lm")
        if first is None or sol.cost < first.cost:
            first = sol
    assert first is not None
    best = least_squares(
        fun,
        np.concatenate((first.x, np.zeros(3 * nvec + 3 * nu))),
        jac=jac,
        args=(chain,),
        method="lm",
    )
    # the residual's σ: scaled to what the best fit leaves (never below the noise)
    for _ in range(2):
        scale = max(1.0, float(np.sqrt(np.mean(accel_rows(chain, best.x) ** 2))))
        chain = replace(chain, row_sigma=[r * scale for r in chain.row_sigma])
        best = least_squares(fun, best.x, jac=jac, args=(chain,), method="lm")
    angles = held.copy()
    angles[free_idx] = _wrap(best.x[:nq])
    factor = _correlation_factor(accel_rows(chain, best.x))
    jac_final = np.asarray(best.jac)
    # an unobservable direction (a rotation about the vertical, say) gets a huge σ, not
    # the zero of a pseudo-inverse
    eig, vec = np.linalg.eigh(jac_final.T @ jac_final)
    eig = np.maximum(eig, max(float(eig.max()), 1e-300) * 1e-12)
    cov = factor * (vec / eig) @ vec.T
    return angles, cov[:nq, :nq], np.asarray(factor), chain, len(starts)


def _correlation_factor(residual: FloatArray) -> float:
    """(1 + ρ)/(1 − ρ) from the lag-1 autocorrelation ρ of the residual in time (mean over
    channels, ρ ≥ 0): how much fewer independent samples the window holds."""
    r = residual.reshape(residual.shape[0], -1)
    r = r - r.mean(axis=0)
    if r.shape[0] < 3:
        return float(r.shape[0])
    num = float(np.sum(r[1:] * r[:-1]))
    den = float(np.sum(r * r))
    rho = min(max(num / den, 0.0), 0.95) if den > 0 else 0.0
    return min((1.0 + rho) / (1.0 - rho), float(r.shape[0]))


def search_initial_pose(
    mechanism: Mechanism,
    inputs: dict[str, UnitInput],
    gyro_units: list[str],
    rate_hz: float,
    settings: FilterSettings,
) -> InitialPose:
    """The pose at the first sample from the accelerometers of the first samples.

    Parameters
    ----------
    mechanism
        Bodies (in tree order), joints (axes in the reference frame at the zero pose,
        vectors u in unit frames, m), gravity in the reference frame, m/s².
    inputs
        Unit -> calibrated data (accel (K, 3) m/s², gyro (K, 3) rad/s, alignment A_1n).
    gyro_units
        Per body, the unit whose gyroscope gives its rate.
    rate_hz
        Sample rate, Hz.
    settings
        ``pose_search_s`` (the window searched, s) and ``sigma_tilt_no_window_rad`` (the
        prior of what the search cannot pin, rad).

    Returns
    -------
    The attitudes at the first sample, their covariance and how each joint was obtained.
    """
    # the zero pose: each body's initial_orientation, or aligned with n (SPEC §5)
    nominal = np.asarray(
        [
            np.eye(3)
            if body.initial_orientation is None
            else quat_to_matrix(np.asarray(body.initial_orientation))
            for body in mechanism.bodies.values()
        ]
    )
    total = inputs[gyro_units[0]].accel_m_s2.shape[0]
    samples = min(total, max(MIN_SEARCH_SAMPLES, round(settings.pose_search_s * rate_hz)))
    chain = _chain(
        mechanism,
        inputs,
        gyro_units,
        nominal,
        rate_hz,
        samples,
        settings.sigma_accel_bias_initial_m_s2,
    )
    nb = len(chain.bodies)
    prior = settings.sigma_tilt_no_window_rad
    free = [t == "revolute" for t in chain.joint_type]
    how = {
        chain.joint[b]: (
            "searched"
            if free[b]
            else "fixed"
            if chain.joint_type[b] == "fixed"
            else f"{chain.joint_type[b]}: mechanism frames (not searched)"
        )
        for b in range(nb)
    }
    held = np.zeros(nb)
    zero_rms = float(np.sqrt(np.mean(_residuals(chain, held, weighted=False) ** 2)))
    angles, sigma_q, starts, factor = held, np.zeros((0, 0)), 0, 1.0
    chain_scaled = chain
    free_idx: list[int] = []
    for _ in range(nb + 1):
        free_idx = [b for b in range(nb) if free[b]]
        if not free_idx:
            angles, sigma_q = held.copy(), np.zeros((0, 0))
            break
        angles, sigma_q, cf, chain_scaled, starts = _solve(
            chain, free, held, settings.sigma_vector_initial_m
        )
        factor = float(cf)
        loose = [
            b
            for i, b in enumerate(free_idx)
            if not (np.isfinite(sigma_q[i, i]) and sigma_q[i, i] <= MAX_SEARCHED_SIGMA_RAD**2)
        ]
        if not loose:
            break
        for b in loose:
            free[b] = False
            how[chain.joint[b]] = (
                "held: not pinned by the first samples (σ wider than "
                f"{math.degrees(MAX_SEARCHED_SIGMA_RAD):g}°); the mechanism's zero pose "
                f"±{math.degrees(prior):g}°"
            )
    # the zero pose (the mechanism's frames with their no-window prior, the start without a
    # search) is kept when it is consistent with the found pose: the χ² of the found angles
    # against zero, with the search's covariance plus the prior's, within its bound. A log
    # that starts at its zero pose (aligned frames) and only begins to move then starts
    # exactly as without the search; a start tens of degrees away does not.
    q_free = angles[free_idx]
    spread = sigma_q + prior**2 * np.eye(len(free_idx))
    delta_chi2 = float(q_free @ np.linalg.solve(spread, q_free)) if free_idx else 0.0
    bound = float(chi2.ppf(ZERO_POSE_CONFIDENCE, max(1, len(free_idx))))
    moved = bool(free_idx) and delta_chi2 > bound
    att0 = _attitudes(chain, angles)
    cov_q = np.zeros((nb, nb))
    for i, b in enumerate(free_idx):
        for j, c in enumerate(free_idx):
            cov_q[b, c] = sigma_q[i, j]
    for b in range(nb):
        if chain.joint_type[b] == "revolute" and not free[b]:
            cov_q[b, b] = prior**2
    # δθ_d = Σ_j A_dᵀ n_j δq_j over the joints j up to body d (n_j in n at the found pose)
    axis_n = np.zeros((nb, 3))
    for b in range(nb):
        p = chain.parent[b]
        parent_att = np.eye(3) if p < 0 else att0[p]
        axis_n[b] = parent_att @ chain.axis_parent[b]
    jq = np.zeros((3 * nb, nb))
    perp_cov = np.zeros((3 * nb, 3 * nb))
    for d in range(nb):
        chain_joints = []
        c = d
        while c >= 0:
            chain_joints.append(c)
            c = chain.parent[c]
        basis = []
        for j in chain_joints:
            if chain.joint_type[j] == "revolute":
                jq[3 * d : 3 * d + 3, j] = att0[d].T @ axis_n[j]
                basis.append(att0[d].T @ axis_n[j])
        # the directions the chain's angles do not move keep the no-window prior
        proj = np.eye(3)
        if basis:
            q_mat, _ = np.linalg.qr(np.asarray(basis).T)
            rank = int(np.linalg.matrix_rank(np.asarray(basis)))
            q_mat = q_mat[:, :rank]
            proj = np.eye(3) - q_mat @ q_mat.T
        perp_cov[3 * d : 3 * d + 3, 3 * d : 3 * d + 3] = prior**2 * proj
    theta_cov = jq @ cov_q @ jq.T + perp_cov
    rms = float(np.sqrt(np.mean(_residuals(chain, angles, weighted=False) ** 2)))
    normalised = float(np.sqrt(np.mean(_residuals(chain_scaled, angles) ** 2)))
    revolute = [b for b in range(nb) if chain.joint_type[b] == "revolute"]
    return InitialPose(
        attitudes=att0,
        theta_covariance=0.5 * (theta_cov + theta_cov.T),
        angles_rad={chain.joint[b]: float(angles[b]) for b in revolute},
        sigma_rad={chain.joint[b]: math.sqrt(max(cov_q[b, b], 0.0)) for b in revolute},
        how=how,
        residual_rms_m_s2=rms,
        residual_normalised_rms=normalised,
        residual_at_zero_rms_m_s2=zero_rms,
        samples=samples,
        starts=starts,
        correlation_factor=factor,
        delta_chi2=float(delta_chi2),
        delta_chi2_bound=bound,
        moved=moved,
    )
