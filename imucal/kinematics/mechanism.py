"""The mechanism model of ``imucal estimate``: rigid bodies, units and joints (SPEC §5).

A mechanism is a tree of rigid bodies attached to the ground through joints. Every body
carries one or more inertial units; every joint connects a parent (``ground`` or a body)
to a child body. The file ``imucal.mechanism/1`` is validated completely on load, and
every error names the key that is wrong (``joints.elbow.vectors.imu3: missing``).

Conventions (the paper's, §2):

- The reference frame n is the frame of the ``gravity`` vector. Joints whose parent is
  ``ground`` are fixed at the origin of n (the paper puts the origin at the first joint).
- ``offsets`` of a body give the position of each further unit relative to the body's
  first unit, in the first unit's frame (the paper's ū_{1,1n}); the first unit's offset
  is zero.
- ``vectors`` of a joint give, for every unit on the joint's parent and child bodies, the
  vector from the unit to the joint centre, in that unit's frame (the paper's ū_m^{l,i}).
  These are initial estimates; the filter may refine them.
- ``axis`` of a revolute joint is a unit vector in n at the initial pose.
- ``initial_orientation`` is the body-to-reference quaternion (w, x, y, z) of the body's
  first unit's frame at the first sample; absent means aligned with n.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, cast

import numpy as np
import numpy.typing as npt

from imucal.errors import MechanismError
from imucal.io.yamlfile import Section, read_yaml
from imucal.names import NAME_RULE, is_valid_name
from imucal.names import short_repr as _r

FloatArray = npt.NDArray[np.float64]

SCHEMA = "imucal.mechanism/1"
GROUND = "ground"
JOINT_TYPES: tuple[str, ...] = ("revolute", "spherical", "fixed")
JointType = Literal["revolute", "spherical", "fixed"]

#: Top-level keys of an ``imucal.mechanism/1`` file. ``name`` and ``description`` are
#: free text for people; everything else is listed in SPEC §5.
TOP_LEVEL_KEYS: tuple[str, ...] = (
    "schema",
    "name",
    "description",
    "gravity",
    "bodies",
    "joints",
    "logs",
    "reference",
    "noise",
    "calibration",
    "filter",
    "identify",
)
BODY_KEYS: tuple[str, ...] = ("units", "offsets", "initial_orientation")
JOINT_KEYS: tuple[str, ...] = ("type", "parent", "child", "axis", "vectors")

#: Names of bodies, units and joints: they become CSV column names (``imu0.r_x [m]``).
#: Kept for callers; the rule itself is :func:`imucal.names.is_valid_name`.
NAME_PATTERN = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.\-]{0,63}")

#: Tolerance on the norm of a given quaternion (it is normalised when within it).
QUATERNION_NORM_TOLERANCE = 1e-3


#: Accepted magnitude of the mechanism's gravity, m/s²: Earth's is 9.78–9.83 at the
#: surface; a vector in g (1) or ft/s² (32.2) is refused, not silently used.
GRAVITY_RANGE_M_S2 = (9.0, 10.5)


@dataclass(frozen=True)
class Body:
    """A rigid body and the inertial units fixed on it.

    Attributes
    ----------
    name
        Body name (the key under ``bodies:``).
    units
        Unit names in file order; the first unit's frame is the body frame.
    offsets_m
        Unit -> shape (3,) position relative to the first unit, m, in the first unit's
        frame (ū_{1,1n}); the first unit maps to zeros.
    initial_orientation
        Shape (4,) unit quaternion (w, x, y, z), body (first unit) to reference frame at
        the first sample, or ``None`` for aligned with the reference frame.
    """

    name: str
    units: tuple[str, ...]
    offsets_m: dict[str, FloatArray]
    initial_orientation: FloatArray | None


@dataclass(frozen=True)
class Joint:
    """A joint between a parent (``ground`` or a body) and a child body.

    Attributes
    ----------
    name
        Joint name (the key under ``joints:``; the reference CSV's column name).
    type
        ``"revolute"`` (one rotational degree of freedom about ``axis``), ``"spherical"``
        (three rotational degrees of freedom) or ``"fixed"`` (none).
    parent
        ``"ground"`` or a body name.
    child
        A body name.
    axis
        Shape (3,) unit vector in the reference frame at the initial pose (revolute
        joints), else ``None``.
    vectors_m
        Unit -> shape (3,) initial estimate of the vector from the unit to the joint
        centre, m, in the unit's frame; one entry per unit of the parent (unless ground)
        and child bodies.
    """

    name: str
    type: JointType
    parent: str
    child: str
    axis: FloatArray | None
    vectors_m: dict[str, FloatArray]


@dataclass(frozen=True)
class Mechanism:
    """A validated ``imucal.mechanism/1`` description.

    Attributes
    ----------
    gravity_m_s2
        Shape (3,), gravity in the reference frame, m/s².
    bodies
        Body name -> :class:`Body`, ordered from the ground outwards (a parent before
        its children; siblings in joint file order).
    joints
        Joint name -> :class:`Joint`, in file order.
    logs
        Unit -> resolved log path.
    reference
        Resolved path of the joint-angle reference CSV (SPEC §2), or ``None``.
    noise
        Resolved path of a noise file or a folder of noise files, or ``None`` (also
        ``None`` when ``noise:`` maps units to files, see ``noise_files``).
    calibration
        Resolved path of the calibration file (SPEC §4), or ``None``.
    filter
        The raw ``filter:`` section (validated by the estimate command), or ``{}``.
    source
        The file the mechanism was read from, or ``None``.
    noise_files
        Unit -> resolved noise file when ``noise:`` is a mapping, else empty.
    identify
        The raw ``identify:`` section written by ``imucal identify`` (the σ and
        excitation of the identified geometry, for people and the report), or ``{}``.
    """

    gravity_m_s2: FloatArray
    bodies: dict[str, Body]
    joints: dict[str, Joint]
    logs: dict[str, Path]
    reference: Path | None
    noise: Path | None
    calibration: Path | None
    filter: dict[str, Any]
    source: Path | None
    noise_files: dict[str, Path] = field(default_factory=dict)
    identify: dict[str, Any] = field(default_factory=dict)

    def units(self) -> list[str]:
        """All unit names, body by body in body order, each body's units in file order."""
        return [unit for body in self.bodies.values() for unit in body.units]

    def body_of(self, unit: str) -> str:
        """The name of the body that carries ``unit``.

        Raises
        ------
        KeyError
            If no body carries ``unit``.
        """
        for body in self.bodies.values():
            if unit in body.units:
                return body.name
        raise KeyError(unit)

    def parent_joint(self, body: str) -> Joint:
        """The joint whose child is ``body`` (every body has exactly one)."""
        for joint in self.joints.values():
            if joint.child == body:
                return joint
        raise KeyError(body)

    def joints_of(self, body: str) -> list[Joint]:
        """The joints that ``body`` takes part in (as parent or child), in file order."""
        return [j for j in self.joints.values() if body in (j.parent, j.child)]


def load_mechanism(path: Path) -> Mechanism:
    """Read and validate an ``imucal.mechanism/1`` file.

    Relative paths inside it (logs, reference, noise, calibration) are resolved against
    the file's folder.

    Parameters
    ----------
    path
        The mechanism YAML.

    Raises
    ------
    SchemaError
        Missing file, invalid YAML, wrong schema, missing or ill-typed keys.
    MechanismError
        An inconsistent mechanism (unknown unit, unconnected body, cycle, ...).
    """
    path = Path(path)
    data = read_yaml(path, schema=SCHEMA)
    return parse_mechanism(data, path=path, base_dir=path.parent)


def load_sketch(path: Path) -> Mechanism:
    """Read a mechanism *sketch*: an ``imucal.mechanism/1`` file whose axes and vectors
    may be missing (the input of ``imucal identify``).

    A revolute joint without ``axis`` has ``Joint.axis = None``; ``Joint.vectors_m``
    holds only the vectors that are given (rough guesses). Everything else is validated
    as by :func:`load_mechanism`.

    Raises
    ------
    SchemaError, MechanismError
        As :func:`load_mechanism`.
    """
    path = Path(path)
    data = read_yaml(path, schema=SCHEMA)
    return parse_mechanism(data, path=path, base_dir=path.parent, require_geometry=False)


def missing_geometry(mechanism: Mechanism) -> list[str]:
    """Keys a sketch lacks to be a complete mechanism (``joints.base.axis``, ...)."""
    missing: list[str] = []
    for joint in mechanism.joints.values():
        if joint.type == "revolute" and joint.axis is None:
            missing.append(f"joints.{joint.name}.axis")
        units = list(mechanism.bodies[joint.child].units)
        if joint.parent != GROUND:
            units = list(mechanism.bodies[joint.parent].units) + units
        missing += [f"joints.{joint.name}.vectors.{u}" for u in units if u not in joint.vectors_m]
    return missing


def parse_mechanism(
    data: Mapping[str, Any],
    *,
    path: Path | None = None,
    base_dir: Path | None = None,
    require_geometry: bool = True,
) -> Mechanism:
    """Validate a mechanism mapping (the content of an ``imucal.mechanism/1`` file).

    Parameters
    ----------
    data
        The mapping (a ``schema`` key is optional here; when present it is checked).
    path
        The file it came from, for messages and ``Mechanism.source``.
    base_dir
        Folder that relative paths are resolved against; default: ``path``'s folder, or
        the current directory.
    require_geometry
        ``False`` for a sketch (:func:`load_sketch`): revolute axes and joint vectors may
        be missing.

    Raises
    ------
    SchemaError, MechanismError
        As :func:`load_mechanism`.
    """
    if base_dir is None:
        base_dir = path.parent if path is not None else Path.cwd()
    top = Section(data, path)
    if top.has("schema"):
        found = str(top.get("schema"))
        kind, _, version = found.partition("/")
        if kind != "imucal.mechanism" or version.split(".")[0] != "1":
            raise top.error("schema", f"expected {SCHEMA!r}, got {_r(found)}")
    _check_keys(top, TOP_LEVEL_KEYS, "top-level key")

    gravity = top.vector("gravity")
    if not np.any(gravity):
        raise _mech(top, "gravity", "expected a non-zero vector (m/s^2, reference frame)")
    g_norm = float(np.linalg.norm(gravity / np.max(np.abs(gravity)))) * float(
        np.max(np.abs(gravity))
    )  # scaled: a hostile 1e308 component must not overflow the norm
    if not GRAVITY_RANGE_M_S2[0] <= g_norm <= GRAVITY_RANGE_M_S2[1]:
        raise _mech(
            top,
            "gravity",
            f"expected a vector of about 9.8 m/s^2 (m/s^2, reference frame; "
            f"{GRAVITY_RANGE_M_S2[0]:g} to {GRAVITY_RANGE_M_S2[1]:g} accepted), got one of "
            f"{g_norm:.6g}: a file in g or another unit?",
        )

    bodies = _parse_bodies(top)
    joints = _parse_joints(top, bodies, require_geometry)
    order = _body_order(top, bodies, joints)
    ordered = {name: bodies[name] for name in order}

    logs = _parse_logs(top, ordered, base_dir)
    reference = _optional_path(top, "reference", base_dir)
    calibration = _optional_path(top, "calibration", base_dir)
    noise, noise_files = _parse_noise(top, ordered, base_dir)
    filter_section = top.section("filter", required=False)
    filter_data = {} if filter_section is None else dict(filter_section.data)
    identify_section = top.section("identify", required=False)
    identify_data = {} if identify_section is None else dict(identify_section.data)

    return Mechanism(
        gravity_m_s2=gravity,
        bodies=ordered,
        joints=joints,
        logs=logs,
        reference=reference,
        noise=noise,
        calibration=calibration,
        filter=filter_data,
        source=path,
        noise_files=noise_files,
        identify=identify_data,
    )


# --- helpers ---------------------------------------------------------------------------


def _mech(section: Section, name: str | None, message: str) -> MechanismError:
    key = section.key if name is None else (f"{section.key}.{name}" if section.key else name)
    return MechanismError(message, path=section.path, key=key or None)


def _keys(section: Section) -> list[str]:
    return section.keys()


def _check_name(section: Section, key: str, name: str, what: str) -> None:
    if not is_valid_name(name):
        raise _mech(
            section,
            key,
            f"invalid {what} name {_r(name)}: use {NAME_RULE} (names become file "
            "and CSV column names)",
        )


def _check_keys(section: Section, allowed: tuple[str, ...], what: str) -> None:
    for key in _keys(section):
        if key not in allowed:
            raise section.error(key, f"unknown {what}; expected one of {', '.join(allowed)}")


def _name_list(section: Section, name: str) -> list[str]:
    value = section.get(name, required=True)
    if not isinstance(value, list) or not value:
        raise section.error(name, f"expected a non-empty list of unit names, got {_r(value)}")
    names: list[str] = []
    for i, item in enumerate(value):
        if not isinstance(item, str) or not item:
            raise section.error(f"{name}[{i}]", f"expected a unit name, got {_r(item)}")
        _check_name(section, f"{name}[{i}]", item, "unit")
        if item in names:
            raise _mech(section, f"{name}[{i}]", f"unit {_r(item)} is listed twice")
        names.append(item)
    return names


def _parse_bodies(top: Section) -> dict[str, Body]:
    section = top.section("bodies")
    assert section is not None
    if not section.keys():
        raise section.error(None, "expected at least one body")
    owner: dict[str, str] = {}
    bodies: dict[str, Body] = {}
    for name in _keys(section):
        if name == GROUND:
            raise _mech(section, name, f"{GROUND!r} is reserved for the fixed environment")
        _check_name(section, name, name, "body")
        body = section.section(name)
        assert body is not None
        _check_keys(body, BODY_KEYS, "body key")
        units = _name_list(body, "units")
        for i, unit in enumerate(units):
            if unit in owner:
                raise _mech(
                    body, f"units[{i}]", f"unit {unit!r} is already on body {owner[unit]!r}"
                )
            owner[unit] = name
        offsets = _parse_offsets(body, units)
        quaternion = None
        if body.has("initial_orientation"):
            quaternion = _quaternion(body, "initial_orientation")
        bodies[name] = Body(
            name=name, units=tuple(units), offsets_m=offsets, initial_orientation=quaternion
        )
    return bodies


def _parse_offsets(body: Section, units: list[str]) -> dict[str, FloatArray]:
    offsets: dict[str, FloatArray] = {units[0]: np.zeros(3)}
    section = body.section("offsets", required=len(units) > 1)
    given = {} if section is None else {k: section for k in _keys(section)}
    for key, sec in given.items():
        if key not in units:
            raise _mech(sec, key, f"unit {_r(key)} is not on this body (units: {', '.join(units)})")
        vector = sec.vector(key)
        if key == units[0]:
            if np.any(vector != 0.0):
                raise _mech(
                    sec, key, "the first unit defines the body frame; its offset must be zero"
                )
            continue
        offsets[key] = vector
    for unit in units[1:]:
        if unit not in given:
            if section is None:
                raise body.error("offsets", f"missing offset of unit {unit!r}")
            raise section.error(unit, "missing; every further unit needs its offset (m)")
    return {unit: offsets[unit] for unit in units}


def _quaternion(section: Section, name: str) -> FloatArray:
    q = section.vector(name, length=4)
    norm = float(np.linalg.norm(q))
    if abs(norm - 1.0) > QUATERNION_NORM_TOLERANCE:
        raise _mech(
            section,
            name,
            f"expected a unit quaternion [w, x, y, z], got norm {norm:.6g}",
        )
    return q / norm


def _parse_joints(
    top: Section, bodies: dict[str, Body], require_geometry: bool = True
) -> dict[str, Joint]:
    section = top.section("joints")
    assert section is not None
    if not section.keys():
        raise section.error(None, "expected at least one joint")
    joints: dict[str, Joint] = {}
    for name in _keys(section):
        _check_name(section, name, name, "joint")
        sec = section.section(name)
        assert sec is not None
        _check_keys(sec, JOINT_KEYS, "joint key")
        kind = sec.string("type")
        if kind not in JOINT_TYPES:
            raise _mech(
                sec,
                "type",
                f"unknown joint type {_r(kind)}; expected one of {', '.join(JOINT_TYPES)}",
            )
        parent = sec.string("parent")
        child = sec.string("child")
        if parent != GROUND and parent not in bodies:
            raise _mech(
                sec,
                "parent",
                f"no body {_r(parent)}; expected {GROUND!r} or one of {', '.join(bodies)}",
            )
        if child == GROUND:
            raise _mech(sec, "child", f"{GROUND!r} cannot be a child; swap parent and child")
        if child not in bodies:
            raise _mech(sec, "child", f"no body {_r(child)}; expected one of {', '.join(bodies)}")
        if child == parent:
            raise _mech(sec, "child", f"a joint cannot connect body {_r(child)} to itself")
        axis: FloatArray | None = None
        if kind == "revolute" and not require_geometry and not sec.has("axis"):
            axis = None
        elif kind == "revolute":
            if not sec.has("axis"):
                raise _mech(
                    sec,
                    "axis",
                    "missing; a revolute joint needs its axis (reference frame, initial pose)",
                )
            axis = sec.vector("axis")
            norm = float(np.linalg.norm(axis))
            if norm < 1e-9:
                raise _mech(sec, "axis", "expected a non-zero vector")
            axis = axis / norm
        elif sec.has("axis"):
            raise _mech(sec, "axis", f"a {kind} joint has no axis; remove the key")
        vectors = _parse_vectors(sec, bodies, parent, child, require_geometry)
        joints[name] = Joint(
            name=name,
            type=cast(JointType, kind),
            parent=parent,
            child=child,
            axis=axis,
            vectors_m=vectors,
        )
    return joints


def _parse_vectors(
    sec: Section, bodies: dict[str, Body], parent: str, child: str, required: bool = True
) -> dict[str, FloatArray]:
    expected: list[str] = []
    if parent != GROUND:
        expected += list(bodies[parent].units)
    expected += list(bodies[child].units)
    if not required and not sec.has("vectors"):
        return {}
    vectors = sec.section("vectors")
    assert vectors is not None
    for key in _keys(vectors):
        if key not in expected:
            on = child if parent == GROUND else f"{parent} or {child}"
            raise _mech(
                vectors,
                key,
                f"unit {_r(key)} is not on body {on}; expected vectors for {', '.join(expected)}",
            )
    out: dict[str, FloatArray] = {}
    for unit in expected:
        if not required and not vectors.has(unit):
            continue
        if not vectors.has(unit):
            raise _mech(
                vectors,
                unit,
                "missing; every unit on the joint's bodies needs its vector to the joint "
                "(m, unit frame)",
            )
        out[unit] = vectors.vector(unit)
    return out


def _body_order(top: Section, bodies: dict[str, Body], joints: dict[str, Joint]) -> list[str]:
    """Bodies from the ground outwards; checks the joints form a tree rooted at ground."""
    section = top.section("joints")
    assert section is not None
    parent_of: dict[str, str] = {}
    for joint in joints.values():
        if joint.child in parent_of:
            other = next(
                j.name for j in joints.values() if j.child == joint.child and j is not joint
            )
            raise _mech(
                section,
                f"{joint.name}.child",
                f"body {joint.child!r} is already the child of joint {other!r}; a closed "
                "loop (cycle) is not a tree",
            )
        parent_of[joint.child] = joint.parent
    for name in bodies:
        if name not in parent_of:
            raise _mech(
                top,
                f"bodies.{name}",
                "body is not connected to ground: no joint has it as child",
            )
        seen = [name]
        current = parent_of[name]
        while current != GROUND:
            if current in seen:
                loop = " -> ".join([*seen[seen.index(current) :], current])
                raise _mech(
                    top,
                    f"bodies.{name}",
                    f"joints form a cycle ({loop}); the body is not connected to ground",
                )
            seen.append(current)
            if current not in parent_of:
                raise _mech(
                    top,
                    f"bodies.{name}",
                    f"body is not connected to ground: its ancestor {current!r} is the child "
                    "of no joint",
                )
            current = parent_of[current]
    order: list[str] = []
    frontier = [GROUND]
    while frontier:
        nxt: list[str] = []
        for parent in frontier:
            for joint in joints.values():
                if joint.parent == parent:
                    order.append(joint.child)
                    nxt.append(joint.child)
        frontier = nxt
    return order


def _parse_logs(top: Section, bodies: dict[str, Body], base_dir: Path) -> dict[str, Path]:
    section = top.section("logs")
    assert section is not None
    units = [u for b in bodies.values() for u in b.units]
    for key in _keys(section):
        if key not in units:
            raise _mech(section, key, f"unknown unit {_r(key)}: no body lists it")
    logs: dict[str, Path] = {}
    for unit in units:
        if not section.has(unit):
            raise _mech(section, unit, "missing; every unit on a body needs a log")
        logs[unit] = _resolve(section.string(unit), base_dir)
    return logs


def _optional_path(top: Section, name: str, base_dir: Path) -> Path | None:
    if not top.has(name) or top.get(name) is None:
        return None
    return _resolve(top.string(name), base_dir)


def _parse_noise(
    top: Section, bodies: dict[str, Body], base_dir: Path
) -> tuple[Path | None, dict[str, Path]]:
    value = top.get("noise")
    if value is None:
        return None, {}
    if isinstance(value, str):
        return _resolve(value, base_dir), {}
    if isinstance(value, Mapping):
        section = top.section("noise")
        assert section is not None
        units = [u for b in bodies.values() for u in b.units]
        files: dict[str, Path] = {}
        for key in _keys(section):
            if key not in units:
                raise _mech(section, key, f"unknown unit {_r(key)}: no body lists it")
            files[key] = _resolve(section.string(key), base_dir)
        return None, files
    raise top.error(
        "noise", f"expected a path (file or folder) or a mapping unit -> file, got {_r(value)}"
    )


def _resolve(value: str, base_dir: Path) -> Path:
    candidate = Path(value).expanduser()
    return candidate if candidate.is_absolute() else base_dir / candidate
