"""A unit at rest: the input of ``imucal allan``, with its noise truth.

The unit lies still with its z axis up, so the true specific force is
[0, 0, +g] m/s² and the true rate is zero (the Earth's rotation is left out: a constant
that does not change an Allan curve). Sensor errors follow
:mod:`imucal.simulate.sensors`; samples are generated and written in chunks of
``CHUNK_ROWS`` so that a 24-hour, 100 Hz log needs bounded memory. Each unit draws from
its own generator seeded with ``(seed, unit index)``: deterministic for a given seed.

The truth is an ``imucal.noise/1`` file per unit with the continuous densities N and K
and the Gauss-Markov σ and τc of the model; the simulator has no flicker
(bias-instability) process, so that term is written as absent, and ADC quantization of a
rate adds white noise of variance lsb²/12 per sample, which the truth folds into N.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
import numpy.typing as npt

from imucal.constants import STANDARD_GRAVITY
from imucal.errors import SimulationError
from imucal.io.atomic import check_writable
from imucal.io.logs import LogWriter
from imucal.noise.files import AxisNoise, GaussMarkov, UnitNoise, write_noise
from imucal.sensors import SensorErrorModel, preset
from imucal.simulate.sensors import corrupt, initial_state

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

StaticPreset = Literal["adxl335", "tactical", "accel-only"]
LogFormat = Literal["csv", "csv.gz", "parquet"]

#: Samples generated per chunk (part of the definition of the random stream).
CHUNK_ROWS = 100_000
#: First timestamp of simulated logs, ns (an arbitrary epoch, 2024-01-01T00:00:00Z).
START_NS = 1_704_067_200_000_000_000


@dataclass(frozen=True)
class StaticUnit:
    """Error models of one unit at rest.

    Attributes
    ----------
    name
        Unit name.
    accelerometer
        Accelerometer error model (m/s²).
    gyroscope
        Gyroscope error model (rad/s), or ``None`` for an accelerometer-only unit.
    """

    name: str
    accelerometer: SensorErrorModel
    gyroscope: SensorErrorModel | None


@dataclass(frozen=True)
class StaticChunk:
    """A chunk of a static log: t_ns (n,), accel (n, 3) m/s², gyro (n, 3) rad/s or None."""

    t_ns: IntArray
    accel: FloatArray
    gyro: FloatArray | None


def preset_unit(
    name: str, kind: StaticPreset = "adxl335", *, adc_bits: int | None = None
) -> StaticUnit:
    """The error models of a preset (ideal scale, no offset; saturation kept).

    ``adxl335``: the paper's class (ADXL335 accelerometer, LY510 gyro); ``tactical``:
    a tactical-grade unit; ``accel-only``: an ADXL335 without gyroscope.
    """
    if kind == "adxl335":
        return StaticUnit(
            name, preset("adxl335", adc_bits=adc_bits), preset("ly510", adc_bits=adc_bits)
        )
    if kind == "tactical":
        return StaticUnit(
            name,
            preset("tactical-accel", adc_bits=adc_bits),
            preset("tactical-gyro", adc_bits=adc_bits),
        )
    if kind == "accel-only":
        return StaticUnit(name, preset("adxl335", adc_bits=adc_bits), None)
    raise SimulationError(f"unknown static preset {kind!r}: expected adxl335, tactical, accel-only")


def static_chunks(
    unit: StaticUnit,
    *,
    duration_s: float,
    rate_hz: float,
    seed: int,
    unit_index: int = 0,
    start_ns: int = START_NS,
) -> Iterator[StaticChunk]:
    """Generate a unit's static log chunk by chunk.

    Parameters
    ----------
    unit
        The unit's error models.
    duration_s
        Length of the log, s (samples: round(duration·rate)).
    rate_hz
        Sampling rate, Hz.
    seed, unit_index
        The generator is ``numpy.random.default_rng([seed, unit_index])``.
    start_ns
        First timestamp, ns.

    Yields
    ------
    StaticChunk
        Consecutive chunks of at most ``CHUNK_ROWS`` samples.
    """
    if not (math.isfinite(rate_hz) and rate_hz > 0):
        raise SimulationError(f"rate must be a positive number of Hz, got {rate_hz!r}")
    n_total = round(duration_s * rate_hz)
    if n_total < 2:
        raise SimulationError(f"{duration_s} s at {rate_hz} Hz is fewer than two samples")
    rng = np.random.default_rng([seed, unit_index])
    accel_state = initial_state(unit.accelerometer, rng)
    gyro_state = None if unit.gyroscope is None else initial_state(unit.gyroscope, rng)
    gravity = np.array([0.0, 0.0, STANDARD_GRAVITY])
    period_ns = 1e9 / rate_hz
    for start in range(0, n_total, CHUNK_ROWS):
        n = min(CHUNK_ROWS, n_total - start)
        index = np.arange(start, start + n, dtype=np.int64)
        t_ns = start_ns + np.round(index * period_ns).astype(np.int64)
        accel, accel_state = corrupt(
            unit.accelerometer, np.broadcast_to(gravity, (n, 3)), rate_hz, rng, accel_state
        )
        gyro = None
        if unit.gyroscope is not None:
            assert gyro_state is not None
            gyro, gyro_state = corrupt(unit.gyroscope, np.zeros((n, 3)), rate_hz, rng, gyro_state)
        yield StaticChunk(t_ns=t_ns, accel=accel, gyro=gyro)


def simulate_static(
    unit: StaticUnit,
    *,
    duration_s: float,
    rate_hz: float,
    seed: int,
    unit_index: int = 0,
) -> StaticChunk:
    """The whole static log in memory (same samples as :func:`static_chunks`)."""
    chunks = list(
        static_chunks(
            unit, duration_s=duration_s, rate_hz=rate_hz, seed=seed, unit_index=unit_index
        )
    )
    gyro = (
        None
        if unit.gyroscope is None
        else np.vstack([c.gyro for c in chunks if c.gyro is not None])
    )
    return StaticChunk(
        t_ns=np.concatenate([c.t_ns for c in chunks]),
        accel=np.vstack([c.accel for c in chunks]),
        gyro=gyro,
    )


def _axis_truth(model: SensorErrorModel, axis: int, rate_hz: float) -> AxisNoise:
    white = float(model.white_noise_density[axis])
    absent = {"bias_instability": "not simulated (no flicker process in the simulator)"}
    if model.lsb is not None:
        # rounding to lsb adds white noise of variance lsb²/12 per sample
        white = math.sqrt(white**2 + model.lsb**2 / (12.0 * rate_hz))
    walk = float(model.random_walk[axis])
    sigma, tau_c = float(model.gm_sigma[axis]), float(model.gm_tau_c[axis])
    gm = None
    if sigma > 0 and math.isfinite(tau_c):
        gm = GaussMarkov.from_tau(sigma, tau_c)
    else:
        absent["gauss_markov"] = "not simulated"
    if walk == 0:
        absent["random_walk"] = "not simulated"
    return AxisNoise(
        white_noise_density=white,
        bias_instability=None,
        random_walk=walk if walk > 0 else None,
        gauss_markov=gm,
        absent=absent,
    )


def static_truth(
    unit: StaticUnit, *, rate_hz: float, source: dict[str, object] | None = None
) -> UnitNoise:
    """The unit's true noise parameters in ``imucal.noise/1`` form."""
    axes = ("x", "y", "z")
    gyro = None
    if unit.gyroscope is not None:
        gyro = {a: _axis_truth(unit.gyroscope, i, rate_hz) for i, a in enumerate(axes)}
    accel = {a: _axis_truth(unit.accelerometer, i, rate_hz) for i, a in enumerate(axes)}
    return UnitNoise(unit=unit.name, gyroscope=gyro, accelerometer=accel, source=source)


