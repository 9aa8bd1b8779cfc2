"""ROS1 and ROS2 bags of sensor_msgs/msg/Imu written with rosbags' own writers."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
from rosbags.rosbag1 import Writer as Writer1
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Writer2
from rosbags.typesys import Stores, get_typestore

import imucal.io.bags as bags
from imucal.errors import LogError
from imucal.io.layout import LogLayout
from imucal.io.readers import read_log

N = 25
T0 = 1_700_000_000_123_456_789
DT = 5_000_000  # 200 Hz
RNG = np.random.default_rng(7)
GYRO = RNG.normal(0, 0.1, (N, 3))
ACCEL = RNG.normal(0, 1, (N, 3)) + np.array([0.0, 0.0, 9.81])


def _imu(
    store: Any, ros1: bool, k: int, stamp_ns: int, *, gyro_missing: bool = False, frame: str = "imu"
) -> Any:
    types = store.types
    time = types["builtin_interfaces/msg/Time"](
        sec=stamp_ns // 1_000_000_000, nanosec=stamp_ns % 1_000_000_000
    )
    if ros1:
        header = types["std_msgs/msg/Header"](seq=k, stamp=time, frame_id=frame)
    else:
        header = types["std_msgs/msg/Header"](stamp=time, frame_id=frame)
    vec = types["geometry_msgs/msg/Vector3"]
    cov_w = np.zeros(9)
    if gyro_missing:
        cov_w[0] = -1.0
    return types["sensor_msgs/msg/Imu"](
        header=header,
        orientation=types["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
        orientation_covariance=np.full(9, -1.0) * np.eye(3).ravel(),
        angular_velocity=vec(x=GYRO[k, 0], y=GYRO[k, 1], z=GYRO[k, 2]),
        angular_velocity_covariance=cov_w,
        linear_acceleration=vec(x=ACCEL[k, 0], y=ACCEL[k, 1], z=ACCEL[k, 2]),
        linear_acceleration_covariance=np.zeros(9),
    )


def write_bag(
    path: Path,
    *,
    ros1: bool,
    plugin: StoragePlugin = StoragePlugin.MCAP,
    topics: tuple[str, ...] = ("/imu/data",),
    stamps: np.ndarray | None = None,
    gyro_missing: bool = False,
    record_offset_ns: int = 777,
    frames: list[str] | None = None,
) -> None:
    """Write N Imu messages per topic; record time = header stamp + ``record_offset_ns``."""
    stamps = T0 + np.arange(N, dtype=np.int64) * DT if stamps is None else stamps
    store = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    msgtype = "sensor_msgs/msg/Imu"
    writer: Any = Writer1(path) if ros1 else Writer2(path, version=9, storage_plugin=plugin)
    with writer:
        connections = [writer.add_connection(t, msgtype, typestore=store) for t in topics]
        string_conn = writer.add_connection("/status", "std_msgs/msg/String", typestore=store)
        for k in range(N):
            frame = "imu" if frames is None else frames[k % len(frames)]
            msg = _imu(store, ros1, k, int(stamps[k]), gyro_missing=gyro_missing, frame=frame)
            data = store.serialize_ros1(msg, msgtype) if ros1 else store.serialize_cdr(msg, msgtype)
            record = T0 + k * DT + record_offset_ns
            for conn in connections:
                writer.write(conn, record, data)
        text = store.types["std_msgs/msg/String"](data="ok")
        raw = (
            store.serialize_ros1(text, "std_msgs/msg/String")
            if ros1
            else store.serialize_cdr(text, "std_msgs/msg/String")
        )
        writer.write(string_conn, T0, raw)


def _check(log: Any, *, offset: int = 0) -> None:
    np.testing.assert_array_equal(log.t_ns, T0 + np.arange(N, dtype=np.int64) * DT + offset)
    assert log.gyro is not None
    np.testing.assert_array_equal(log.gyro, GYRO)
    np.testing.assert_array_equal(log.accel, ACCEL)
    assert log.rate_hz == pytest.approx(200.0)


def test_ros1_bag(tmp_path: Path) -> None:
    path = tmp_path / "imu0.bag"
    write_bag(path, ros1=True)
    log = read_log(path)
    _check(log)
    assert log.unit == "imu0"
    _check(read_log(path, layout=LogLayout(time_source="record")), offset=777)


@pytest.mark.parametrize("plugin", [StoragePlugin.MCAP, StoragePlugin.SQLITE3])
def test_ros2_folder_and_storage_file(tmp_path: Path, plugin: StoragePlugin) -> None:
    folder = tmp_path / "run1"
    write_bag(folder, ros1=False, plugin=plugin)
    _check(read_log(folder))
    suffix = ".mcap" if plugin == StoragePlugin.MCAP else ".db3"
    files = list(folder.glob(f"*{suffix}"))
    assert len(files) == 1
    log = read_log(files[0], topic="/imu/data")
    _check(log)
    _check(read_log(files[0], layout=LogLayout(time_source="record")), offset=777)


def test_several_imu_topics_need_a_topic(tmp_path: Path) -> None:
    folder = tmp_path / "two"
    write_bag(folder, ros1=False, topics=("/imu0", "/imu1"))
    with pytest.raises(LogError, match=r"several Imu topics \(/imu0, /imu1\).*--topic"):
        read_log(folder)
    _check(read_log(folder, topic="/imu1"))
    with pytest.raises(LogError, match="'/status' is not a sensor_msgs/msg/Imu topic"):
        read_log(folder, topic="/status")


def test_accelerometer_only_by_covariance_flag(tmp_path: Path) -> None:
    path = tmp_path / "acc.bag"
    write_bag(path, ros1=True, gyro_missing=True)
    log = read_log(path)
    assert log.gyro is None
    np.testing.assert_array_equal(log.accel, ACCEL)


def test_unordered_header_stamps_suggest_record_time(tmp_path: Path) -> None:
    stamps = T0 + np.arange(N, dtype=np.int64) * DT
    stamps[10] = stamps[9]
    path = tmp_path / "rep.bag"
    write_bag(path, ros1=True, stamps=stamps)
    with pytest.raises(LogError, match=r"message 11: timestamp .* repeats.*--time-source record"):
        read_log(path)
    _check(read_log(path, layout=LogLayout(time_source="record")), offset=777)


def test_bag_gap_names_the_message(tmp_path: Path) -> None:
    stamps = T0 + np.arange(N, dtype=np.int64) * DT
    stamps[15:] += 10 * DT
    path = tmp_path / "gap.bag"
    write_bag(path, ros1=True, stamps=stamps)
    with pytest.raises(LogError, match=r"message 16: gap of 0.055 s"):
        read_log(path)


def test_not_a_bag(tmp_path: Path) -> None:
    path = tmp_path / "x.bag"
    path.write_bytes(b"not a bag at all")
    with pytest.raises(LogError, match="cannot open the bag"):
        read_log(path)


def test_missing_rosbags_is_a_clear_error(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import sys

    path = tmp_path / "imu.bag"
    write_bag(path, ros1=True)
    monkeypatch.setitem(sys.modules, "rosbags.highlevel", None)
    with pytest.raises(
        LogError, match=r"optional rosbags package: pip install 'imucal-suite\[bags\]'"
    ):
        read_log(path)


@pytest.mark.parametrize("kind", ["ros1", "mcap", "db3"])
def test_fixed_layout_decoder_is_used_and_exact(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, kind: str
) -> None:
    """The numpy decoder reads rosbags' own serialization (checked against the truth)."""
    path = tmp_path / ("imu.bag" if kind == "ros1" else "bag")
    plugin = StoragePlugin.SQLITE3 if kind == "db3" else StoragePlugin.MCAP
    write_bag(path, ros1=kind == "ros1", plugin=plugin, frames=["base_imu_link_7"])

    def no_fallback(*args: Any) -> Any:
        raise AssertionError("fell back to per-message decoding")

    monkeypatch.setattr(bags, "_decode_each", no_fallback)
    monkeypatch.setattr(bags, "_CHUNK_MESSAGES", 7)  # several chunks
    _check(read_log(path))


@pytest.mark.parametrize("ros1", [True, False])
def test_varying_frame_ids_fall_back_to_rosbags(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, ros1: bool
) -> None:
    path = tmp_path / ("imu.bag" if ros1 else "bag")
    write_bag(path, ros1=ros1, frames=["a", "imu_long_frame", "bb"])
    monkeypatch.setattr(bags, "_CHUNK_MESSAGES", 10)
    calls: list[int] = []
    original = bags._decode_each

    def counting(*args: Any) -> Any:
        calls.append(1)
        return original(*args)

    monkeypatch.setattr(bags, "_decode_each", counting)
    _check(read_log(path))
    assert calls
