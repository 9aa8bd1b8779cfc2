"""The committed ``sample_logs/``: layout, size, and one set of sensors across the steps.

Truths used: the multi-position calibration truths (the pendulum's calibration truth
and mountings must equal them), the rigid-body geometry of eq. 47 (true u of the rotated
units = A_1nᵀ of the nominal u), and the headers of the logs.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from imucal.calibration.files import read_calibration
from imucal.io.yamlfile import read_yaml
from imucal.kinematics.mechanism import load_mechanism
from imucal.noise.files import read_noise

SAMPLES = Path(__file__).resolve().parent.parent / "sample_logs"
UNITS = ("imu0", "imu1", "imu2", "imu3")
BODIES = {"rod1": ("imu0", "imu1"), "rod2": ("imu2", "imu3")}
#: Nominal u (eq. 47) of the second unit of each body in the body frame, per joint.
NOMINAL_U = {
    "imu1": {"base": [0.0, 0.65, 0.0], "elbow": [0.0, -0.15, 0.0]},
    "imu3": {"elbow": [0.0, 0.65, 0.0]},
}


def test_layout_and_size() -> None:
    expected = [
        *(f"static/{u}.csv.gz" for u in UNITS),
        *(f"static/{u}.truth.yaml" for u in UNITS),
        *(f"multipos/{b}/{u}.csv.gz" for b, units in BODIES.items() for u in units),
        *(f"multipos/{b}/truth.yaml" for b in BODIES),
        "mechanism/mechanism.yaml",
        *(f"mechanism/run/{u}.csv.gz" for u in UNITS),
        "mechanism/run/encoders.csv.gz",
        "mechanism/truth.yaml",
        "mechanism/calibration.truth.yaml",
        *(f"mechanism/noise/{u}.yaml" for u in UNITS),
        "README.md",
    ]
    for name in expected:
        assert (SAMPLES / name).is_file(), name
    total = sum(p.stat().st_size for p in SAMPLES.rglob("*") if p.is_file())
    assert total < 25e6
    for path in SAMPLES.rglob("*.csv.gz"):
        # gzip -n: no file name and no time stamp in the header (reproducible bytes).
        header = path.read_bytes()[:10]
        assert header[:2] == b"\x1f\x8b" and header[3] & 0x08 == 0, path
        assert header[4:8] == b"\x00\x00\x00\x00", path


def test_static_truths_are_the_paper_class() -> None:
    for unit in UNITS:
        noise = read_noise(SAMPLES / "static" / f"{unit}.truth.yaml")
        assert noise.unit == unit and noise.gyroscope is not None
        assert noise.accelerometer["x"].white_noise_density == pytest.approx(150e-6 * 9.80665)
        assert noise.gyroscope["z"].white_noise_density == pytest.approx(np.radians(0.017))


def test_pendulum_uses_the_multipos_sensors() -> None:
    mechanism = load_mechanism(SAMPLES / "mechanism" / "mechanism.yaml")
    assert mechanism.calibration == (SAMPLES / "mechanism" / "calibration.truth.yaml").resolve()
    assert all(mechanism.logs[u].name == f"{u}.csv.gz" for u in UNITS)
    pendulum = read_calibration(SAMPLES / "mechanism" / "calibration.truth.yaml")
    truth = read_yaml(SAMPLES / "mechanism" / "truth.yaml", schema="imucal.pendulum-truth/1")
    assert truth["sensors_from"] == ["../multipos/rod1/truth.yaml", "../multipos/rod2/truth.yaml"]
    for body, (first, second) in BODIES.items():
        multipos = read_calibration(SAMPLES / "multipos" / body / "truth.yaml")
        for unit in (first, second):
            for kind in ("accelerometer", "gyroscope"):
                given = getattr(multipos.units[unit], kind)
                used = getattr(pendulum.units[unit], kind)
                np.testing.assert_allclose(used.bias, given.bias, rtol=0, atol=1e-15)
                np.testing.assert_allclose(used.matrix, given.matrix, rtol=1e-12)
        (alignment,) = multipos.alignments
        assert (alignment.body, alignment.reference, alignment.unit) == (body, first, second)
        (mine,) = [a for a in pendulum.alignments if a.unit == second]
        np.testing.assert_allclose(mine.matrix, alignment.matrix, atol=1e-15)
        # True u of the rotated unit, in its own frame: A_1n u_n is the nominal u.
        for joint, nominal in NOMINAL_U[second].items():
            u = np.asarray(truth["vectors"][joint][second])
            assert not np.allclose(u, nominal, atol=0.05)
            np.testing.assert_allclose(alignment.matrix @ u, nominal, atol=1e-12)
