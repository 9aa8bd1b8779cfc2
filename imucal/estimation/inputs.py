"""The filter's inputs from files: calibrated logs, alignments and noise per unit.

``run_filter`` takes one :class:`~imucal.estimation.run.UnitInput` per unit on a common
time base. This module builds them from the mechanism's logs, its optional calibration
file (SPEC §4) and its optional noise files (SPEC §3):

- **Calibration.** Each sensor is corrected as ``calibrated = M @ (raw - bias)``. A unit
  without a calibration entry is used as read (the log must then be in m/s² and rad/s,
  not raw counts), and a note says so.
- **Alignment.** ``UnitInput.alignment`` is A_1n, unit n's frame -> the body's first
  unit's frame. It is taken from the calibration's ``alignments`` between units of the
  same body (composing A_mn along a chain, and inverting a pair given the other way
  round, when needed); the identity, with a note, when no alignment links a unit to its
  body's first unit.
- **Noise.** Continuous-time per axis: white noise density N, the Gauss-Markov bias
  (σ, β) and the random walk K from the noise file of the unit. A bias term absent
  from the file's model (``absent:``) that the curve **rules out** is zero, with a note;
  one marked **not identified** (the noise model does not describe the curve, so the
  data do not rule the term out: :func:`not_identified`) takes the default of the
  paper's hardware class (:data:`DEFAULT_ACCEL_NOISE`, :data:`DEFAULT_GYRO_NOISE`), as a
  term the file lacks and a unit without a noise file do; ``defaulted`` lists each with
  the reason.
- **Time base.** The logs of one mechanism must share their timestamps: the same number
  of samples and stamps that agree within ``time_tolerance_ns`` (exactly by default).
  Nothing is interpolated; a mismatch is an error naming the unit, the sample and time.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from imucal.calibration.files import CalibrationFile, read_calibration
from imucal.constants import MAX_CONSTRAINT_UPDATE_EVERY
from imucal.errors import LogError, MechanismError, SchemaError
from imucal.estimation.run import FilterSettings, SensorNoiseParams, UnitInput
from imucal.io.logs import ImuLog
from imucal.io.readers import read_log
from imucal.io.yamlfile import Section, read_yaml
from imucal.kinematics.mechanism import Mechanism
from imucal.noise.files import AxisNoise, UnitNoise, read_noise, read_noise_folder

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

_G = 9.80665  # m/s², standard gravity (datasheet values below are in g)
_DEG = math.pi / 180.0
AXES = ("x", "y", "z")


@dataclass(frozen=True)
class NoiseDefaults:
    """Default continuous-time noise of one sensor kind, per axis (x, y, z).

    Attributes
    ----------
    white_noise_density
        Shape (3,), unit/√Hz.
    gm_sigma
        Shape (3,), unit, stationary σ of the Gauss-Markov bias.
    gm_tau_c_s
        Shape (3,), s, its correlation time.
    random_walk
        Shape (3,), unit/s/√Hz.
    description
        Where the numbers come from.
    """

    white_noise_density: tuple[float, float, float]
    gm_sigma: tuple[float, float, float]
    gm_tau_c_s: tuple[float, float, float]
    random_walk: tuple[float, float, float]
    description: str


#: The paper's accelerometer (ADXL335, ±3 g): datasheet noise density 150 µg/√Hz on x, y
#: and 300 µg/√Hz on z; a Gauss-Markov bias of 2 mg with τc = 300 s as a typical MEMS
#: bias of this class; no separate random walk (the Gauss-Markov term carries the drift).
DEFAULT_ACCEL_NOISE = NoiseDefaults(
    white_noise_density=(150e-6 * _G, 150e-6 * _G, 300e-6 * _G),
    gm_sigma=(2e-3 * _G,) * 3,
    gm_tau_c_s=(300.0,) * 3,
    random_walk=(0.0,) * 3,
    description="ADXL335 class (150/150/300 ug/sqrt(Hz), GM 2 mg, tau_c 300 s)",
)

#: The paper's gyroscopes (LPR510AL / LY510ALH, ±400 °/s): datasheet rate noise density
#: 0.017 °/s/√Hz; a Gauss-Markov bias of 0.01 °/s with τc = 200 s and a rate random walk
#: of 1e-5 rad/s²/√Hz as typical for the class.
DEFAULT_GYRO_NOISE = NoiseDefaults(
    white_noise_density=(0.017 * _DEG,) * 3,
    gm_sigma=(0.01 * _DEG,) * 3,
    gm_tau_c_s=(200.0,) * 3,
    random_walk=(1e-5,) * 3,
    description="LY510ALH/LPR510AL class (0.017 deg/s/sqrt(Hz), GM 0.01 deg/s, tau_c 200 s)",
)


#: What follows a term in ``FilterInputs.defaulted`` when the noise file marks it not
#: identified (the datasheet default is used in its place).
NOT_IDENTIFIED_NOTE = (
    "not identified in the noise file: its model does not describe the Allan curve, so "
    "the data do not rule the term out; the datasheet default is used"
)

#: The prefix ``imucal allan`` puts before the reason of an absent Gauss-Markov term.
_GM_PREFIX = "no Gauss-Markov signature:"


def not_identified(reason: str) -> bool:
    """Whether an ``absent:`` reason of a noise file says the term is not identified.

    ``imucal allan`` (``imucal.noise.model``) writes a left-out term's reason as
    "ruled out as a separate term: ..." when the model describes the Allan curve (the
    curve bounds the term: zero is what the data say) and "not identified ...: the model
    does not describe the curve ..." when it does not (the data do not rule the term
    out); an absent Gauss-Markov term's reason has "no Gauss-Markov signature: " before
    it. Any other reason (one written by hand) is taken as the file's statement that the
    term is absent.

    Parameters
    ----------
    reason
        The text under the axis' ``absent:`` key for the term.

    Returns
    -------
    bool
        True when the reason (after that prefix) starts with "not identified".
    """
    text = reason.strip()
    if text.startswith(_GM_PREFIX):
        text = text[len(_GM_PREFIX) :].strip()
    return text.lower().startswith("not identified")


@dataclass(frozen=True)
class FilterInputs:
    """Everything ``run_filter`` needs besides the mechanism and the settings.

    Attributes
    ----------
    units
        Unit -> :class:`UnitInput` (calibrated data, noise, alignment), body order.
    t_ns
        Shape (K,), int64 ns, the common time base (the first unit's timestamps).
    notes
        Human-readable notes on what was assumed (uncalibrated units, identity
        alignments, time-base tolerance used, ...).
    defaulted
        Unit -> list of the noise terms that took defaults, e.g.
        ``["accelerometer.white_noise_density.x", ...]``; a term the file marks not
        identified is followed by the reason, ``"gyroscope.random_walk.x (not identified
        in the noise file: ...)"`` (:data:`NOT_IDENTIFIED_NOTE`); empty lists are omitted.
    """

    units: dict[str, UnitInput]
    t_ns: IntArray
    notes: list[str] = field(default_factory=list)
    defaulted: dict[str, list[str]] = field(default_factory=dict)


def load_inputs(
    mechanism: Mechanism,
    *,
    time_tolerance_ns: int = 0,
    noise_defaults: tuple[NoiseDefaults, NoiseDefaults] = (
        DEFAULT_ACCEL_NOISE,
        DEFAULT_GYRO_NOISE,
    ),
    assume_units: bool = False,
) -> FilterInputs:
    """Read the mechanism's logs, calibration and noise files and build the inputs.

    Parameters
    ----------
    mechanism
        The validated mechanism (its paths are already resolved).
    time_tolerance_ns
        Largest accepted difference, ns, between a unit's timestamps and the first
        unit's (0: they must be identical).
    noise_defaults
        (accelerometer, gyroscope) defaults for terms the noise files lack.
    assume_units
        Do not refuse a log whose values contradict their units (``--assume-units``):
        the problems become notes.

    Raises
    ------
    LogError, SchemaError, MechanismError
        A log, calibration or noise file that cannot be read or used.
    """
    logs = {unit: read_log(mechanism.logs[unit], unit=unit) for unit in mechanism.units()}
    from imucal.io.validation import require_plausible_units

    unit_notes: list[str] = []
    for log in logs.values():
        # values that contradict their units: stop here (or note it, with assume_units)
        unit_notes += require_plausible_units(log, assume_units=assume_units)
    calibration = None if mechanism.calibration is None else read_calibration(mechanism.calibration)
    noise, noise_notes = _read_noise(mechanism)
    built = build_inputs(
        mechanism,
        logs,
        calibration=calibration,
        noise=noise,
        time_tolerance_ns=time_tolerance_ns,
        noise_defaults=noise_defaults,
    )
    built.notes[:0] = [*unit_notes, *noise_notes]
    return built


def _read_noise(mechanism: Mechanism) -> tuple[dict[str, UnitNoise], list[str]]:
    notes: list[str] = []
    if mechanism.noise_files:
        return {u: read_noise(p) for u, p in mechanism.noise_files.items()}, notes
    if mechanism.noise is None:
        return {}, notes
    if mechanism.noise.is_file():
        single = read_noise(mechanism.noise)
        notes.append(
            f"noise: the single file {mechanism.noise} (unit {single.unit!r}) is used for "
            "every unit"
        )
        return {unit: single for unit in mechanism.units()}, notes
    found = read_noise_folder(mechanism.noise)
    extra = sorted(set(found) - set(mechanism.units()))
    if extra:
        notes.append(f"noise: files for units not in the mechanism ignored: {', '.join(extra)}")
    return {u: n for u, n in found.items() if u in mechanism.units()}, notes


def build_inputs(
    mechanism: Mechanism,
    logs: Mapping[str, ImuLog],
    *,
    calibration: CalibrationFile | None = None,
    noise: Mapping[str, UnitNoise] | None = None,
    time_tolerance_ns: int = 0,
    noise_defaults: tuple[NoiseDefaults, NoiseDefaults] = (
        DEFAULT_ACCEL_NOISE,
        DEFAULT_GYRO_NOISE,
    ),
) -> FilterInputs:
    """Build the filter inputs from logs already in memory (no file access).

    Parameters
    ----------
    mechanism
        The mechanism.
    logs
        Unit -> log, one for every unit of the mechanism.
    calibration
        Calibration (sensor corrections and alignments), or ``None``.
    noise
        Unit -> noise; units missing here take the defaults.
    time_tolerance_ns
        See :func:`load_inputs`.
    noise_defaults
        See :func:`load_inputs`.

    Raises
    ------
    MechanismError
        A unit without a log, or a body without any gyroscope.
    LogError
        Timestamps that differ between units, or raw counts without a calibration.
    """
    if time_tolerance_ns < 0:
        raise ValueError("time_tolerance_ns must be non-negative")
    units = mechanism.units()
    for unit in units:
        if unit not in logs:
            raise MechanismError("no log for this unit", path=mechanism.source, key=f"logs.{unit}")
    notes: list[str] = []
    t_ns = _common_time_base(units, logs, time_tolerance_ns, notes)
    for body in mechanism.bodies.values():
        if not any(logs[u].gyro is not None for u in body.units):
            raise MechanismError(
                "no unit on this body has a gyroscope (the body's rate needs one)",
                path=mechanism.source,
                key=f"bodies.{body.name}.units",
            )
    alignments = _alignments(mechanism, calibration, notes)
    accel_defaults, gyro_defaults = noise_defaults
    noise = {} if noise is None else noise
    out: dict[str, UnitInput] = {}
    defaulted: dict[str, list[str]] = {}
    zeroed: dict[str, list[str]] = {}
    for unit in units:
        log = logs[unit]
        accel, gyro = _calibrated(log, calibration, notes)
        unit_noise = noise.get(unit)
        missing: list[str] = []
        absent: list[str] = []
        if unit_noise is None:
            missing.append("all terms (no noise file)")
        accel_noise = _noise_params(
            None if unit_noise is None else unit_noise.accelerometer,
            accel_defaults,
            "accelerometer",
            missing if unit_noise is not None else None,
            absent,
        )
        gyro_noise = None
        if gyro is not None:
            gyro_axes = None if unit_noise is None else unit_noise.gyroscope
            if unit_noise is not None and gyro_axes is None:
                missing.append("gyroscope (noise file has none)")
            gyro_noise = _noise_params(
                gyro_axes,
                gyro_defaults,
                "gyroscope",
                missing if gyro_axes is not None else None,
                absent,
            )
        if missing:
            defaulted[unit] = missing
        if absent:
            zeroed[unit] = absent
        out[unit] = UnitInput(
            accel_m_s2=accel,
            gyro_rad_s=gyro,
            accel_noise=accel_noise,
            gyro_noise=gyro_noise,
            alignment=alignments[unit],
        )
    if zeroed:
        notes.append(
            "noise: bias terms absent from the noise files' models (ruled out, see each "
            "file's absent:) are taken as zero: "
            + "; ".join(f"{unit} {', '.join(terms)}" for unit, terms in zeroed.items())
        )
    if defaulted:
        notes.append(
            "noise defaults: accelerometer "
            f"{accel_defaults.description}; gyroscope {gyro_defaults.description}"
        )
    return FilterInputs(units=out, t_ns=t_ns, notes=notes, defaulted=defaulted)


def _common_time_base(
    units: list[str], logs: Mapping[str, ImuLog], tolerance_ns: int, notes: list[str]
) -> IntArray:
    first = units[0]
    t0 = logs[first].t_ns
    worst = 0
    for unit in units[1:]:
        t = logs[unit].t_ns
        n = min(t.size, t0.size)
        diff = np.abs(t[:n] - t0[:n])
        bad = np.flatnonzero(diff > tolerance_ns)
        if bad.size:
            i = int(bad[0])
            source = logs[unit].source
            is_csv = source is not None and ".csv" in source.name.lower()
            raise LogError(
                f"timestamps differ from those of unit {first!r} at sample {i}: "
                f"{int(t[i])} ns against {int(t0[i])} ns "
                f"(|difference| {int(diff[i])} ns > tolerance {tolerance_ns} ns); the logs of "
                "a mechanism must share their time base (nothing is interpolated)",
                path=source,
                line=i + 2 if is_csv else None,
            )
        if t.size != t0.size:
            longer, shorter = (unit, first) if t.size > t0.size else (first, unit)
            end = int(logs[shorter].t_ns[-1])
            raise LogError(
                f"unit {unit!r} has {t.size} samples and unit {first!r} {t0.size}: "
                f"{shorter!r} ends at {end} ns while {longer!r} goes on to "
                f"{int(logs[longer].t_ns[-1])} ns; trim the logs to a common time span",
                path=logs[unit].source,
            )
        worst = max(worst, int(diff.max()) if diff.size else 0)
    if worst:
        notes.append(
            f"timestamps differ between units by up to {worst} ns (tolerance "
            f"{tolerance_ns} ns); unit {first!r}'s timestamps are the time base"
        )
    return t0.copy()


def _calibrated(
    log: ImuLog, calibration: CalibrationFile | None, notes: list[str]
) -> tuple[FloatArray, FloatArray | None]:
    entry = None if calibration is None else calibration.units.get(log.unit)
    accel_corr = None if entry is None else entry.accelerometer
    gyro_corr = None if entry is None else entry.gyroscope
    if accel_corr is None:
        if log.accel_unit == "counts":
            raise LogError(
                f"unit {log.unit!r}: accelerometer in raw counts and no accelerometer "
                "calibration for it in the calibration file",
                path=log.source,
            )
        accel = np.array(log.accel, dtype=np.float64)
        notes.append(f"{log.unit}: accelerometer not calibrated (used as read, m/s^2)")
    else:
        accel = accel_corr.apply(log.accel)
    gyro: FloatArray | None = None
    if log.gyro is not None:
        if gyro_corr is None:
            if log.gyro_unit == "counts":
                raise LogError(
                    f"unit {log.unit!r}: gyroscope in raw counts and no gyroscope calibration "
                    "for it in the calibration file",
                    path=log.source,
                )
            gyro = np.array(log.gyro, dtype=np.float64)
            notes.append(f"{log.unit}: gyroscope not calibrated (used as read, rad/s)")
        else:
            gyro = gyro_corr.apply(log.gyro)
    return accel, gyro


def _alignments(
    mechanism: Mechanism, calibration: CalibrationFile | None, notes: list[str]
) -> dict[str, FloatArray]:
    """A_1n per unit: unit frame -> its body's first unit's frame."""
    out: dict[str, FloatArray] = {}
    for body in mechanism.bodies.values():
        first = body.units[0]
        out[first] = np.eye(3)
        if len(body.units) == 1:
            continue
        # Edges m -> n carrying A_mn (vector in n's frame to m's), both directions.
        edges: dict[str, list[tuple[str, FloatArray]]] = {u: [] for u in body.units}
        if calibration is not None:
            for a in calibration.alignments:
                if a.reference in edges and a.unit in edges and a.reference != a.unit:
                    edges[a.reference].append((a.unit, np.asarray(a.matrix, dtype=np.float64)))
                    edges[a.unit].append(
                        (a.reference, np.asarray(np.linalg.inv(a.matrix), dtype=np.float64))
                    )
        # Breadth-first from the first unit: A_1n = A_1m @ A_mn.
        found: dict[str, FloatArray] = {first: np.eye(3)}
        frontier = [first]
        while frontier:
            nxt: list[str] = []
            for m in frontier:
                for n, a_mn in edges[m]:
                    if n not in found:
                        found[n] = found[m] @ a_mn
                        nxt.append(n)
            frontier = nxt
        for unit in body.units[1:]:
            if unit in found:
                out[unit] = found[unit]
            else:
                out[unit] = np.eye(3)
                notes.append(
                    f"{unit}: no alignment to {first!r} (body {body.name!r}) in the "
                    "calibration; A_1n = identity assumed"
                )
    return out


def _noise_params(
    axes: Mapping[str, AxisNoise] | None,
    defaults: NoiseDefaults,
    sensor: str,
    missing: list[str] | None,
    zeroed: list[str] | None = None,
) -> SensorNoiseParams:
    """Per-axis continuous noise from the file's axes, defaults for what it lacks.

    A bias term (Gauss-Markov, random walk) absent from the file's model (``null`` with a
    reason under ``absent:``, as ``imucal allan`` writes) is taken as zero when the file
    rules it out (the curve bounds it; a datasheet value there would be an invented
    number): ``zeroed`` collects those as ``"<sensor>.<term>.<axis>"``. One the file marks
    not identified (:func:`not_identified`: the model does not describe the curve, so
    zero would be an optimistic guess) takes the default like a term the file lacks;
    ``missing`` collects it with :data:`NOT_IDENTIFIED_NOTE`. A term the file simply
    lacks, and a white noise density of ``null`` (the filter needs one), take the
    default; ``missing`` collects those (``None`` when the whole sensor is defaulted,
    reported once by the caller).
    """
    white = np.array(defaults.white_noise_density, dtype=np.float64)
    sigma = np.array(defaults.gm_sigma, dtype=np.float64)
    beta = 1.0 / np.array(defaults.gm_tau_c_s, dtype=np.float64)
    walk = np.array(defaults.random_walk, dtype=np.float64)
    if axes is not None:
        assert missing is not None
        zeroed = [] if zeroed is None else zeroed
        for i, name in enumerate(AXES):
            axis = axes[name]
            if axis.white_noise_density is None:
                missing.append(f"{sensor}.white_noise_density.{name}")
            else:
                white[i] = axis.white_noise_density
            term = f"{sensor}.gauss_markov.{name}"
            if axis.gauss_markov is not None:
                sigma[i] = axis.gauss_markov.sigma
                beta[i] = axis.gauss_markov.beta
            elif "gauss_markov" in axis.absent:
                if not_identified(axis.absent["gauss_markov"]):
                    missing.append(f"{term} ({NOT_IDENTIFIED_NOTE})")
                else:
                    sigma[i], beta[i] = 0.0, 0.0
                    zeroed.append(term)
            else:
                missing.append(term)
            term = f"{sensor}.random_walk.{name}"
            if axis.random_walk is not None:
                walk[i] = axis.random_walk
            elif "random_walk" in axis.absent:
                if not_identified(axis.absent["random_walk"]):
                    missing.append(f"{term} ({NOT_IDENTIFIED_NOTE})")
                else:
                    walk[i] = 0.0
                    zeroed.append(term)
            else:
                missing.append(term)
    return SensorNoiseParams(
        white_noise_density=white, gm_sigma=sigma, gm_beta=beta, random_walk=walk
    )


def describe_noise_source(mechanism: Mechanism) -> str:
    """Where the noise came from, for the summary (a path, a mapping, or 'defaults')."""
    if mechanism.noise_files:
        return ", ".join(f"{u}: {p}" for u, p in mechanism.noise_files.items())
    if mechanism.noise is not None:
        return str(mechanism.noise)
    return "defaults (no noise: key in the mechanism)"


def relative_to(path: Path | None, base: Path | None) -> str | None:
    """``path`` relative to ``base`` when it lies under it, else as given (for summaries)."""
    if path is None:
        return None
    if base is not None:
        try:
            return str(path.relative_to(base))
        except ValueError:
            pass
    return str(path)


def _keys(section: Section) -> list[str]:
    return section.keys()


#: Aliases accepted in a mechanism's ``filter:`` section: name -> (field, factor).
FILTER_ALIASES: dict[str, tuple[str, float]] = {
    "sigma_orientation_deg": ("sigma_orientation_rad", math.pi / 180.0),
    "sigma_initial_tilt_deg": ("sigma_initial_tilt_rad", math.pi / 180.0),
}


def filter_settings(
    section: Mapping[str, Any],
    overrides: Mapping[str, Any] | None = None,
    *,
    path: Path | None = None,
) -> FilterSettings:
    """:class:`FilterSettings` from a mechanism's ``filter:`` section and overrides.

    Keys are the field names of :class:`FilterSettings` (``adaptive``,
    ``sigma_joint_position_m``, ...), plus the aliases in :data:`FILTER_ALIASES` (degrees
    for the orientation deviations). ``overrides`` (e.g. command options; ``None``
    values are skipped) win over the section.

    Raises
    ------
    SchemaError
        An unknown key or a value of the wrong type, named ``filter.<key>``.
    """
    defaults = FilterSettings()
    kinds = {f.name: type(getattr(defaults, f.name)) for f in fields(FilterSettings)}
    sec = Section(section, path, "filter")
    values: dict[str, Any] = {}
    for key in _keys(sec):
        name, factor = FILTER_ALIASES.get(key, (key, 1.0))
        if name not in kinds:
            allowed = ", ".join([*kinds, *FILTER_ALIASES])
            raise sec.error(key, f"unknown filter option; expected one of {allowed}")
        kind = kinds[name]
        raw = sec.get(key)
        if kind is bool:
            if not isinstance(raw, bool):
                raise sec.error(key, f"expected true or false, got {raw!r}")
            values[name] = raw
        elif kind in (int, float):
            number = sec.number(key)
            if number < 0:
                raise sec.error(key, f"expected a non-negative number, got {raw!r}")
            if number > 1e9:  # far beyond any setting; larger ones overflow the filter
                raise sec.error(key, f"implausibly large ({number:g} > 1e+09)")
            if kind is int and (number != int(number) or number < 1):
                raise sec.error(key, f"expected a whole number >= 1, got {raw!r}")
            if name == "constraint_update_every" and number > MAX_CONSTRAINT_UPDATE_EVERY:
                raise sec.error(
                    key, f"expected at most {MAX_CONSTRAINT_UPDATE_EVERY} samples, got {raw!r}"
                )
            values[name] = kind(number * factor) if kind is float else int(number)
        else:
            values[name] = sec.string(key)
    for name, value in (overrides or {}).items():
        if value is None:
            continue
        if name not in kinds:
            raise ValueError(f"unknown filter setting {name!r}")
        values[name] = value
    return replace(defaults, **values)


def settings_to_dict(settings: FilterSettings) -> dict[str, Any]:
    """Plain mapping of the settings for ``summary.yaml`` (degrees added for people)."""
    out: dict[str, Any] = {f.name: getattr(settings, f.name) for f in fields(settings)}
    out["sigma_orientation_deg"] = math.degrees(settings.sigma_orientation_rad)
    return out


def read_true_vectors(path: Path) -> dict[str, dict[str, FloatArray]]:
    """Known (true or measured) joint vectors: joint -> unit -> (3,) m, unit frame.

    Accepts a YAML file with a top-level ``vectors:`` mapping (``truth.yaml`` of
    ``imucal simulate pendulum``) or an ``imucal.mechanism/1`` file (its
    ``joints.<joint>.vectors``).

    Raises
    ------
    SchemaError
        Neither layout, or a vector that is not 3 numbers (naming the key).
    """
    path = Path(path)
    data = read_yaml(path)
    top = Section(data, path)
    out: dict[str, dict[str, FloatArray]] = {}
    if top.has("vectors"):
        vectors = top.section("vectors")
        assert vectors is not None
        for joint in _keys(vectors):
            sub = vectors.section(joint)
            assert sub is not None
            out[joint] = {unit: sub.vector(unit) for unit in _keys(sub)}
        return out
    if top.has("joints"):
        joints = top.section("joints")
        assert joints is not None
        for joint in _keys(joints):
            sub = joints.section(joint)
            assert sub is not None
            vec = sub.section("vectors")
            assert vec is not None
            out[joint] = {unit: vec.vector(unit) for unit in _keys(vec)}
        return out
    raise SchemaError(
        "expected a 'vectors:' mapping (joint -> unit -> [x, y, z]) or a mechanism file's "
        "'joints:'",
        path=path,
    )
