"""A simulated pendulum run as the filter's inputs (for scripts, benchmarks and tests).

:func:`filter_inputs` gives what :func:`imucal.estimation.run.run_filter` takes for a
:class:`~imucal.simulate.pendulum_config.PendulumRun`: its mechanism file parsed, each
unit's simulated accelerometer and gyroscope with the noise parameters of the sensor
model they were simulated with (the truth: no noise file is estimated), and the
timestamps. ``imucal estimate`` on a written run reads the same from its files.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt

from imucal.estimation.settings import UnitInput, noise_from_error_model
from imucal.kinematics.mechanism import Mechanism, parse_mechanism
from imucal.simulate.pendulum_config import PendulumRun

IntArray = npt.NDArray[np.int64]

__all__ = ["FilterInputs", "filter_inputs"]


@dataclass(frozen=True)
class FilterInputs:
    """The filter's inputs for one simulated run.

    Attributes
    ----------
    mechanism
        The run's mechanism file (SPEC §5; u are the truth plus the run's perturbation).
    units
        Unit name -> its data: specific force (K, 3) m/s², rate (K, 3) rad/s, unit
        frames, with the simulated sensors' own noise parameters.
    t_ns
        Shape (K,), the common timestamps, int64 ns.
    """

    mechanism: Mechanism
    units: dict[str, UnitInput]
    t_ns: IntArray


def filter_inputs(run: PendulumRun) -> FilterInputs:
    """The filter's inputs for a simulated pendulum run (see the module notes)."""
    accel = noise_from_error_model(run.config.accel_model)
    gyro = noise_from_error_model(run.config.gyro_model)
    units = {
        name: UnitInput(
            accel_m_s2=log.accel,
            gyro_rad_s=log.gyro,
            accel_noise=accel,
            gyro_noise=None if log.gyro is None else gyro,
        )
        for name, log in run.logs.items()
    }
    # the mapping names no files (the logs are in memory): no folder to resolve against
    mechanism = parse_mechanism(run.mechanism, base_dir=Path("/nonexistent"))
    return FilterInputs(mechanism, units, run.logs[next(iter(run.logs))].t_ns)
