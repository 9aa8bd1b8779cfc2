"""The filter's model: state layout, process and observation models and the initial state.

:func:`build_model` precomputes everything the loop needs (:class:`FilterModel`) from the
mechanism, the unit inputs and the settings.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
import numpy.typing as npt

from imucal.errors import EstimationError
from imucal.estimation.observations import (
    GROUND,
    JointDescription,
    ObservationModel,
    build_observations,
)
from imucal.estimation.process import (
    NoiseIndex,
    ProcessModel,
    build_process,
    noise_index,
)
from imucal.estimation.settings import FilterSettings, SensorNoiseParams, UnitInput
from imucal.estimation.start import (
    GYRO_BIAS_GATE_SIGMA,
    MAX_REST_ACCEL_STD_M_S2,
    MAX_REST_GYRO_STD_RAD_S,
    InitialWindow,
    _initial_velocities,
    _place,
    _rest_attitude,
    _start_section,
    detect_initial_window,
)
from imucal.estimation.start_pose import (
    needs_pose_search,
    pose_start_entries,
    search_initial_pose,
)
from imucal.estimation.state import (
    NominalState,
    StateLayout,
    build_layout,
    perpendicular_basis,
)
from imucal.estimation.vector_location import locate_vectors

# re-exported: it lived here before vector_priors.py, as did guess_held_joints and
# vector_prior_sigmas (both used below)
from imucal.estimation.vector_priors import (
    MIN_IDENTIFIED_VECTOR_SIGMA_M as MIN_IDENTIFIED_VECTOR_SIGMA_M,
)
from imucal.estimation.vector_priors import (
    _guess_held_notes,
    _held_vector_notes,
    _location_entry,
    _unlocated_notes,
    _vector_range,
    _vector_specs,
    _vector_start,
    guess_held_joints,
    vector_prior_sigmas,
)
from imucal.kinematics.mechanism import Body, Mechanism
from imucal.kinematics.rotations import (
    quat_to_matrix,
    rotvec_to_matrix,
)

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]


#: Half-width (samples) of the centred window, without its centre sample, whose mean rate
#: enters the velocity rows' u-Jacobian (see :func:`jacobian_rates`).
JACOBIAN_RATE_HALF_WINDOW = 5


def jacobian_rates(gyro: FloatArray, half_window: int = JACOBIAN_RATE_HALF_WINDOW) -> FloatArray:
    """Rates for the velocity rows' u-Jacobian: centred mean without the centre sample.

    The residual of a velocity row uses the measured rate at its own sample; a Jacobian
    built from the same sample correlates with the residual's noise and biases u, and
    any noisy rate there invents information about u at rest (where the true Jacobian
    is zero). The mean of the 2·w neighbours (w = ``half_window``, fewer at the ends)
    has independent noise, √(2w) times smaller, and no lag.

    Parameters
    ----------
    gyro
        Shape (K, nb, 3), rad/s.
    half_window
        w, samples.

    Returns
    -------
    Shape (K, nb, 3).
    """
    k = gyro.shape[0]
    csum = np.concatenate((np.zeros((1, *gyro.shape[1:])), np.cumsum(gyro, axis=0)))
    idx = np.arange(k)
    lo = np.clip(idx - half_window, 0, k)
    hi = np.clip(idx + half_window + 1, 0, k)
    count = (hi - lo - 1).astype(np.float64)
    total = csum[hi] - csum[lo] - gyro
    safe = np.maximum(count, 1.0)[:, None, None]
    out: FloatArray = np.where(count[:, None, None] > 0, total / safe, gyro)
    return out


@dataclass(frozen=True)
class FilterModel:
    """Everything :func:`run_filter` precomputes before the loop.

    Attributes
    ----------
    layout, process, noise, observations
        State layout, process model, process-noise indices, observation structure.
    initial_state
        Nominal state at the first sample.
    initial_covariance
        Shape (n, n).
    accel_body
        Shape (K, nu, 3): A_1n ã_n per step.
    gyro
        Shape (K, nb, 3): each body's rate-gyro samples, own frame.
    dt_s
        Shape (K−1,), steps, s.
    joints
        Joint descriptions.
    initial_rel
        Joint name -> initial A_pᵀ A_c (zero of the joint angle).
    notes
        Notes gathered while building (held components, initialisation).
    vector_prior_sigma_m
        Prior 1σ of the held components of u, m (``sigma_vector_initial_m``).
    start
        The ``start`` section of ``summary.yaml``.
    vector_range_m
        The plausible-range bound of every estimated u, m: ``vector_range_sigmas`` times
        the largest initial σ of the estimated vectors (0: unbounded, KF2).
    held_vector_sigmas_m
        Shape (nv,), 1σ per component of each vector the filter holds entirely, m:
        identify's for a u held at the sketch's guess, else ``vector_prior_sigma_m``;
        ``None``: ``vector_prior_sigma_m`` for all.
    """

    layout: StateLayout
    process: ProcessModel
    noise: NoiseIndex
    observations: ObservationModel
    initial_state: NominalState
    initial_covariance: FloatArray
    accel_body: FloatArray
    gyro: FloatArray
    dt_s: FloatArray
    joints: tuple[JointDescription, ...]
    joint_names: tuple[str, ...]
    initial_rel: dict[str, FloatArray]
    vector_prior_sigma_m: float
    notes: tuple[str, ...]
    start: dict[str, Any] = field(default_factory=dict)
    vector_range_m: float = 0.0
    held_vector_sigmas_m: FloatArray | None = None


def _noise_arrays(params: list[SensorNoiseParams]) -> dict[str, FloatArray]:
    def stack(name: str) -> FloatArray:
        return np.asarray([np.asarray(getattr(p, name), dtype=np.float64) for p in params])

    return {
        "white_var": stack("white_noise_density") ** 2,
        "beta": stack("gm_beta"),
        "gm_var": stack("gm_sigma") ** 2,
        "rw_var": stack("random_walk") ** 2,
    }


def _check_inputs(
    mechanism: Mechanism, inputs: dict[str, UnitInput], t_ns: IntArray, settings: FilterSettings
) -> FloatArray:
    t = np.asarray(t_ns)
    if t.ndim != 1 or t.size < 2:
        raise EstimationError("the time base needs at least two samples")
    dt = np.diff(t).astype(np.float64) * 1e-9
    if np.any(dt <= 0):
        k = int(np.nonzero(dt <= 0)[0][0])
        raise EstimationError(f"timestamps do not increase at sample {k + 1} (t = {t[k + 1]} ns)")
    for unit in mechanism.units():
        if unit not in inputs:
            raise EstimationError(f"no input data for unit {unit}")
        data = inputs[unit]
        if np.shape(data.accel_m_s2) != (t.size, 3):
            raise EstimationError(
                f"unit {unit}: accelerometer data has shape {np.shape(data.accel_m_s2)}, "
                f"expected ({t.size}, 3)"
            )
        if data.gyro_rad_s is not None and np.shape(data.gyro_rad_s) != (t.size, 3):
            raise EstimationError(
                f"unit {unit}: gyroscope data has shape {np.shape(data.gyro_rad_s)}, "
                f"expected ({t.size}, 3)"
            )
        if not np.all(np.isfinite(data.accel_m_s2)) or (
            data.gyro_rad_s is not None and not np.all(np.isfinite(data.gyro_rad_s))
        ):
            raise EstimationError(f"unit {unit}: non-finite samples in the input")
        for sensor, noise in (("accelerometer", data.accel_noise), ("gyroscope", data.gyro_noise)):
            if noise is None:
                continue
            density = np.asarray(noise.white_noise_density, dtype=np.float64)
            if not np.all(np.isfinite(density) & (density > 0)):
                # zero process noise: the filter would take this channel as exact and
                # its covariance would be singular from the first step
                raise EstimationError(
                    f"unit {unit}: {sensor} white_noise_density must be positive on every "
                    f"axis (got {density.tolist()}); check the unit's noise file"
                )
    rest = settings.initial_rest_s
    if not math.isfinite(rest) or rest < 0:
        raise EstimationError(
            f"initial_rest_s (--initial-rest) must be a finite number of seconds ≥ 0 "
            f"(0: detect the window), got {rest!r}"
        )
    duration = float(t[-1] - t[0]) * 1e-9
    if rest > duration:
        raise EstimationError(
            f"initial_rest_s (--initial-rest) = {rest:g} s is longer than the log "
            f"({duration:.3f} s)"
        )
    return dt


@dataclass(frozen=True)
class _Geometry:
    """What places units from attitudes and u (:func:`start._place`), shared by the steps."""

    mechanism: Mechanism
    layout: StateLayout
    alignment: FloatArray
    offsets: FloatArray
    vec_of: dict[tuple[str, str], int]

    def place(self, att: FloatArray, u: FloatArray) -> FloatArray:
        """Unit positions (nu, 3), m, for attitudes (nb, 3, 3) and vectors (nv, 3)."""
        return _place(
            self.mechanism, self.layout, att, u, self.alignment, self.offsets, self.vec_of
        )


def build_model(
    mechanism: Mechanism,
    inputs: dict[str, UnitInput],
    t_ns: IntArray,
    settings: FilterSettings,
) -> FilterModel:
    """Lay out the state, precompute the models and initialise from the initial window.

    Parameters
    ----------
    mechanism
        The mechanism (bodies, units, joints, gravity).
    inputs
        Unit -> calibrated data on the common time base ``t_ns``.
    t_ns
        Shape (K,), int64 ns.
    settings
        Filter options.
    """
    dt = _check_inputs(mechanism, inputs, t_ns, settings)
    rate_hz = 1.0 / float(np.median(dt))
    gravity = np.asarray(mechanism.gravity_m_s2, dtype=np.float64)
    window = _initial_window(mechanism, inputs, t_ns, settings, gravity, rate_hz)
    notes: list[str] = []
    if window.still_samples > window.samples:
        notes.append(
            f"the first {window.still_samples} samples are as still as a rest but turn at "
            f"up to {window.gate_rate_rad_s:.3f} rad/s, beyond what a gyro bias explains "
            f"({GYRO_BIAS_GATE_SIGMA:g} sigma of the bias prior, "
            f"{settings.sigma_gyro_bias_initial_rad_s:.4f} rad/s, plus the bound): taken as "
            f"motion, the window holds {window.samples}; if the units were at rest, their "
            "gyro biases exceed the prior: give a noise file or "
            "filter.sigma_gyro_bias_initial_rad_s"
        )
    bodies = list(mechanism.bodies.values())
    gyro_units = _rate_gyros(bodies, inputs, notes)
    # a moving start: the pose is searched, not taken from a (too short) window
    pose = (
        search_initial_pose(mechanism, inputs, gyro_units, rate_hz, settings)
        if needs_pose_search(window, settings)
        else None
    )
    moved = pose is not None and pose.moved
    att0, rest_cov, bias0 = _initial_attitudes(
        bodies,
        inputs,
        gravity,
        replace(window, samples=0) if moved else window,
        rate_hz,
        settings,
        notes,
    )
    specs = _vector_specs(mechanism, inputs, att0)
    guess_held = guess_held_joints(mechanism, settings)
    rate_unit_of = {u: gyro_units[b] for b, body in enumerate(bodies) for u in body.units}
    location = locate_vectors(specs, inputs, rate_unit_of, 1.0 / rate_hz, settings)
    unlocated = location.held - guess_held
    layout = build_layout(
        [(body.name, list(body.units)) for body in bodies],
        gyro_units,
        specs,
        estimate_vectors=settings.estimate_vectors,
        held_joints=guess_held | unlocated,
    )
    geometry = _geometry(mechanism, layout, inputs)
    alignment, offsets, vec_of = geometry.alignment, geometry.offsets, geometry.vec_of
    gyro_align = np.asarray([inputs[g].alignment for g in gyro_units], dtype=np.float64)
    gyro_params = _gyro_noise(inputs, gyro_units)
    process = build_process(
        layout,
        gravity,
        alignment,
        gyro_align,
        _noise_arrays([inputs[u].accel_noise for u in layout.units]),
        _noise_arrays(gyro_params),
    )
    vector_sigmas, vector_sources = vector_prior_sigmas(mechanism, layout, settings)
    for i, spec in enumerate(layout.vectors):
        if spec.joint in unlocated:
            vector_sources[i] += ", held: the motion does not locate it"
    joints, initial_rel = _joint_descriptions(mechanism, layout, att0, vec_of, notes)
    gyro_white = _noise_arrays(gyro_params)["white_var"]
    observations = build_observations(
        layout,
        joints,
        offsets,
        np.asarray([alignment[spec.unit_index] for spec in layout.vectors]),
        gyro_align,
        gyro_white,
        rate_hz,
        sigma_joint_m=settings.sigma_joint_position_m,
        sigma_placement_m=settings.sigma_placement_m,
        sigma_orientation_rad=settings.sigma_orientation_rad,
        sigma_velocity_floor_m_s=settings.sigma_velocity_floor_m_s,
    )
    gyro = np.stack(
        [np.asarray(inputs[g].gyro_rad_s, dtype=np.float64) for g in gyro_units], axis=1
    )
    state, p0 = _initial_state(
        geometry,
        gyro,
        gyro_align,
        gyro_white,
        window,
        rate_hz,
        settings,
        pose.attitudes if pose is not None and moved else att0,
        bias0,
        rest_cov,
        vector_sigmas,
        theta_cov=pose.theta_covariance if pose is not None and moved else None,
    )
    v0 = state.v
    vector_range = _vector_range(layout, vector_sigmas, settings)
    start = _start_section(window, bodies, layout, p0, v0, settings)
    start.update(_vector_start(layout, vector_sigmas, vector_sources, vector_range))
    if settings.estimate_vectors:
        start["vector_location"] = _location_entry(location, unlocated, settings)
    if pose is not None:
        start.update(pose_start_entries(pose))
    notes += _held_vector_notes(mechanism, settings)
    notes += _guess_held_notes(mechanism, settings)
    notes += _unlocated_notes(location, unlocated, settings)
    accel_body = np.stack(
        [inputs[u].accel_m_s2 @ inputs[u].alignment.T for u in layout.units], axis=1
    ).astype(np.float64)
    return FilterModel(
        layout=layout,
        process=process,
        noise=noise_index(layout),
        observations=observations,
        initial_state=state,
        initial_covariance=p0,
        accel_body=accel_body,
        gyro=gyro,
        dt_s=dt,
        joints=tuple(joints),
        joint_names=tuple(mechanism.joints),
        initial_rel=initial_rel,
        vector_prior_sigma_m=settings.sigma_vector_initial_m,
        notes=tuple(notes),
        start=start,
        vector_range_m=vector_range,
        held_vector_sigmas_m=vector_sigmas,
    )


def _geometry(mechanism: Mechanism, layout: StateLayout, inputs: dict[str, UnitInput]) -> _Geometry:
    """Alignments A_1n (nu, 3, 3), offsets ū_1n (nu, 3) m and the vector index per (joint, unit)."""
    vec_of = {(spec.joint, spec.unit): i for i, spec in enumerate(layout.vectors)}
    alignment = np.asarray([inputs[u].alignment for u in layout.units], dtype=np.float64)
    offsets = np.zeros((len(layout.units), 3))
    for body in mechanism.bodies.values():
        for u in body.units:
            offsets[layout.units.index(u)] = np.asarray(body.offsets_m.get(u, np.zeros(3)))
    return _Geometry(mechanism, layout, alignment, offsets, vec_of)


def _initial_state(
    geometry: _Geometry,
    gyro: FloatArray,
    gyro_align: FloatArray,
    gyro_white: FloatArray,
    window: InitialWindow,
    rate_hz: float,
    settings: FilterSettings,
    att0: FloatArray,
    bias0: dict[str, FloatArray],
    rest_cov: list[FloatArray],
    vector_sigmas: FloatArray,
    theta_cov: FloatArray | None = None,
) -> tuple[NominalState, FloatArray]:
    """The nominal state at the first sample and its covariance P0 (n, n).

    ``gyro`` (K, nb, 3) rad/s, each body's rate gyro; ``gyro_white`` (nb, 3) its white
    noise density², (rad/s)²/Hz; attitudes, accel biases and their covariance from
    :func:`_initial_attitudes`; ``vector_sigmas`` (nv,) the initial 1σ of each u, m.
    """
    mechanism, layout = geometry.mechanism, geometry.layout
    alignment, offsets, vec_of = geometry.alignment, geometry.offsets, geometry.vec_of
    u_arr = np.asarray(
        [np.asarray(mechanism.joints[s.joint].vectors_m[s.unit]) for s in layout.vectors],
        dtype=np.float64,
    ).reshape(-1, 3)
    bg0, bg_var = _gyro_biases(gyro, gyro_white, window, rate_hz, settings)
    # velocities from the joint constraints at the first sample: each body turns at its
    # measured rate (bias removed) about its parent joint point
    omega_b = np.einsum("bjk,bk->bj", gyro_align, gyro[0] - bg0)

    def velocities(att: FloatArray, u: FloatArray) -> tuple[FloatArray, FloatArray]:
        omega_n = np.einsum("bij,bj->bi", att, omega_b)
        return _initial_velocities(mechanism, layout, att, u, alignment, offsets, vec_of, omega_n)

    v0, lever = velocities(att0, u_arr)
    state = NominalState(
        r=geometry.place(att0, u_arr),
        v=v0,
        ba=np.asarray([bias0[u] for u in layout.units]),
        att=att0.copy(),
        bg=bg0,
        u=u_arr,
    )
    p0 = _initial_covariance(
        geometry, state, rest_cov, velocities, vector_sigmas, settings, theta_cov
    )
    rate_sigma = np.sqrt(np.max(bg_var, axis=1) + np.max(gyro_white, axis=1) * rate_hz)
    # velocity σ besides the part from attitude and u (mapped above, so velocities start
    # correlated with them): the rest value plus the rate uncertainty (bias and noise)
    # over the lever arms up the chain, bounded by the largest rate σ
    v_sigma = np.hypot(settings.sigma_velocity_initial_m_s, float(np.max(rate_sigma)) * lever)
    p0[layout.v.ravel(), layout.v.ravel()] += np.repeat(v_sigma**2, 3)
    p0[layout.bg.ravel(), layout.bg.ravel()] += np.asarray(bg_var).ravel()
    p0 = 0.5 * (p0 + p0.T)
    return state, p0


def _initial_window(
    mechanism: Mechanism,
    inputs: dict[str, UnitInput],
    t_ns: IntArray,
    settings: FilterSettings,
    gravity: FloatArray,
    rate_hz: float,
) -> InitialWindow:
    """The window detected from the data, or the given ``initial_rest_s`` (checked at rest)."""
    t = np.asarray(t_ns, dtype=np.int64)
    units_in_order = [inputs[u] for u in mechanism.units()]
    window = detect_initial_window(
        units_in_order,
        float(np.linalg.norm(gravity)),
        rate_hz,
        gyro_bias_sigma_rad_s=settings.sigma_gyro_bias_initial_rad_s,
    )
    if settings.initial_rest_s <= 0:
        return window
    n_given = int(np.count_nonzero(t - t[0] < settings.initial_rest_s * 1e9))
    window = replace(
        window,
        samples=n_given,
        duration_s=n_given / rate_hz,
        how="given",
        still_samples=n_given,
        gate_rate_rad_s=0.0,
    )
    for unit in mechanism.units():
        data = inputs[unit]
        a_std = np.std(data.accel_m_s2[:n_given], axis=0)
        if np.any(a_std > MAX_REST_ACCEL_STD_M_S2) or (
            data.gyro_rad_s is not None
            and np.any(np.std(data.gyro_rad_s[:n_given], axis=0) > MAX_REST_GYRO_STD_RAD_S)
        ):
            raise EstimationError(
                f"unit {unit} moves during the initial rest (the first "
                f"{settings.initial_rest_s} s, --initial-rest): the filter would take "
                "its attitude and biases from a moving window; leave initial_rest_s "
                "at 0 to detect the quasi-static window from the data"
            )
    return window


def _rate_gyros(bodies: list[Body], inputs: dict[str, UnitInput], notes: list[str]) -> list[str]:
    """Per body, the unit whose gyroscope gives its rate (the first with one)."""
    gyro_units: list[str] = []
    for body in bodies:
        with_gyro = [u for u in body.units if inputs[u].gyro_rad_s is not None]
        if not with_gyro:
            raise EstimationError(f"body {body.name} has no unit with a gyroscope")
        gyro_units.append(with_gyro[0])
        if len(with_gyro) > 1:
            notes.append(
                f"body {body.name}: the rate comes from {with_gyro[0]}; the gyroscopes of "
                f"{', '.join(with_gyro[1:])} are not used"
            )
    return gyro_units


def _gyro_noise(inputs: dict[str, UnitInput], gyro_units: list[str]) -> list[SensorNoiseParams]:
    """The gyroscope noise of each body's rate unit."""
    gyro_params: list[SensorNoiseParams] = []
    for g in gyro_units:
        params = inputs[g].gyro_noise
        if params is None:
            raise EstimationError(f"unit {g} has gyroscope data but no gyroscope noise")
        gyro_params.append(params)
    return gyro_params


