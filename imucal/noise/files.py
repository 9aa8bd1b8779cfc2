"""``imucal.noise/1`` files (SPEC §3): dataclasses, reader and writer.

A noise file holds, per unit and per sensor axis, the continuous-time noise parameters
that ``imucal allan`` estimated:

- ``white_noise_density`` N, unit/√Hz (angle or velocity random walk);
- ``bias_instability`` B, unit (IEEE-952 flicker floor, convention: the Allan deviation
  floor is B·sqrt(2 ln2 / π) ≈ 0.664 B);
- ``random_walk`` K, unit/s/√Hz (rate or acceleration random walk);
- ``gauss_markov`` {sigma, tau_c, beta}: first-order Gauss-Markov bias, stationary σ in
  unit, correlation time τc in s, β = 1/τc in 1/s.

"unit" is rad/s for a gyroscope and m/s² for an accelerometer. A term the data did not
support is written as ``null`` and the reason goes under the axis' ``absent:`` key.
Further per-axis keys (confidence intervals, quantization, rate ramp, tangent readings,
the Allan curve itself) are written by ``imucal allan`` and ignored by the reader.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from imucal.errors import SchemaError
from imucal.io.yamlfile import Section, read_yaml, write_yaml

SCHEMA = "imucal.noise/1"
AXES = ("x", "y", "z")
SENSORS = ("gyroscope", "accelerometer")

#: Relative tolerance for ``beta`` against ``1 / tau_c`` when both are given.
BETA_RTOL = 1e-3


@dataclass(frozen=True)
class GaussMarkov:
    """First-order Gauss-Markov bias b' = −β b + w.

    Attributes
    ----------
    sigma
        Stationary standard deviation, unit (rad/s or m/s²).
    tau_c
        Correlation time, s.
    beta
        Inverse correlation time 1/τc, 1/s.
    """

    sigma: float
    tau_c: float
    beta: float

    @classmethod
    def from_tau(cls, sigma: float, tau_c: float) -> GaussMarkov:
        """Build from σ (unit) and τc (s), with β = 1/τc."""
        return cls(sigma=float(sigma), tau_c=float(tau_c), beta=1.0 / float(tau_c))


@dataclass(frozen=True)
class AxisNoise:
    """Noise parameters of one sensor axis (continuous-time; ``None`` = not supported).

    Attributes
    ----------
    white_noise_density
        N, unit/√Hz.
    bias_instability
        B, unit (Allan deviation floor = 0.664·B).
    random_walk
        K, unit/s/√Hz.
    gauss_markov
        The Gauss-Markov bias, or ``None``.
    absent
        Term name -> reason, for the terms that are ``None``.
    """

    white_noise_density: float | None
    bias_instability: float | None
    random_walk: float | None
    gauss_markov: GaussMarkov | None
    absent: dict[str, str] = field(default_factory=dict)


@dataclass(frozen=True)
class UnitNoise:
    """Noise of one inertial unit.

    Attributes
    ----------
    unit
        Unit name.
    gyroscope
        Axis name ("x", "y", "z") -> noise, rad/s based; ``None`` for an
        accelerometer-only unit.
    accelerometer
        Axis name -> noise, m/s² based.
    source
        The ``source:`` mapping (path, samples, rate_hz, duration_s), if any.
    warnings
        What the user must know about these numbers (a check skipped, a model that does
        not describe the curve), written as the top-level ``warnings:`` list.
    """

    unit: str
    gyroscope: dict[str, AxisNoise] | None
    accelerometer: dict[str, AxisNoise]
    source: dict[str, Any] | None = None
    warnings: tuple[str, ...] = ()


# ---------------------------------------------------------------------------- reading


def noise_file_header(writer: str) -> str:
    """The comment block at the top of a noise file written by ``imucal allan``.

    Parameters
    ----------
    writer
        Who wrote it, e.g. ``"imucal allan"`` or ``"imucal pipeline (allan)"``.
    """
    return (
        f"Written by {writer}. Continuous-time densities; bias_instability B is the "
        "IEEE-952 coefficient\n(Allan deviation floor = 0.664 B); null terms: see absent "
        "(ruled out, with upper_bound, when the\nmodel describes the curve; not identified "
        "when it does not: fit.adequate, fit.failing_tau_s)."
    )


MAX_NOISE_TERM = 1e6
"""Largest accepted noise term (SI units): far beyond any inertial sensor, and small
enough that its square (a variance) stays finite."""


def _optional_number(section: Section, name: str) -> float | None:
    if not section.has(name) or section.get(name) is None:
        return None
    value = section.number(name)
    if value < 0:
        raise section.error(name, f"expected a non-negative number or null, got {value!r}")
    if value > MAX_NOISE_TERM:
        raise section.error(name, f"implausibly large ({value:g} > {MAX_NOISE_TERM:g})")
    return value


def _gauss_markov(section: Section) -> GaussMarkov | None:
    if not section.has("gauss_markov") or section.get("gauss_markov") is None:
        return None
    gm = section.section("gauss_markov")
    assert gm is not None
    sigma = gm.number("sigma")
    if sigma < 0:
        raise gm.error("sigma", f"expected a non-negative number, got {sigma!r}")
    if sigma > MAX_NOISE_TERM:
        raise gm.error("sigma", f"implausibly large ({sigma:g} > {MAX_NOISE_TERM:g})")
    tau_c = gm.number("tau_c", positive=True) if gm.has("tau_c") else None
    beta = gm.number("beta", positive=True) if gm.has("beta") else None
    if tau_c is None and beta is None:
        raise gm.error(None, "expected tau_c (s) and/or beta (1/s)")
    if tau_c is None:
        assert beta is not None
        tau_c = 1.0 / beta
    if beta is None:
        beta = 1.0 / tau_c
    if not math.isclose(beta * tau_c, 1.0, rel_tol=BETA_RTOL):
        raise gm.error("beta", f"expected 1/tau_c = {1.0 / tau_c:.6g}, got {beta!r}")
    return GaussMarkov(sigma=sigma, tau_c=tau_c, beta=beta)


def _axis(section: Section) -> AxisNoise:
    absent_raw = section.get("absent", {}) or {}
    if not isinstance(absent_raw, Mapping):
        raise section.error("absent", "expected a mapping of term -> reason")
    return AxisNoise(
        white_noise_density=_optional_number(section, "white_noise_density"),
        bias_instability=_optional_number(section, "bias_instability"),
        random_walk=_optional_number(section, "random_walk"),
        gauss_markov=_gauss_markov(section),
        absent={str(k): str(v) for k, v in absent_raw.items()},
    )


def _sensor(top: Section, name: str, *, required: bool) -> dict[str, AxisNoise] | None:
    sensor = top.section(name, required=required)
    if sensor is None:
        return None
    out: dict[str, AxisNoise] = {}
    for axis in AXES:
        sub = sensor.section(axis)
        assert sub is not None
        out[axis] = _axis(sub)
    return out


def parse_noise(data: Mapping[str, Any], *, path: Path | None = None) -> UnitNoise:
    """Validate an ``imucal.noise/1`` mapping (already loaded) into a :class:`UnitNoise`."""
    top = Section(data, path)
    unit = top.name("unit", "unit")
    source = top.get("source")
    if source is not None and not isinstance(source, Mapping):
        raise top.error("source", "expected a mapping")
    accelerometer = _sensor(top, "accelerometer", required=True)
    assert accelerometer is not None
    warnings = top.get("warnings") or []
    if not isinstance(warnings, list):
        raise top.error("warnings", "expected a list of strings")
    return UnitNoise(
        unit=unit,
        gyroscope=_sensor(top, "gyroscope", required=False),
        accelerometer=accelerometer,
        source=None if source is None else dict(source),
        warnings=tuple(str(w) for w in warnings),
    )


def read_noise(path: Path) -> UnitNoise:
    """Read one ``imucal.noise/1`` file.

    Raises
    ------
    SchemaError
        Missing file, wrong ``schema:``, missing or invalid keys (the message names the
        key path, e.g. ``accelerometer.y.gauss_markov.tau_c``).
    """
    path = Path(path)
    return parse_noise(read_yaml(path, schema=SCHEMA), path=path)


def read_noise_folder(path: Path) -> dict[str, UnitNoise]:
    """Read every ``imucal.noise/1`` file of a folder, keyed by its ``unit:``.

    YAML files of other kinds in the folder (e.g. a Kalibr ``imu.yaml``) are skipped. A
    path that is a file is read as a single noise file.

    Raises
    ------
    SchemaError
        No noise file in the folder, two files for the same unit, or an invalid file.
    """
    path = Path(path)
    if path.is_file():
        noise = read_noise(path)
        return {noise.unit: noise}
    if not path.is_dir():
        raise SchemaError("no such file or folder", path=path)
    out: dict[str, UnitNoise] = {}
    origin: dict[str, Path] = {}
    for file in sorted([*path.glob("*.yaml"), *path.glob("*.yml")]):
        data = read_yaml(file)
        if not str(data.get("schema", "")).startswith("imucal.noise/"):
            continue
        noise = parse_noise(read_yaml(file, schema=SCHEMA), path=file)
        if noise.unit in out:
            raise SchemaError(
                f"unit {noise.unit!r} is described twice (also in {origin[noise.unit]})",
                path=file,
                key="unit",
            )
        out[noise.unit] = noise
        origin[noise.unit] = file
    if not out:
        raise SchemaError(f"no {SCHEMA} file (*.yaml) in this folder", path=path)
    return out


# ---------------------------------------------------------------------------- writing


def axis_to_dict(axis: AxisNoise, extras: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """The YAML mapping of one axis (SPEC keys first, then ``absent`` and ``extras``)."""
    gm = axis.gauss_markov
    out: dict[str, Any] = {
        "white_noise_density": axis.white_noise_density,
        "bias_instability": axis.bias_instability,
        "random_walk": axis.random_walk,
        "gauss_markov": None
        if gm is None
        else {"sigma": gm.sigma, "tau_c": gm.tau_c, "beta": gm.beta},
    }
    if axis.absent:
        out["absent"] = dict(axis.absent)
    if extras:
        out.update(extras)
    return out


def noise_to_dict(
    noise: UnitNoise,
    *,
    extras: Mapping[str, Mapping[str, Mapping[str, Any]]] | None = None,
) -> dict[str, Any]:
    """The ``imucal.noise/1`` mapping of ``noise``.

    Parameters
    ----------
    noise
        The unit's noise.
    extras
        Optional further per-axis keys: sensor -> axis -> {key: value}.
    """
    data: dict[str, Any] = {"schema": SCHEMA, "unit": noise.unit}
    if noise.source is not None:
        data["source"] = dict(noise.source)
    if noise.warnings:
        data["warnings"] = list(noise.warnings)
    for name in SENSORS:
        sensor = noise.gyroscope if name == "gyroscope" else noise.accelerometer
        if sensor is None:
            continue
        sensor_extras = (extras or {}).get(name, {})
        data[name] = {axis: axis_to_dict(sensor[axis], sensor_extras.get(axis)) for axis in AXES}
    return data


def write_noise(
    path: Path,
    noise: UnitNoise,
    *,
    extras: Mapping[str, Mapping[str, Mapping[str, Any]]] | None = None,
    header: str | None = None,
    force: bool = False,
) -> None:
    """Write ``noise`` as an ``imucal.noise/1`` file, atomically.

    Parameters
    ----------
    path
        Output file.
    noise
        The unit's noise parameters.
    extras
        Further per-axis keys: sensor -> axis -> {key: value}.
    header
        Optional comment block at the top of the file.
    force
        Overwrite an existing file.
    """
    write_yaml(Path(path), noise_to_dict(noise, extras=extras), force=force, header=header)
