"""Settings, thresholds and result types of ``imucal identify`` (:mod:`imucal.identify.run`)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]

#: Warning thresholds: axis 1σ (deg), u 1σ (m), joint angle range (deg).
AXIS_SIGMA_WARN_DEG = 0.5
VECTOR_SIGMA_WARN_M = 0.005
MIN_RANGE_DEG = 5.0
#: Model check: warn when the accelerometer residual is above this fraction of the
#: residual with u = 0 and above this absolute level, m/s².
MAX_RESIDUAL_RATIO = 0.5
MIN_MODEL_ERROR_M_S2 = 0.1
#: A joint whose angle range is below this is not identified (the sketch is kept).
NO_MOTION_RANGE_DEG = 1.0
#: u with a 1σ above this are "not identifiable from this motion", m (twice the paper's
#: 25 mm initial error: the data then say less about u than a careful sketch would).
VECTOR_UNIDENTIFIABLE_M = 0.05
#: Floor of the filter's initial u deviation written to the mechanism, m.
SIGMA_VECTOR_FLOOR_M = 0.001
#: A body "turned only about gravity": second rate eigenvalue below this fraction of
#: the first, and the main rate direction within this angle of the vertical, deg.
YAW_ONLY_RATIO = 0.01
YAW_ONLY_DEG = 10.0
#: TRIAD needs the axis and gravity this far from parallel, deg.
TRIAD_MIN_ANGLE_DEG = 15.0
#: Default 1σ of a unit's frame as a rigid, orthogonal frame fixed to its body, deg
#: (mounting, sensor axes): no fit to one recording reveals it, so it is added in
#: quadrature to every axis 1σ. Measured on the real KUKA: two of a unit's joint axes
#: come out up to 0.9 deg from the robot's 90 deg, with white residuals and halves that
#: agree, and axes 1.6 deg from the trial's fitted frames (docs/identify.md).
UNIT_FRAME_SIGMA_DEG = 0.8
#: Default 1σ per component of a u the sketch gives (a rough, hand-measured guess), m:
#: the guess is the mean of u's prior with this σ. "Nobody knows them to better than a
#: few centimetres" (issue #14); where the motion locates u (σ of millimetres) the prior
#: moves it by (σ_data / σ_guess)² of the guess's error, where it does not u stays at
#: the guess with this σ. Without a guess the prior is N(0, joint.VECTOR_PRIOR_M²).
VECTOR_GUESS_SIGMA_M = 0.05
#: The sketch key that states it (top-level ``identify:`` mapping), m.
VECTOR_GUESS_SIGMA_KEY = "vector_guess_sigma_m"


@dataclass(frozen=True)
class IdentifySettings:
    """Options of :func:`identify`.

    Attributes
    ----------
    from_s, to_s
        Stretch to fit, s since the first sample; ``None``: found automatically (from
        the first to the last sample where a body turns faster than 0.1 rad/s).
    window_s
        Length of the windows that each get their own rotation constant, s.
    derivative_s
        Width of the Savitzky-Golay window for ω̇, s.
    unit_frame_sigma_deg
        1σ of each unit's frame as a rigid orthogonal frame on its body, deg, added in
        quadrature to every axis 1σ (:data:`UNIT_FRAME_SIGMA_DEG`; 0 for simulated
        units, whose frames are exact).
    vector_guess_sigma_m
        1σ per component of the u the sketch gives, m (the prior u ~ N(guess, σ² I));
        ``None``: the sketch's ``identify.vector_guess_sigma_m``, else
        :data:`VECTOR_GUESS_SIGMA_M`.
    """

    from_s: float | None = None
    to_s: float | None = None
    window_s: float = 4.0
    derivative_s: float = 0.2
    unit_frame_sigma_deg: float = UNIT_FRAME_SIGMA_DEG
    vector_guess_sigma_m: float | None = None


@dataclass(frozen=True)
class IdentifiedJoint:
    """The identified geometry of one joint.

    Attributes
    ----------
    name, type, parent, child
        As in the sketch.
    axis_n
        Shape (3,) unit axis in n at the initial pose (revolute), else ``None``.
    axis_units
        Unit -> shape (3,) axis in that unit's frame (revolute; units of both bodies).
    axis_sigma_deg
        1σ of the axis direction, deg (the largest over the tangent directions and both
        bodies), or ``None``.
    axis_sigmas_deg
        Unit -> that 1σ in the unit's body frame, deg.
    vectors_m
        Unit -> shape (3,) u, m, unit frame (every unit of the joint's bodies).
    vector_sigmas_m
        Unit -> shape (3,) 1σ per component of u, m (the along-axis part excluded for a
        revolute joint: it is unobservable).
    excitation
        Per quantity (``axis``, ``vectors``): the condition number (√ of the ratio of
        the largest to the smallest information singular value, 1 = every direction
        equally excited) and ``*_information_min``, the smallest singular value.
    angle_range_deg, rate_rms_rad_s
        Range of the joint angle over the stretch, deg, and its RMS rate, rad/s.
    residual_rms
        ``gyro`` (rad/s) and ``accel`` (m/s²) robust RMS of the fit's residuals.
    unobservable
        What the data cannot determine (e.g. the along-axis component of u).
    warnings
        Poor excitation, naming the joint and the motion that would fix it.
    identified
        ``False`` when the joint did not move enough and the sketch's guess was kept.
    vectors_identified
        ``False`` when the motion does not determine u (some 1σ of the data, i.e. with
        only the weak prior ``joint.VECTOR_PRIOR_M``, above
        :data:`VECTOR_UNIDENTIFIABLE_M`): the u are the fit's, at the sketch's guesses
        where the motion is blind (1σ the guess's), else held near zero by the weak
        prior (1σ ``joint.VECTOR_PRIOR_M``); their σ says how little the data told.
    vectors_at_guesses
        ``True`` when the motion does not determine u and every side's u is the sketch's
        guess (written at the guess with the guess's σ): ``imucal estimate`` holds them.
    """

    name: str
    type: str
    parent: str
    child: str
    axis_n: FloatArray | None
    axis_units: dict[str, FloatArray]
    axis_sigma_deg: float | None
    vectors_m: dict[str, FloatArray]
    axis_sigmas_deg: dict[str, float]
    vector_sigmas_m: dict[str, FloatArray]
    excitation: dict[str, float]
    angle_range_deg: float
    rate_rms_rad_s: float
    residual_rms: dict[str, float]
    unobservable: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    identified: bool = True
    vectors_identified: bool = True
    vectors_at_guesses: bool = False


@dataclass(frozen=True)
class IdentifyResult:
    """Everything :func:`identify` found.

    Attributes
    ----------
    joints
        Joint name -> :class:`IdentifiedJoint`, sketch order.
    initial_orientations
        Body -> shape (4,) body-to-reference quaternion (w, x, y, z) at the first sample.
    stretch_s
        (from, to) of the fitted stretch, s since the first sample.
    notes
        What was assumed or cleaned (spikes, saturation, biases, the stretch).
    warnings
        Every joint's warnings, and orientation fallbacks.
    vector_guess_sigma_m
        The 1σ per component given to the sketch's u guesses, m.
    """

    joints: dict[str, IdentifiedJoint]
    initial_orientations: dict[str, FloatArray]
    stretch_s: tuple[float, float]
    notes: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    vector_guess_sigma_m: float = VECTOR_GUESS_SIGMA_M
