"""The complete ``imucal.mechanism/1`` mapping written by ``imucal identify``."""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from imucal.identify.results import (
    SIGMA_VECTOR_FLOOR_M,
    VECTOR_GUESS_SIGMA_KEY,
    IdentifiedJoint,
    IdentifyResult,
)
from imucal.kinematics.mechanism import Mechanism

FloatArray = npt.NDArray[np.float64]


def _vec(v: FloatArray, digits: int = 6) -> list[float]:
    return [round(float(x), digits) + 0.0 for x in v]


def _relative(path: Path, output_dir: Path) -> str:
    return os.path.relpath(path.resolve(), output_dir.resolve())


def mechanism_mapping(
    sketch_data: dict[str, Any], result: IdentifyResult, mechanism: Mechanism, output_dir: Path
) -> dict[str, Any]:
    """The complete ``imucal.mechanism/1`` mapping: the sketch with the identified
    geometry filled in.

    Written: every body's ``initial_orientation``, every revolute joint's ``axis``,
    every joint's ``vectors``; ``filter.sigma_vector_initial_m`` (the largest
    observable 1σ of u, at least 1 mm) unless the sketch sets it; and an ``identify:``
    section with the σ, excitation, unobservable parts and warnings per joint (and
    ``vector_guess_sigma_m``, the 1σ the sketch's u guesses had, m). Paths
    (logs, reference, noise, calibration) are rewritten relative to ``output_dir``, the
    folder the file will be written to.

    Parameters
    ----------
    sketch_data
        The sketch file's mapping (its keys and their order are kept).
    result
        What :func:`~imucal.identify.run.identify` found.
    mechanism
        The sketch as parsed (its paths resolved).
    output_dir
        The folder the mapping will be written to.
    """
    data: dict[str, Any] = {"schema": "imucal.mechanism/1"}
    data.update((k, v) for k, v in sketch_data.items() if k != "schema")
    _relative_paths(data, mechanism, output_dir)
    bodies = {k: dict(v) for k, v in data["bodies"].items()}
    for name, q in result.initial_orientations.items():
        bodies[name]["initial_orientation"] = _vec(q, 9)
    data["bodies"] = bodies
    joints = {k: dict(v) for k, v in data["joints"].items()}
    section: dict[str, Any] = {
        "stretch_s": [round(result.stretch_s[0], 3), round(result.stretch_s[1], 3)],
        VECTOR_GUESS_SIGMA_KEY: float(f"{result.vector_guess_sigma_m:.6g}"),
        "joints": {},
    }
    sigma_max = 0.0
    for name, ident in result.joints.items():
        if ident.axis_n is not None:
            joints[name]["axis"] = _vec(ident.axis_n, 9)
        joints[name]["vectors"] = {u: _vec(v) for u, v in ident.vectors_m.items()}
        if ident.vector_sigmas_m and ident.identified:
            sigma_max = max(sigma_max, *(float(np.max(s)) for s in ident.vector_sigmas_m.values()))
        section["joints"][name] = _joint_entry(ident)
    data["joints"] = joints
    filt = dict(data.get("filter") or {})
    if "sigma_vector_initial_m" not in filt:
        filt["sigma_vector_initial_m"] = round(max(sigma_max, SIGMA_VECTOR_FLOOR_M), 6)
    data["filter"] = filt
    if result.notes:
        section["notes"] = list(result.notes)
    if result.warnings:
        section["warnings"] = list(result.warnings)
    data["identify"] = section
    return data


def _relative_paths(data: dict[str, Any], mechanism: Mechanism, output_dir: Path) -> None:
    """Rewrite the logs, reference, calibration and noise paths of ``data`` relative to
    ``output_dir``, in place.

    Parameters
    ----------
    data
        The mapping being written.
    mechanism
        The sketch as parsed (its paths resolved).
    output_dir
        The folder the mapping will be written to.
    """
    data["logs"] = {u: _relative(p, output_dir) for u, p in mechanism.logs.items()}
    for key in ("reference", "calibration"):
        value = getattr(mechanism, key)
        if value is not None:
            data[key] = _relative(value, output_dir)
    if mechanism.noise is not None:
        data["noise"] = _relative(mechanism.noise, output_dir)
    elif mechanism.noise_files:
        data["noise"] = {u: _relative(p, output_dir) for u, p in mechanism.noise_files.items()}


def _joint_entry(ident: IdentifiedJoint) -> dict[str, Any]:
    """One joint's ``identify.joints.<joint>`` entry: what was identified, σ (deg, m),
    axes in the unit frames, excitation, angle range (deg), RMS rate (rad/s),
    residuals, unobservable parts and warnings, rounded for the file.

    Parameters
    ----------
    ident
        The joint's result.
    """
    entry: dict[str, Any] = {
        "identified": ident.identified,
        "vectors_identified": ident.vectors_identified,
    }
    if ident.vectors_at_guesses:
        entry["vectors_at_guesses"] = True
    if ident.axis_sigma_deg is not None:
        entry["axis_sigma_deg"] = round(ident.axis_sigma_deg, 4)
        entry["axis_sigmas_deg"] = {u: round(v, 4) for u, v in ident.axis_sigmas_deg.items()}
    if ident.axis_units:
        entry["axis_units"] = {u: _vec(v, 6) for u, v in ident.axis_units.items()}
    if ident.vector_sigmas_m:
        entry["vector_sigmas_m"] = {u: _vec(s, 6) for u, s in ident.vector_sigmas_m.items()}
    if ident.excitation:
        entry["excitation"] = {k: float(f"{v:.4g}") for k, v in ident.excitation.items()}
    if not math.isnan(ident.angle_range_deg):
        entry["angle_range_deg"] = round(ident.angle_range_deg, 2)
        entry["rate_rms_rad_s"] = round(ident.rate_rms_rad_s, 4)
    if ident.residual_rms:
        entry["residual_rms"] = {k: float(f"{v:.4g}") for k, v in ident.residual_rms.items()}
    if ident.unobservable:
        entry["unobservable"] = list(ident.unobservable)
    if ident.warnings:
        entry["warnings"] = list(ident.warnings)
    return entry
