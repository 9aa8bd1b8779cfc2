"""Noise parameters for other tools: Kalibr's ``imu.yaml``.

Kalibr (and the VIO systems that read its files) take *continuous-time* densities:

- ``gyroscope_noise_density`` N, rad/s/√Hz, and ``accelerometer_noise_density``,
  m/s²/√Hz (white noise);
- ``gyroscope_random_walk`` K, rad/s²/√Hz, and ``accelerometer_random_walk``, m/s³/√Hz
  (the bias random walk);
- ``update_rate``, Hz, with which Kalibr discretises them (σ_discrete = N·√rate);
- ``rostopic``.

One number per sensor: imucal takes the largest of the three axes (conservative for a
filter) and says so in a comment. The random-walk keys take the fitted K; where the
curve shows no random walk but a Gauss-Markov bias, its driving-noise density
σ·√(2/τc) (the random walk that matches the Gauss-Markov Allan variance for τ ≪ τc);
where neither was found, the upper bound √(3·AVAR(τmax)/τmax) that the longest tau
allows. The bias instability B is never written under a random-walk key (it is a
different quantity, unit rather than unit/s/√Hz).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import yaml

from imucal.errors import NoiseError
from imucal.io.atomic import atomic_open
from imucal.noise.analysis import SensorAnalysis, UnitAnalysis
from imucal.noise.files import AXES


@dataclass(frozen=True)
class KalibrValue:
    """One Kalibr number and where it comes from.

    Attributes
    ----------
    value
        The density (units in the module docstring).
    axis
        The axis it was taken from (the largest).
    origin
        How it was obtained, for the file's comment.
    """

    value: float
    axis: str
    origin: str


def _random_walk(sensor: SensorAnalysis, axis: str, channel: int) -> tuple[float, str]:
    fit = sensor.fits[axis]
    k = fit.terms["random_walk"].value
    if k is not None:
        return k, "fitted random walk K"
    gm = fit.gauss_markov
    if gm.sigma is not None and gm.tau_c is not None:
        return gm.sigma * math.sqrt(
            2.0 / gm.tau_c
        ), "Gauss-Markov driving noise sigma*sqrt(2/tau_c)"
    tau = float(sensor.allan.tau_s[-1])
    avar = float(sensor.allan.avar[-1, channel])
    return math.sqrt(3.0 * avar / tau), f"no random walk found: upper bound from tau {tau:.3g} s"


def kalibr_values(sensor: SensorAnalysis) -> tuple[KalibrValue, KalibrValue]:
    """Noise density and random walk of one sensor (largest axis each)."""
    densities = []
    walks = []
    for c, axis in enumerate(AXES):
        fit = sensor.fits[axis]
        n = fit.terms["white_noise_density"].value
        if n is None:
            raise NoiseError(
                f"{sensor.sensor} {axis}: no white-noise density was found, so Kalibr's "
                f"noise density cannot be filled"
            )
        densities.append((n, axis))
        k, origin = _random_walk(sensor, axis, c)
        walks.append((k, axis, origin))
    n_max, n_axis = max(densities)
    k_max, k_axis, k_origin = max(walks)
    return (
        KalibrValue(n_max, n_axis, "fitted white-noise density N"),
        KalibrValue(k_max, k_axis, k_origin),
    )


def kalibr_text(analysis: UnitAnalysis, *, rostopic: str | None = None) -> str:
    """The Kalibr ``imu.yaml`` text of a unit (comments included).

    Raises
    ------
    NoiseError
        The unit has no gyroscope (Kalibr needs one), or a density is missing.
    """
    if "gyroscope" not in analysis.sensors:
        raise NoiseError(
            f"{analysis.unit}: Kalibr's imu.yaml needs a gyroscope; this unit has none"
        )
    acc_n, acc_k = kalibr_values(analysis.sensors["accelerometer"])
    gyr_n, gyr_k = kalibr_values(analysis.sensors["gyroscope"])
    topic = rostopic or f"/{analysis.unit}"
    lines = [
        f"# Kalibr IMU noise model of {analysis.unit}, written by imucal allan.",
        "# Continuous-time densities; Kalibr discretises them with update_rate",
        "# (discrete sigma = density * sqrt(update_rate)).",
        "# The three axes were combined by taking the largest value of each quantity:",
        f"#   accelerometer_noise_density from axis {acc_n.axis} ({acc_n.origin})",
        f"#   accelerometer_random_walk   from axis {acc_k.axis} ({acc_k.origin})",
        f"#   gyroscope_noise_density     from axis {gyr_n.axis} ({gyr_n.origin})",
        f"#   gyroscope_random_walk       from axis {gyr_k.axis} ({gyr_k.origin})",
        "# Bias instability is not a random walk and is not written here.",
    ]
    data = {
        "accelerometer_noise_density": float(acc_n.value),
        "accelerometer_random_walk": float(acc_k.value),
        "gyroscope_noise_density": float(gyr_n.value),
        "gyroscope_random_walk": float(gyr_k.value),
        "rostopic": topic,
        "update_rate": float(analysis.rate_hz),
    }
    units = {
        "accelerometer_noise_density": "m/s^2/sqrt(Hz)",
        "accelerometer_random_walk": "m/s^3/sqrt(Hz)",
        "gyroscope_noise_density": "rad/s/sqrt(Hz)",
        "gyroscope_random_walk": "rad/s^2/sqrt(Hz)",
        "rostopic": "the IMU topic",
        "update_rate": "Hz",
    }
    for key, value in data.items():
        text = yaml.safe_dump({key: value}, default_flow_style=True).strip().strip("{}")
        lines.append(f"{text}  # {units[key]}")
    return "\n".join(lines) + "\n"


def write_kalibr(
    path: Path, analysis: UnitAnalysis, *, rostopic: str | None = None, force: bool = False
) -> None:
    """Write the Kalibr ``imu.yaml`` of ``analysis`` atomically."""
    text = kalibr_text(analysis, rostopic=rostopic)
    with atomic_open(Path(path), force=force) as handle:
        handle.write(text)