def _initial_attitudes(
    bodies: list[Body],
    inputs: dict[str, UnitInput],
    gravity: FloatArray,
    window: InitialWindow,
    rate_hz: float,
    settings: FilterSettings,
    notes: list[str],
) -> tuple[FloatArray, list[FloatArray], dict[str, FloatArray]]:
    """Per body the attitude (nb, 3, 3), the covariance of [δθ, δb_a] and the accel biases."""
    atts: list[FloatArray] = []
    rest_cov: list[FloatArray] = []
    bias0: dict[str, FloatArray] = {}
    for body in bodies:
        nominal = (
            np.eye(3)
            if body.initial_orientation is None
            else quat_to_matrix(np.asarray(body.initial_orientation))
        )
        att, biases, cov = _rest_attitude(
            list(body.units),
            inputs,
            nominal,
            gravity,
            window,
            rate_hz,
            settings,
            body.name,
            notes,
        )
        atts.append(att)
        rest_cov.append(cov)
        for i, u in enumerate(body.units):
            bias0[u] = biases[i]
    return np.asarray(atts), rest_cov, bias0


def _joint_descriptions(
    mechanism: Mechanism,
    layout: StateLayout,
    att0: FloatArray,
    vec_of: dict[tuple[str, str], int],
    notes: list[str],
) -> tuple[list[JointDescription], dict[str, FloatArray]]:
    """The joints as the observation model sees them, and each one's initial A_pᵀ A_c."""
    body_idx = {name: i for i, name in enumerate(layout.bodies)}
    joints: list[JointDescription] = []
    initial_rel: dict[str, FloatArray] = {}
    ground_joints = 0
    for joint in mechanism.joints.values():
        parent = GROUND if joint.parent == "ground" else body_idx[joint.parent]
        child = body_idx[joint.child]
        a_p = np.eye(3) if parent == GROUND else att0[parent]
        a_c = att0[child]
        axis_ref = (
            np.asarray(joint.axis, dtype=np.float64) if joint.axis is not None else np.zeros(3)
        )
        axis_parent = a_p.T @ axis_ref
        perp = (
            perpendicular_basis(a_c.T @ axis_ref) if joint.type == "revolute" else np.zeros((3, 2))
        )
        parent_vecs = (
            ()
            if parent == GROUND
            else tuple(vec_of[(joint.name, u)] for u in mechanism.bodies[joint.parent].units)
        )
        child_vecs = tuple(vec_of[(joint.name, u)] for u in mechanism.bodies[joint.child].units)
        ground_joints += parent == GROUND
        joints.append(
            JointDescription(
                name=joint.name,
                type=joint.type,
                parent=parent,
                child=child,
                parent_vectors=parent_vecs,
                child_vectors=child_vecs,
                anchor_m=np.zeros(3),
                axis_parent=axis_parent,
                child_perp=perp,
                relative_rotation=a_p.T @ a_c,
            )
        )
        initial_rel[joint.name] = a_p.T @ a_c
    if ground_joints > 1:
        notes.append(
            "several joints attach to the ground: each one's anchor is the origin of the "
            "reference frame, so positions are relative to each subtree's own anchor"
        )
    return joints, initial_rel


