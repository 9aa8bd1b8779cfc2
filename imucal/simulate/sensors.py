"""Noise processes of the sensor error model, drawn for simulation with known truth.

The model itself (``raw = S @ (true + b_turn_on + b_gm[k] + b_rw[k] + w[k]) + offset``,
its units and presets) is :class:`imucal.sensors.SensorErrorModel`, re-exported here
under its old name. This module draws its random parts:

- ``w``: white noise of density N (unit/√Hz); the discrete standard deviation at rate
  f is N·√f;
- ``b_gm``: first-order Gauss-Markov bias with the exact discrete recursion
  b[k+1] = φ b[k] + q[k], φ = exp(−Δt/τc), Var q = σ²(1 − φ²), started from its
  stationary distribution;
- ``b_rw``: random walk of density K (unit/s/√Hz), increments of standard deviation
  K·√Δt;

and :func:`corrupt` applies the whole model, quantisation and clipping included.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from scipy.signal import lfilter

from imucal.constants import DEG, STANDARD_GRAVITY
from imucal.sensors import Grade, SensorErrorModel, preset

FloatArray = npt.NDArray[np.float64]

__all__ = [
    "DEG",
    "STANDARD_GRAVITY",
    "Grade",
    "SensorErrorModel",
    "SensorState",
    "corrupt",
    "gauss_markov",
    "initial_state",
    "preset",
    "random_walk",
    "scale_misalignment",
    "white_noise",
]


@dataclass
class SensorState:
    """Carried state of the noise processes between chunks (all shape (3,), unit)."""

    gm: FloatArray
    rw: FloatArray


def initial_state(model: SensorErrorModel, rng: np.random.Generator) -> SensorState:
    """Draw the Gauss-Markov bias from its stationary law; the random walk starts at 0."""
    return SensorState(gm=rng.standard_normal(3) * model.gm_sigma, rw=np.zeros(3))


def white_noise(
    rng: np.random.Generator, n: int, rate_hz: float, density: FloatArray
) -> FloatArray:
    """White noise of continuous density ``density`` (3,) sampled at ``rate_hz``: (n, 3)."""
    return rng.standard_normal((n, 3)) * (np.asarray(density) * math.sqrt(rate_hz))


def gauss_markov(
    rng: np.random.Generator,
    n: int,
    dt_s: float,
    sigma: FloatArray,
    tau_c: FloatArray,
    initial: FloatArray,
) -> FloatArray:
    """First-order Gauss-Markov sequence, exact discrete recursion, shape (n, 3).

    Sample k is b[k] with b[0] = φ·initial + q[0], so that consecutive chunks joined by
    passing the last sample as ``initial`` form one process.
    """
    sigma = np.asarray(sigma, dtype=np.float64)
    tau_c = np.asarray(tau_c, dtype=np.float64)
    out = np.zeros((n, 3))
    for axis in range(3):
        if sigma[axis] == 0 or not math.isfinite(tau_c[axis]):
            continue
        phi = math.exp(-dt_s / tau_c[axis])
        q = rng.standard_normal(n) * (sigma[axis] * math.sqrt(1.0 - phi * phi))
        out[:, axis], _ = lfilter([1.0], [1.0, -phi], q, zi=[phi * initial[axis]])
    return out


def random_walk(
    rng: np.random.Generator, n: int, dt_s: float, density: FloatArray, initial: FloatArray
) -> FloatArray:
    """Random walk of density ``density`` (unit/s/√Hz), shape (n, 3), from ``initial``."""
    steps = rng.standard_normal((n, 3)) * (np.asarray(density) * math.sqrt(dt_s))
    walk: FloatArray = np.asarray(initial, dtype=np.float64) + np.cumsum(steps, axis=0)
    return walk


def corrupt(
    model: SensorErrorModel,
    true_values: FloatArray,
    rate_hz: float,
    rng: np.random.Generator,
    state: SensorState,
) -> tuple[FloatArray, SensorState]:
    """Apply the error model to a chunk of true values.

    Parameters
    ----------
    model
        The sensor's error model.
    true_values
        Shape (n, 3), true specific force (m/s²) or rate (rad/s) in the sensor frame.
    rate_hz
        Sampling rate, Hz.
    rng
        Random generator (its draws are consumed in a fixed order: deterministic).
    state
        Noise state after the previous chunk (from :func:`initial_state` at the start).

    Returns
    -------
    raw, state
        Raw output, shape (n, 3), output units; the state after the chunk.
    """
    true_values = np.asarray(true_values, dtype=np.float64)
    n = true_values.shape[0]
    dt = 1.0 / rate_hz
    gm = gauss_markov(rng, n, dt, model.gm_sigma, model.gm_tau_c, state.gm)
    rw = random_walk(rng, n, dt, model.random_walk, state.rw)
    white = white_noise(rng, n, rate_hz, model.white_noise_density)
    physical = true_values + model.turn_on_bias + gm + rw + white
    raw = physical @ model.matrix.T + model.offset
    if model.lsb is not None:
        raw = np.round(raw / model.lsb) * model.lsb
    if model.full_scale is not None:
        raw = np.clip(raw, -model.full_scale, model.full_scale)
    new_state = SensorState(
        gm=gm[-1].copy() if n else state.gm, rw=rw[-1].copy() if n else state.rw
    )
    return raw, new_state


def scale_misalignment(
    rng: np.random.Generator,
    scale_sigma: float,
    misalignment_sigma_rad: float,
    *,
    gain: float = 1.0,
) -> FloatArray:
    """Draw a scale/non-orthogonality matrix S = gain · T · K (shape (3, 3)).

    K is diagonal with entries 1 + N(0, scale_sigma²); T has unit diagonal and small
    off-diagonal misalignment angles N(0, misalignment_sigma_rad²) in all six places.
    """
    k = np.diag(1.0 + scale_sigma * rng.standard_normal(3))
    t = np.eye(3) + misalignment_sigma_rad * rng.standard_normal((3, 3)) * (1 - np.eye(3))
    return gain * (t @ k)