def write_static(
    units: Sequence[StaticUnit],
    out_dir: Path,
    *,
    duration_s: float,
    rate_hz: float,
    seed: int,
    log_format: LogFormat = "csv",
    force: bool = False,
    progress: Callable[[str], None] | None = None,
) -> list[Path]:
    """Write ``DIR/<unit>.<format>`` and ``DIR/<unit>.truth.yaml`` for each unit.

    Every output is checked before anything is written; each file appears whole or not
    at all.

    Returns
    -------
    list[Path]
        The files written, logs and truths in unit order.
    """
    if log_format not in ("csv", "csv.gz", "parquet"):
        raise SimulationError(f"unknown log format {log_format!r}: expected csv, csv.gz, parquet")
    out_dir = Path(out_dir)
    plan = [
        (u, out_dir / f"{u.name}.{log_format}", out_dir / f"{u.name}.truth.yaml") for u in units
    ]
    for _, log_path, truth_path in plan:
        check_writable(log_path, force=force)
        check_writable(truth_path, force=force)
    written: list[Path] = []
    n_total = round(duration_s * rate_hz)
    for index, (unit, log_path, truth_path) in enumerate(plan):
        with LogWriter(log_path, has_gyro=unit.gyroscope is not None, force=force) as writer:
            done = 0
            for chunk in static_chunks(
                unit, duration_s=duration_s, rate_hz=rate_hz, seed=seed, unit_index=index
            ):
                writer.append(chunk.t_ns, chunk.accel, chunk.gyro)
                done += chunk.t_ns.size
                if progress is not None and (done % (10 * CHUNK_ROWS) == 0 or done == n_total):
                    progress(
                        f"{unit.name}: {done}/{n_total} samples ({100 * done / n_total:.0f} %)"
                    )
        source = {
            "path": log_path.name,
            "samples": n_total,
            "rate_hz": rate_hz,
            "duration_s": (n_total - 1) / rate_hz,
            "simulator": "imucal simulate static",
            "seed": seed,
        }
        write_noise(
            truth_path,
            static_truth(unit, rate_hz=rate_hz, source=source),
            header=f"True noise of simulated unit {unit.name} "
            f"(imucal simulate static, seed {seed}).",
            force=force,
        )
        written += [log_path, truth_path]
    return written