def _gyro_biases(
    gyro: FloatArray,
    gyro_white: FloatArray,
    window: InitialWindow,
    rate_hz: float,
    settings: FilterSettings,
) -> tuple[FloatArray, FloatArray]:
    """Initial gyro biases (nb, 3), rad/s, and their variances (nb, 3), (rad/s)².

    The prior (turn-on bias) fused with the window's mean rate, whose variance is white
    noise plus any rate within the window's bound (uniform).
    """
    n_rest = window.samples
    prior_bg = settings.sigma_gyro_bias_initial_rad_s**2
    if n_rest > 0 and prior_bg > 0:
        w_var = (gyro_white * rate_hz + window.gyro_bound_rad_s**2 / 3.0) / n_rest
        bg_var = 1.0 / (1.0 / prior_bg + 1.0 / w_var)
        bg0 = bg_var * (gyro[:n_rest].mean(axis=0) / w_var)
    else:
        # no window, or a bias declared known (prior σ 0): the prior
        nb = gyro.shape[1]
        bg_var = np.full((nb, 3), prior_bg)
        bg0 = np.zeros((nb, 3))
    return bg0, bg_var


def _initial_covariance(
    geometry: _Geometry,
    state: NominalState,
    rest_cov: list[FloatArray],
    velocities: Callable[[FloatArray, FloatArray], tuple[FloatArray, FloatArray]],
    vector_sigmas: FloatArray,
    settings: FilterSettings,
    theta_cov: FloatArray | None = None,
) -> FloatArray:
    """P0 (n, n) of z = [δθ (3nb), δb_a (3nu), δξ] mapped through the placement.

    Positions and velocities follow from attitudes and u (numerical derivatives of
    :func:`start._place` and ``velocities``), so they start correlated with them; the
    velocity and gyro-bias terms of their own are added by the caller.
    """
    layout = geometry.layout
    att0, u_arr, r0, v0 = state.att, state.u, state.r, state.v
    n = layout.size
    nb, nu = len(layout.bodies), len(layout.units)
    xi_cols = np.unique(layout.u_index[layout.u_index < n])
    nz = 3 * nb + 3 * nu + xi_cols.size
    pz = np.zeros((nz, nz))
    unit_pos = {u: i for i, u in enumerate(layout.units)}
    for b, body in enumerate(geometry.mechanism.bodies.values()):
        cov = rest_cov[b]
        idx = np.concatenate(
            [3 * b + np.arange(3)] + [3 * nb + 3 * unit_pos[u] + np.arange(3) for u in body.units]
        )
        pz[np.ix_(idx, idx)] = cov
    if theta_cov is not None:
        # a searched pose: the attitudes' covariance is correlated along the chain
        pz[: 3 * nb, : 3 * nb] = theta_cov
    # each δξ column belongs to one vector: its initial σ (one, or identify's per vector)
    xi_vector = np.asarray([np.argwhere(layout.u_index == c)[0][0] for c in xi_cols])
    pz[3 * nb + 3 * nu :, 3 * nb + 3 * nu :] = np.diag(
        vector_sigmas[xi_vector] ** 2 if xi_cols.size else np.zeros(0)
    )
    tmap = np.zeros((n, nz))
    eps = 1e-6
    for b in range(nb):
        for i in range(3):
            d = np.zeros(3)
            d[i] = eps
            plus, minus = att0.copy(), att0.copy()
            plus[b] = att0[b] @ rotvec_to_matrix(d)
            minus[b] = att0[b] @ rotvec_to_matrix(-d)
            col = (geometry.place(plus, u_arr) - geometry.place(minus, u_arr)) / (2 * eps)
            tmap[layout.r.ravel(), 3 * b + i] = col.ravel()
            # the initial velocities turn with the attitudes (rates and arms)
            col = (velocities(plus, u_arr)[0] - velocities(minus, u_arr)[0]) / (2 * eps)
            tmap[layout.v.ravel(), 3 * b + i] = col.ravel()
            tmap[layout.theta[b, i], 3 * b + i] = 1.0
    tmap[layout.ba.ravel(), 3 * nb + np.arange(3 * nu)] = 1.0
    for j, col_index in enumerate(xi_cols):
        vec, slot = np.argwhere(layout.u_index == col_index)[0]
        du = np.zeros_like(u_arr)
        du[vec] = layout.u_basis[vec][:, slot] * 1e-3
        col = (geometry.place(att0, u_arr + du) - r0) / 1e-3
        tmap[layout.r.ravel(), 3 * nb + 3 * nu + j] = col.ravel()
        # ... and with u, the lever arms of the joint constraints
        col = (velocities(att0, u_arr + du)[0] - v0) / 1e-3
        tmap[layout.v.ravel(), 3 * nb + 3 * nu + j] = col.ravel()
        tmap[col_index, 3 * nb + 3 * nu + j] = 1.0
    p0: FloatArray = tmap @ pz @ tmap.T
    p0[layout.r.ravel(), layout.r.ravel()] += settings.sigma_position_initial_m**2
    return p0
