"""A filter run judged against what is known: the reference angles and the true vectors.

``imucal estimate`` and ``imucal pipeline`` both evaluate a finished (or diverged) run
the same way, through :func:`evaluate_run`: errors against a reference (the paper's
Figs. 8–10), the u-vector errors over time against known vectors (Fig. 11), and the
``summary.yaml`` mapping (``docs/formats.md``).

What the errors are measured against, in order of preference, is stated in the
summary's ``errors_measured_against`` (and in every caption of the report):

1. a simulation's truth: when the mechanism file sits beside the ``truth.yaml``
   (``imucal.pendulum-truth/1``) and ``truth.csv`` of ``imucal simulate pendulum``
   (:func:`find_simulation_truth`), the exact positions, velocities, orientations and
   unquantised joint angles, and the true vectors u for the u errors;
2. the joint-angle reference (encoders, or angles from optical markers) through the
   nominal geometry (the true vectors when given, else the mechanism's), the velocities
   from a cubic Savitzky-Golay derivative of the angles over
   :data:`~imucal.kinematics.forward.DERIVATIVE_WINDOW_S`.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from imucal.errors import ImucalError, InputError
from imucal.estimation.inputs import (
    FilterInputs,
    describe_noise_source,
    read_true_vectors,
    settings_to_dict,
)
from imucal.estimation.reference import (
    ReferenceComparison,
    VectorErrors,
    compare_kinematics,
    compare_to_reference,
    vector_errors,
)
from imucal.estimation.run import EstimateResult, FilterSettings, noise_adaptation_summary
from imucal.io.reference import JointAngles, TruthKinematics, find_truth_csv, read_truth_kinematics
from imucal.io.states import build_summary
from imucal.io.yamlfile import read_yaml
from imucal.kinematics.forward import DERIVATIVE_WINDOW_S, ForwardKinematics
from imucal.kinematics.mechanism import Mechanism

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

#: Schema of the ``truth.yaml`` that ``imucal simulate pendulum`` writes.
PENDULUM_TRUTH_SCHEMA = "imucal.pendulum-truth/1"


@dataclass(frozen=True)
class SimulationTruth:
    """What a simulated run's folder knows exactly.

    Attributes
    ----------
    yaml_path, csv_path
        ``truth.yaml`` (true vectors) and ``truth.csv`` (exact kinematics).
    vectors_m
        Joint -> unit -> (3,) true u, m, unit frame.
    kinematics
        The exact kinematics on the simulation's timestamps.
    """

    yaml_path: Path
    csv_path: Path
    vectors_m: dict[str, dict[str, FloatArray]]
    kinematics: TruthKinematics

    @property
    def label(self) -> str:
        """What errors against it are measured against, for summaries and captions."""
        return (
            f"the simulation's truth ({self.csv_path.name}: exact positions, velocities, "
            "orientations and unquantised joint angles)"
        )


def find_simulation_truth(
    mechanism: Mechanism, true_vectors: Path | None = None
) -> SimulationTruth | None:
    """The truth of an ``imucal simulate pendulum`` run, if the files point at one.

    Looked for first beside ``true_vectors`` (the ``truth.yaml`` given as
    ``--true-vectors``), then beside the mechanism file: a ``truth.yaml`` whose schema is
    ``imucal.pendulum-truth/1`` with a ``truth.csv`` (or ``.csv.gz``) in the same folder.
    Returns ``None`` when neither folder holds both.

    Raises
    ------
    InputError
        Those files exist but cannot be read (naming the file).
    """
    candidates = [] if true_vectors is None else [Path(true_vectors)]
    if mechanism.source is not None:
        candidates.append(Path(mechanism.source).parent / "truth.yaml")
    for yaml_path in candidates:
        csv_path = find_truth_csv(yaml_path.parent)
        if csv_path is None or not yaml_path.is_file():
            continue
        try:
            schema = read_yaml(yaml_path).get("schema")
        except ImucalError:
            continue
        if schema == PENDULUM_TRUTH_SCHEMA:
            return SimulationTruth(
                yaml_path, csv_path, read_true_vectors(yaml_path), read_truth_kinematics(csv_path)
            )
    return None


def encoder_label(mechanism: Mechanism, *, true_vectors: bool) -> str:
    """What errors against the joint-angle reference (encoders or optical markers) are
    measured against."""
    name = (
        "the joint-angle reference"
        if mechanism.reference is None
        else f"the joint-angle reference ({Path(mechanism.reference).name})"
    )
    geometry = "the known vectors" if true_vectors else "the mechanism's (initial) vectors"
    return (
        f"{name} through the geometry of {geometry}, velocities from a cubic "
        f"Savitzky-Golay derivative over {DERIVATIVE_WINDOW_S:g} s"
    )


def _truth_comparison(
    mechanism: Mechanism, result: EstimateResult, truth: SimulationTruth, tolerance_ns: int
) -> ReferenceComparison:
    """The run against the simulation's exact kinematics on their common timestamps."""
    exact = truth.kinematics
    pos = np.clip(np.searchsorted(exact.t_ns, result.t_ns), 0, exact.t_ns.size - 1)
    before = np.clip(pos - 1, 0, exact.t_ns.size - 1)
    nearest = np.where(
        np.abs(exact.t_ns[before] - result.t_ns) < np.abs(exact.t_ns[pos] - result.t_ns),
        before,
        pos,
    )
    matched = np.abs(exact.t_ns[nearest] - result.t_ns) <= tolerance_ns
    index: IntArray = np.flatnonzero(matched).astype(np.int64)
    if index.size < 2:
        raise InputError(
            "the simulation's truth shares fewer than two timestamps with the logs",
            path=truth.csv_path,
        )
    rows = nearest[index]
    missing = [u for u in mechanism.units() if u not in exact.positions_m]
    missing += [b for b in mechanism.bodies if b not in exact.orientations]
    if missing:
        raise InputError(
            f"the simulation's truth has no columns for {', '.join(missing)}",
            path=truth.csv_path,
        )
    ref = ForwardKinematics(
        t_ns=result.t_ns[index],
        joint_angles_rad={j: a[rows] for j, a in exact.joint_angles_rad.items()},
        joint_rates_rad_s={},
        positions_m={u: exact.positions_m[u][rows] for u in mechanism.units()},
        velocities_m_s={u: exact.velocities_m_s[u][rows] for u in mechanism.units()},
        orientations={b: exact.orientations[b][rows] for b in mechanism.bodies},
        angular_velocities_rad_s={},
        joint_centres_m={},
    )
    notes = [f"errors against {truth.label}"]
    if index.size < result.t_ns.size:
        notes.append(
            f"{result.t_ns.size - index.size} of {result.t_ns.size} steps have no truth "
            "sample at their timestamp and are not compared"
        )
    return compare_kinematics(mechanism, result, ref, index, notes)


