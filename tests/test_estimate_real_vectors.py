"""#9 u vectors on the full TCMA pendulum (pend4): accuracy and an honest 1σ.

The truth is independent of the filter: the rig model's joint vectors
(``model_vectors.yaml``, perpendicular to each joint axis; the along-axis component is
not observable). Skipped where the full recordings are absent (see ``real_data``).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from real_data import REAL_TCMA
from scipy.stats import chi2

from imucal.estimation.evaluation import evaluate_run
from imucal.estimation.inputs import filter_settings, load_inputs, read_true_vectors
from imucal.estimation.run import run_filter
from imucal.io.reference import read_reference
from imucal.kinematics.mechanism import load_mechanism

PEND4 = REAL_TCMA / "pend4"

pytestmark = pytest.mark.skipif(
    not (PEND4 / "mechanism.yaml").is_file(), reason="full TCMA recordings not present"
)


def test_pendulum_u_sigma_covers_the_error() -> None:
    mechanism = load_mechanism(PEND4 / "mechanism.yaml")
    inputs = load_inputs(mechanism)
    settings = filter_settings(mechanism.filter, {})
    result = run_filter(mechanism, inputs.units, inputs.t_ns, settings)
    truth = read_true_vectors(PEND4 / "model_vectors.yaml")
    assert mechanism.reference is not None
    outcome = evaluate_run(
        mechanism,
        result,
        inputs,
        label="KF1",
        settings=settings,
        reference=read_reference(mechanism.reference),
        true_vectors_m=truth,
    )
    assert outcome.comparison is not None
    worst = max(e.angle_rms_offset_removed_deg for e in outcome.comparison.joints.values())
    assert worst <= 1.5
    nis, dof = np.asarray(result.nis), np.asarray(result.nis_dof)
    assert float(np.mean(nis > chi2.ppf(0.99, dof))) <= 0.05
    errors, sigmas = [], []
    for joint, units in result.vectors_m.items():
        axis = np.asarray(mechanism.joints[joint].axis, dtype=np.float64)
        axis /= np.linalg.norm(axis)  # unit frames aligned with n at the initial pose
        for unit, track in units.items():
            error = track[-1] - truth[joint][unit]
            errors.append(float(np.linalg.norm(error - axis * float(error @ axis))))
            sigma = np.asarray(result.vector_sigma_m[joint][unit])
            sigmas.append(math.sqrt(float(np.sum(sigma**2 * (1.0 - axis**2)))))
    err, sig = np.asarray(errors), np.asarray(sigmas)
    assert float(np.max(err)) <= 0.10
    # a 2-D Gaussian error lies within its ⊥ 1σ (√2 σ per component) with p = 63 %:
    # at least 3 of the 5, and every one within 2σ
    assert int(np.sum(err <= sig)) >= 3, (err, sig)
    assert np.all(err <= 2.0 * sig), (err, sig)
    # ... and not by a σ that says nothing: none wider than 5 cm
    assert float(np.max(sig)) <= 0.05, sig
