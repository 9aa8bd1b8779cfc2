"""A filter run judged against what is known: the reference angles and the true vectors.

``imucal estimate`` and ``imucal pipeline`` both evaluate a finished (or diverged) run
the same way, through :func:`evaluate_run`: errors against the encoder reference
through the nominal geometry (the paper's Figs. 8–10), the u-vector errors over time
against a simulation's truth (Fig. 11), and the ``summary.yaml`` mapping (SPEC §6).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from imucal.estimation.inputs import FilterInputs, describe_noise_source, settings_to_dict
from imucal.estimation.reference import (
    ReferenceComparison,
    VectorErrors,
    compare_to_reference,
    vector_errors,
)
from imucal.estimation.run import EstimateResult, FilterSettings
from imucal.io.reference import JointAngles
from imucal.io.states import build_summary
from imucal.kinematics.mechanism import Mechanism

FloatArray = npt.NDArray[np.float64]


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
        Joint -> unit -> shape (3,) true u, m, unit frame (simulation), or ``None``.
    status, message
        ``"complete"`` or ``"diverged"``, and the divergence message.
    time_tolerance_ns
        Largest offset, ns, at which a reference sample matches a filter step.

    Returns
    -------
    The comparisons and the ``summary.yaml`` mapping.
    """
    alignments = {unit: u.alignment for unit, u in inputs.units.items()}
    comparison = None
    if reference is not None and result.t_ns.size >= 2:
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
    # issue 9: how the run was started and how the constraint noise was adapted
    from imucal.estimation.run import noise_adaptation_summary

    summary["start"] = dict(result.start)
    summary["noise_adaptation"] = noise_adaptation_summary(result, settings)
    return RunEvaluation(label, result, comparison, errors, summary)