@dataclass(frozen=True)
class RunEvaluation:
    """One filter run with its comparisons and its summary.

    Attributes
    ----------
    label
        ``"KF1"`` (vectors estimated) or ``"KF2"`` (held fixed).
    result
        The filter's (possibly partial) result.
    comparison
        Errors against the reference angles, or ``None`` without a reference (or with
        fewer than two steps).
    vector_errors
        u-vector errors against the true vectors, or ``None`` without them.
    summary
        The ``summary.yaml`` mapping (without ``schema``).
    """

    label: str
    result: EstimateResult
    comparison: ReferenceComparison | None
    vector_errors: VectorErrors | None
    summary: dict[str, Any]


def inputs_summary(
    mechanism: Mechanism, inputs: FilterInputs, *, true_vectors_given: bool
) -> dict[str, Any]:
    """The ``inputs`` section of ``summary.yaml``: files read, defaults taken, notes.

    Parameters
    ----------
    mechanism
        The mechanism (its source, logs, calibration, noise and reference paths).
    inputs
        What :func:`imucal.estimation.inputs.load_inputs` returned.
    true_vectors_given
        Whether the true u vectors of a simulation were supplied.
    """
    return {
        "mechanism": None if mechanism.source is None else str(mechanism.source),
        "logs": {u: str(p) for u, p in mechanism.logs.items()},
        "calibration": None if mechanism.calibration is None else str(mechanism.calibration),
        "noise": describe_noise_source(mechanism),
        "reference": None if mechanism.reference is None else str(mechanism.reference),
        "true_vectors_given": true_vectors_given,
        "defaulted": inputs.defaulted,
        "notes": list(inputs.notes),
    }


