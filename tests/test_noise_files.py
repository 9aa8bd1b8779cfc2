"""imucal.noise/1 files: round trip, absent terms, folder reading, errors with key paths."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from imucal.errors import OutputExistsError, SchemaError
from imucal.noise.files import (
    AxisNoise,
    GaussMarkov,
    UnitNoise,
    read_noise,
    read_noise_folder,
    write_noise,
)


def _unit(name: str = "imu0", *, gyro: bool = True, n: float = 1.2e-4) -> UnitNoise:
    axis = AxisNoise(
        white_noise_density=n,
        bias_instability=3.1e-5,
        random_walk=None,
        gauss_markov=GaussMarkov.from_tau(4.5e-5, 310.0),
        absent={"random_walk": "curve never rises at long tau"},
    )
    accel = AxisNoise(1.5e-3, 2.0e-4, 3.0e-5, None, {"gauss_markov": "no signature"})
    return UnitNoise(
        unit=name,
        gyroscope={a: axis for a in "xyz"} if gyro else None,
        accelerometer={a: accel for a in "xyz"},
        source={"path": "static/imu0.csv", "samples": 10, "rate_hz": 100.0, "duration_s": 0.09},
    )


def test_round_trip(tmp_path: Path) -> None:
    noise = _unit()
    path = tmp_path / "imu0.yaml"
    write_noise(path, noise, extras={"gyroscope": {"x": {"quantization": 1e-7}}})
    text = path.read_text()
    assert text.startswith("schema: imucal.noise/1")
    assert yaml.safe_load(text)["gyroscope"]["x"]["quantization"] == 1e-7
    assert read_noise(path) == noise


def test_accelerometer_only_and_overwrite(tmp_path: Path) -> None:
    path = tmp_path / "a.yaml"
    write_noise(path, _unit(gyro=False))
    assert read_noise(path).gyroscope is None
    with pytest.raises(OutputExistsError):
        write_noise(path, _unit())
    write_noise(path, _unit(), force=True)
    assert read_noise(path).gyroscope is not None


@settings(max_examples=25, deadline=None)
@given(
    n=st.floats(1e-9, 1.0),
    sigma=st.floats(0.0, 1.0),
    tau=st.floats(1e-3, 1e6),
)
def test_round_trip_values(
    tmp_path_factory: pytest.TempPathFactory, n: float, sigma: float, tau: float
) -> None:
    path = tmp_path_factory.mktemp("n") / "u.yaml"
    axis = AxisNoise(n, None, None, GaussMarkov.from_tau(sigma, tau))
    noise = UnitNoise("u", None, {a: axis for a in "xyz"})
    write_noise(path, noise)
    back = read_noise(path).accelerometer["y"]
    assert back.white_noise_density == n
    assert back.gauss_markov is not None
    assert math.isclose(back.gauss_markov.beta * back.gauss_markov.tau_c, 1.0)


def test_folder(tmp_path: Path) -> None:
    write_noise(tmp_path / "imu0.yaml", _unit("imu0"))
    write_noise(tmp_path / "other_name.yaml", _unit("imu1"))
    (tmp_path / "imu.yaml").write_text("accelerometer_noise_density: 1.0\n")  # Kalibr: skipped
    units = read_noise_folder(tmp_path)
    assert sorted(units) == ["imu0", "imu1"]
    assert read_noise_folder(tmp_path / "imu0.yaml").keys() == {"imu0"}
    write_noise(tmp_path / "dup.yaml", _unit("imu1"))
    with pytest.raises(SchemaError, match="described twice"):
        read_noise_folder(tmp_path)


def test_empty_folder(tmp_path: Path) -> None:
    with pytest.raises(SchemaError, match=r"no imucal\.noise/1 file"):
        read_noise_folder(tmp_path)


def _write(tmp_path: Path, data: dict) -> Path:
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


@pytest.mark.parametrize(
    ("mutate", "message"),
    [
        (lambda d: d.update(schema="imucal.calibration/1"), "schema: expected 'imucal.noise/1'"),
        (lambda d: d.pop("unit"), "unit: missing"),
        (lambda d: d.pop("accelerometer"), "accelerometer: missing"),
        (lambda d: d["accelerometer"].pop("z"), "accelerometer.z: missing"),
        (
            lambda d: d["gyroscope"]["y"].update(white_noise_density="abc"),
            "gyroscope.y.white_noise_density: expected a number",
        ),
        (
            lambda d: d["gyroscope"]["y"].update(random_walk=-1.0),
            "gyroscope.y.random_walk: expected a non-negative",
        ),
        (
            lambda d: d["gyroscope"]["x"]["gauss_markov"].update(beta=1.0),
            "gyroscope.x.gauss_markov.beta: expected 1/tau_c",
        ),
        (
            lambda d: d["gyroscope"]["x"]["gauss_markov"].update(tau_c=0.0),
            "gyroscope.x.gauss_markov.tau_c: expected a positive",
        ),
    ],
)
def test_errors_name_key(tmp_path: Path, mutate, message: str) -> None:  # type: ignore[no-untyped-def]
    good = tmp_path / "good.yaml"
    write_noise(good, _unit())
    data = yaml.safe_load(good.read_text())
    mutate(data)
    with pytest.raises(SchemaError) as info:
        read_noise(_write(tmp_path, data))
    assert message in str(info.value)
    assert "bad.yaml" in str(info.value)


def test_beta_only(tmp_path: Path) -> None:
    good = tmp_path / "good.yaml"
    write_noise(good, _unit())
    data = yaml.safe_load(good.read_text())
    del data["gyroscope"]["x"]["gauss_markov"]["tau_c"]
    gm = read_noise(_write(tmp_path, data)).gyroscope["x"].gauss_markov  # type: ignore[index]
    assert gm is not None and math.isclose(gm.tau_c, 310.0)
