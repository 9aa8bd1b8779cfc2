"""Whether a calibration describes its data: residuals against what the noise explains."""

from __future__ import annotations

import itertools
import math

import numpy as np

from imucal.calibration.results import AlignResult

#: A calibration is poor when its residual exceeds this many times what the noise of
#: the poses (accelerometer) or of the rates and the poses (gyroscope) explains ...
POOR_FIT_FACTOR = 10.0
#: ... and this absolute level (real sessions show model and drift errors well above the
#: white-noise level: imu_tk-class results are 0.1 mg and 0.5 deg per move).
POOR_ACCEL_FLOOR_MG = 5.0
POOR_GYRO_FLOOR_DEG = 2.0


def poor_fits(result: AlignResult) -> list[str]:
    """Units whose residuals are far above what their noise explains, with the figures.

    Accelerometer: the RMS of ``g − |calibrated|`` over the poses against the noise of a
    pose mean, ‖σ_rest‖·scale/√n (n the median pose length in samples). Gyroscope (moves
    mode): the RMS gravity-direction miss per move against the angle random walk of
    the rest noise over a median move, ‖σ_rest‖·√(τ0·T_move) (σ_rest in rad/s by the gain
    the poses give, see ``BodyResult.gyro_noise_rad_s``), and the two poses' direction
    noise. A unit is poor when the residual exceeds ``POOR_FIT_FACTOR`` times
    that and ``POOR_ACCEL_FLOOR_MG`` / ``POOR_GYRO_FLOOR_DEG``.

    Returns
    -------
    list of str
        One sentence per poor sensor (empty when all are explained).
    """
    problems = []
    g = result.gravity_m_s2
    for body in result.bodies:
        lengths = [iv.n_samples for iv in body.intervals]
        n_pose = float(np.median(lengths)) if lengths else 1.0
        dt = float(np.median(np.diff(body.t_ns))) * 1e-9
        moves = [b.start - a.stop for a, b in itertools.pairwise(body.intervals)]
        t_move = float(np.median(moves)) * dt if moves else 0.0
        for unit in body.units:
            r = result.units[unit]
            fit = r.accel
            noise = float(np.linalg.norm(r.initial_rest.accel_noise))
            noise = max(noise, r.initial_rest.quantum / math.sqrt(12.0))
            pose_noise = noise * float(np.mean(fit.scale)) / math.sqrt(n_pose)
            explained = max(pose_noise, 1e-12)
            residual = fit.residual_rms_m_s2
            if residual > max(POOR_FIT_FACTOR * explained, POOR_ACCEL_FLOOR_MG * 1e-3 * g):
                problems.append(
                    f"{unit}: accelerometer residual RMS {residual / g * 1e3:.3g} mg over "
                    f"{fit.pose_residual_m_s2.size} poses, {residual / explained:.3g} times "
                    f"the {explained / g * 1e3:.3g} mg that the noise of a pose mean explains"
                )
            gyro = r.gyro
            if gyro is None or gyro.mode != "moves" or gyro.correction.residual_rms is None:
                continue
            rate_sd = body.gyro_noise_rad_s.get(unit)
            if rate_sd is None:
                continue
            walk = rate_sd * math.sqrt(dt * t_move)
            direction = math.sqrt(2.0) * pose_noise / g
            explained_rad = max(math.hypot(walk, direction), 1e-12)
            residual_rad = float(gyro.correction.residual_rms)
            if residual_rad > max(
                POOR_FIT_FACTOR * explained_rad, math.radians(POOR_GYRO_FLOOR_DEG)
            ):
                problems.append(
                    f"{unit}: gyroscope residual RMS {math.degrees(residual_rad):.3g} deg per "
                    f"move over {gyro.move_residual_deg.size} moves, "
                    f"{residual_rad / explained_rad:.3g} times the "
                    f"{math.degrees(explained_rad):.3g} deg that the rate and pose noise "
                    "explain"
                )
    return problems