def evaluate_run(
    mechanism: Mechanism,
    result: EstimateResult,
    inputs: FilterInputs,
    *,
    label: str,
    settings: FilterSettings,
    reference: JointAngles | None = None,
    true_vectors_m: Mapping[str, Mapping[str, FloatArray]] | None = None,
    truth: SimulationTruth | None = None,
    status: str = "complete",
    message: str | None = None,
    time_tolerance_ns: int = 0,
) -> RunEvaluation:
    """Compare a run with the reference and the true vectors, and build its summary.

    Parameters
    ----------
    mechanism
        The mechanism the filter ran on.
    result
        The filter's result (a partial one after a divergence).
    inputs
        The filter's inputs (alignments A_1n, notes, defaults).
    label
        ``"KF1"`` or ``"KF2"``.
    settings
        The filter settings used.
    reference
        Encoder joint angles (SPEC §2), or ``None``.
    true_vectors_m
        Joint -> unit -> shape (3,) true u, m, unit frame (simulation), or ``None``; with
        ``truth`` and no ``true_vectors_m``, the truth's vectors.
    truth
        A simulation's truth (:func:`find_simulation_truth`): the errors are then
        measured against its exact kinematics instead of the encoders.
    status, message
        ``"complete"`` or ``"diverged"``, and the divergence message.
    time_tolerance_ns
        Largest offset, ns, at which a reference sample matches a filter step.

    Returns
    -------
    The comparisons and the ``summary.yaml`` mapping.
    """
    alignments = {unit: u.alignment for unit, u in inputs.units.items()}
    vectors_from_truth = true_vectors_m is None and truth is not None
    if vectors_from_truth and truth is not None:
        true_vectors_m = truth.vectors_m
    comparison = None
    against = None
    if truth is not None and result.t_ns.size >= 2:
        comparison = _truth_comparison(mechanism, result, truth, time_tolerance_ns)
        against = truth.label
    elif reference is not None and result.t_ns.size >= 2:
        against = encoder_label(mechanism, true_vectors=true_vectors_m is not None)
        comparison = compare_to_reference(
            mechanism,
            result,
            reference,
            vectors_m=true_vectors_m,
            alignments=alignments,
            tolerance_ns=time_tolerance_ns,
            source=str(mechanism.reference),
        )
    errors = None
    if true_vectors_m is not None and result.t_ns.size >= 1:
        errors = vector_errors(mechanism, result.vectors_m, true_vectors_m, alignments=alignments)
    summary = build_summary(
        mechanism,
        result,
        kind=label,
        settings=settings_to_dict(settings),
        status=status,
        message=message,
        reference_errors=None if comparison is None else comparison.summary(),
        reference_notes=[] if comparison is None else comparison.notes,
        vector_errors=None if errors is None else errors.summary(),
        inputs=inputs_summary(mechanism, inputs, true_vectors_given=true_vectors_m is not None),
    )
    if against is not None:
        summary["errors_measured_against"] = against
    if errors is not None:
        summary["vector_errors_measured_against"] = (
            f"the true vectors of the simulation ({truth.yaml_path.name})"
            if vectors_from_truth and truth is not None
            else "the given true vectors"
        )
    # how the run was started and how the constraint noise was adapted
    summary["start"] = dict(result.start)
    summary["noise_adaptation"] = noise_adaptation_summary(result, settings)
    return RunEvaluation(label, result, comparison, errors, summary)
