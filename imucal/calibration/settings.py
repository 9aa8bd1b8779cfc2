"""The options of ``imucal align``'s calibration (:class:`AlignSettings`)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from imucal.calibration.gyroscope import MIN_AXIS_ROTATION_DEG
from imucal.calibration.static import MIN_POSES, RECOMMENDED_POSES
from imucal.constants import STANDARD_GRAVITY

GyroMode = Literal["moves", "bias", "none", "turntable-rate", "turntable-angle"]


@dataclass(frozen=True)
class AlignSettings:
    """Options of the calibration.

    Attributes
    ----------
    gravity_m_s2
        Local gravity magnitude, m/s².
    initial_rest_s
        Length of the initial rest Tinit, s; ``None`` (default): found from the data
        (:func:`imucal.calibration.static.find_initial_rest`, the shortest over a body's
        units).
    window_s
        Length of the detector's centred variance window, s.
    min_rest_s
        Minimum duration of a static pose, s.
    thresholds
        Threshold multipliers k swept by the detector (static: variance < k·ς²_init).
    min_poses, recommended_poses
        Refuse below ``min_poses`` static poses, warn below ``recommended_poses``.
    match_tolerance_s
        Units' samples are matched when their timestamps differ by at most this, s
        (default: a quarter of the first unit's median sampling interval: on a common
        clock the samples of a body's units are (nearly) simultaneous).
    gyro_mode
        ``"moves"`` (scale and misalignment from the moves), ``"bias"`` (bias from the
        initial rest, identity matrix; rad/s logs only), ``"none"``, or a turntable mode:
        ``"turntable-rate"`` (segments at ``turntable_rate_rad_s``) or
        ``"turntable-angle"`` (each move turns by ``turntable_angle_rad``).
    turntable_rate_rad_s, turntable_angle_rad
        The turntable's known rate (rad/s) or angle per move (rad).
    min_axis_rotation_deg
        Each gyro axis must turn at least this much in total during the moves, degrees.
    alignment_rates
        Use the gyro rates during the moves in the A_mn estimate.
    check_gyro_unit
        Refuse a gyro declared in rad/s whose moves disagree with the poses by a unit
        factor (:func:`gyro_gain_from_poses`, ``GYRO_GAIN_RANGE``).
    """

    gravity_m_s2: float = STANDARD_GRAVITY
    initial_rest_s: float | None = None
    window_s: float = 1.0
    min_rest_s: float = 2.0
    thresholds: tuple[float, ...] = (2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0, 10.0)
    min_poses: int = MIN_POSES
    recommended_poses: int = RECOMMENDED_POSES
    match_tolerance_s: float | None = None
    gyro_mode: GyroMode = "moves"
    turntable_rate_rad_s: float | None = None
    turntable_angle_rad: float | None = None
    min_axis_rotation_deg: float = MIN_AXIS_ROTATION_DEG
    alignment_rates: bool = True
    check_gyro_unit: bool = True
