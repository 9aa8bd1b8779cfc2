"""Error models of MEMS inertial sensors: what describes a sensor, below every layer.

A sensor axis triple turns true values (specific force in m/s², or angular rate in
rad/s, in the sensor's ideal frame) into raw output::

    raw = S @ (true + b_turn_on + b_gm[k] + b_rw[k] + w[k]) + offset

then quantised to ``lsb`` and clipped at ``±full_scale`` (both in output units). The
noise terms are in physical units:

- ``w``: white noise given as a continuous density N (unit/√Hz); the discrete standard
  deviation at rate f is N·√f.
- ``b_gm``: first-order Gauss-Markov bias, stationary σ and correlation time τc.
- ``b_rw``: random walk (rate random walk for a gyro), density K (unit/s/√Hz).
- ``b_turn_on``: a constant bias.

Calibration truth follows directly: the imucal.calibration/1 ``bias`` is ``offset`` and
its ``matrix`` is ``inv(S)``, since calibrated = inv(S) @ (raw − offset) = true + noise.

The model is used by the filter (its noise from a datasheet model,
``imucal.estimation.run.noise_from_error_model``) and by the simulator
(:mod:`imucal.simulate.sensors` draws the noise processes), so it lives here, below
both; :mod:`imucal.simulate.sensors` re-exports it under its old names.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Literal

import numpy as np
import numpy.typing as npt

from imucal.constants import DEG, STANDARD_GRAVITY
from imucal.errors import SimulationError

FloatArray = npt.NDArray[np.float64]

__all__ = ["DEG", "STANDARD_GRAVITY", "Grade", "SensorErrorModel", "preset"]


def _triple(value: float | npt.ArrayLike) -> FloatArray:
    array: FloatArray = np.array(np.broadcast_to(np.asarray(value, dtype=np.float64), (3,)))
    return array


@dataclass(frozen=True)
class SensorErrorModel:
    """Error model of one three-axis sensor (accelerometer or gyroscope).

    Attributes
    ----------
    white_noise_density
        Shape (3,), unit/√Hz (m/s²/√Hz or rad/s/√Hz), continuous density N.
    random_walk
        Shape (3,), unit/s/√Hz, density K of the bias random walk.
    gm_sigma
        Shape (3,), unit, stationary standard deviation of the Gauss-Markov bias.
    gm_tau_c
        Shape (3,), s, its correlation time (``inf`` or a zero σ for none).
    turn_on_bias
        Shape (3,), unit, constant bias in physical units (before ``S``).
    matrix
        Shape (3, 3), S: scale and misalignment (output units per physical unit).
    offset
        Shape (3,), output units, added after ``S`` (e.g. an ADC zero offset).
    lsb
        Quantisation step in output units, or ``None``.
    full_scale
        Saturation at ±full_scale in output units, or ``None``.
    """

    white_noise_density: FloatArray = field(default_factory=lambda: np.zeros(3))
    random_walk: FloatArray = field(default_factory=lambda: np.zeros(3))
    gm_sigma: FloatArray = field(default_factory=lambda: np.zeros(3))
    gm_tau_c: FloatArray = field(default_factory=lambda: np.full(3, np.inf))
    turn_on_bias: FloatArray = field(default_factory=lambda: np.zeros(3))
    matrix: FloatArray = field(default_factory=lambda: np.eye(3))
    offset: FloatArray = field(default_factory=lambda: np.zeros(3))
    lsb: float | None = None
    full_scale: float | None = None

    def __post_init__(self) -> None:
        for name in (
            "white_noise_density",
            "random_walk",
            "gm_sigma",
            "gm_tau_c",
            "turn_on_bias",
            "offset",
        ):
            object.__setattr__(self, name, _triple(getattr(self, name)))
        matrix = np.asarray(self.matrix, dtype=np.float64)
        if matrix.shape != (3, 3):
            raise SimulationError(f"matrix must be 3x3, got shape {matrix.shape}")
        object.__setattr__(self, "matrix", matrix)
        if np.any(self.white_noise_density < 0) or np.any(self.random_walk < 0):
            raise SimulationError("noise densities must be non-negative")
        if np.any(self.gm_sigma < 0) or np.any(self.gm_tau_c <= 0):
            raise SimulationError("Gauss-Markov sigma must be >= 0 and tau_c > 0")
        if self.lsb is not None and self.lsb <= 0:
            raise SimulationError("lsb must be positive")
        if self.full_scale is not None and self.full_scale <= 0:
            raise SimulationError("full_scale must be positive")

    def with_(self, **changes: object) -> SensorErrorModel:
        """A copy with some fields changed."""
        return replace(self, **changes)  # type: ignore[arg-type]

    @property
    def calibration_bias(self) -> FloatArray:
        """The raw-unit bias b of ``calibrated = M @ (raw − b)``, shape (3,)."""
        return self.offset.copy()

    @property
    def calibration_matrix(self) -> FloatArray:
        """The M of ``calibrated = M @ (raw − b)``, i.e. inv(S), shape (3, 3)."""
        inverse: FloatArray = np.linalg.inv(self.matrix).astype(np.float64)
        return inverse


Grade = Literal["adxl335", "ly510", "tactical-accel", "tactical-gyro"]


def preset(name: Grade, *, adc_bits: int | None = None) -> SensorErrorModel:
    """Error model presets (physical output units; ideal S, zero offset).

    - ``adxl335``: ±3 g MEMS accelerometer (the paper's class): 150 µg/√Hz (x, y),
      300 µg/√Hz (z), Gauss-Markov bias σ = 2 mg with τc = 300 s.
    - ``ly510``: ±400 °/s MEMS gyro (LPR510/LY510 class): 0.017 °/s/√Hz, Gauss-Markov
      bias σ = 0.01 °/s with τc = 200 s, rate random walk 1e-5 rad/s²/√Hz.
    - ``tactical-accel`` / ``tactical-gyro``: a tactical-grade unit (VRW 0.03 m/s/√h,
      ARW 0.1 °/√h, bias stability 50 µg and 1 °/h).

    With ``adc_bits``, output is quantised over the full range (lsb = 2·range/2^bits)
    and clipped at the range.
    """
    g = STANDARD_GRAVITY
    if name == "adxl335":
        model = SensorErrorModel(
            white_noise_density=np.array([150e-6, 150e-6, 300e-6]) * g,
            gm_sigma=_triple(2e-3 * g),
            gm_tau_c=_triple(300.0),
            random_walk=_triple(2e-5),
            full_scale=3.0 * g,
        )
    elif name == "ly510":
        model = SensorErrorModel(
            white_noise_density=_triple(0.017 * DEG),
            gm_sigma=_triple(0.01 * DEG),
            gm_tau_c=_triple(200.0),
            random_walk=_triple(1e-5),
            full_scale=400.0 * DEG,
        )
    elif name == "tactical-accel":
        model = SensorErrorModel(
            white_noise_density=_triple(0.03 / 60.0),
            gm_sigma=_triple(50e-6 * g),
            gm_tau_c=_triple(1000.0),
            random_walk=_triple(1e-6),
            full_scale=20.0 * g,
        )
    elif name == "tactical-gyro":
        model = SensorErrorModel(
            white_noise_density=_triple(0.1 * DEG / 60.0),
            gm_sigma=_triple(1.0 * DEG / 3600.0),
            gm_tau_c=_triple(1000.0),
            random_walk=_triple(1e-8),
            full_scale=1000.0 * DEG,
        )
    else:
        raise SimulationError(f"unknown sensor preset {name!r}")
    if adc_bits is not None:
        assert model.full_scale is not None
        model = model.with_(lsb=2.0 * model.full_scale / 2**adc_bits)
    return model
