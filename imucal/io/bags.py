"""ROS1 ``.bag`` and ROS2 bags (folder, ``.mcap``, ``.db3``) of ``sensor_msgs/msg/Imu``.

Read through the optional ``rosbags`` package (``pip install 'imucal-suite[bags]'``),
imported only when a bag is read. Timestamps are ``header.stamp`` (default) or the time
the bag recorded the message, both int64 ns. A gyroscope whose
``angular_velocity_covariance[0]`` is -1 in every message (the sensor_msgs convention
for "no data") makes an accelerometer-only log.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from imucal.errors import LogError
from imucal.io.layout import LogLayout
from imucal.io.readers import RawLog, RowLocator, check_increasing

IMU_TYPES = ("sensor_msgs/msg/Imu", "sensor_msgs/Imu")


def _is_imu(msgtype: str) -> bool:
    return msgtype in IMU_TYPES


def read_bag(path: Path, *, layout: LogLayout | None = None) -> RawLog:
    """Read the ``sensor_msgs/msg/Imu`` messages of one topic of a bag.

    Parameters
    ----------
    path
        A ROS1 ``.bag`` file, a ROS2 bag folder, or a ROS2 ``.mcap`` / ``.db3`` file.
    layout
        Only ``topic`` and ``time_source`` are used; units follow sensor_msgs (rad/s,
        m/s²) unless ``gyro_unit``/``accel_unit`` say otherwise.

    Returns
    -------
    RawLog
        Samples in message order, checked to strictly increase in time.

    Raises
    ------
    LogError
        rosbags missing, unreadable bag, no Imu topic, several Imu topics and no
        ``topic``, an unknown topic, or timestamps that do not strictly increase.
    """
    try:
        from rosbags.highlevel import AnyReader
        from rosbags.typesys import Stores, get_typestore
    except ImportError as exc:
        raise LogError(
            "reading ROS bags needs the optional rosbags package: "
            "pip install 'imucal-suite[bags]' (or pip install rosbags)",
            path=path,
        ) from exc
    lay = layout if layout is not None else LogLayout.euroc()
    path = Path(path)
    is_ros1 = path.is_file() and path.suffix.lower() == ".bag"
    store = get_typestore(Stores.ROS1_NOETIC if is_ros1 else Stores.ROS2_HUMBLE)
    try:
        reader = AnyReader([path], default_typestore=store)
        reader.open()
    except Exception as exc:  # rosbags raises several unrelated types for bad bags
        raise LogError(f"cannot open the bag: {exc}", path=path) from exc
    try:
        return _read_topic(reader, path, lay)
    finally:
        reader.close()


def _read_topic(reader: Any, path: Path, lay: LogLayout) -> RawLog:
    imu_topics = sorted({c.topic for c in reader.connections if _is_imu(c.msgtype)})
    all_topics = sorted({f"{c.topic} ({c.msgtype})" for c in reader.connections})
    if lay.topic is None:
        if not imu_topics:
            raise LogError(
                "no sensor_msgs/msg/Imu topic in the bag; topics: "
                + (", ".join(all_topics) or "none"),
                path=path,
            )
        if len(imu_topics) > 1:
            raise LogError(
                f"several Imu topics ({', '.join(imu_topics)}): choose one (--topic)", path=path
            )
        topic = imu_topics[0]
    else:
        topic = lay.topic
        if topic not in imu_topics:
            raise LogError(
                f"topic {topic!r} is not a sensor_msgs/msg/Imu topic of the bag; Imu topics: "
                + (", ".join(imu_topics) or "none"),
                path=path,
            )
    connections = [c for c in reader.connections if c.topic == topic]
    t_list: list[int] = []
    values: list[tuple[float, float, float, float, float, float]] = []
    gyro_flags: list[bool] = []
    use_header = lay.time_source == "header"
    for connection, record_ns, data in reader.messages(connections=connections):
        try:
            msg = reader.deserialize(data, connection.msgtype)
        except Exception as exc:
            raise LogError(
                f"message {len(t_list) + 1} (recorded at {record_ns} ns): cannot decode: {exc}",
                path=path,
            ) from exc
        if use_header:
            stamp = msg.header.stamp
            t_list.append(int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec))
        else:
            t_list.append(int(record_ns))
        w = msg.angular_velocity
        a = msg.linear_acceleration
        values.append((w.x, w.y, w.z, a.x, a.y, a.z))
        gyro_flags.append(float(msg.angular_velocity_covariance[0]) != -1.0)
    t_ns = np.array(t_list, dtype=np.int64)
    array = np.array(values, dtype=np.float64).reshape(len(values), 6)
    has_gyro = any(gyro_flags) if gyro_flags else True
    notes = [f"ROS bag topic {topic}, {lay.time_source} time"]
    if not has_gyro:
        notes.append("angular_velocity_covariance[0] = -1 in every message: no gyroscope")
    bad = ~np.isfinite(array[:, :6] if has_gyro else array[:, 3:])
    if bad.any():
        row = int(np.argwhere(bad)[0][0])
        raise LogError(
            f"message {row + 1} (t = {t_ns[row]} ns): non-finite rate or acceleration", path=path
        )
    locator = RowLocator("message")
    try:
        check_increasing(t_ns, None, 0, locator, path)
    except LogError as exc:
        hint = (
            "; header stamps that are unset or out of order: try the record time "
            "(--time-source record)"
            if use_header
            else ""
        )
        raise LogError(exc.message + hint, path=path) from exc
    return RawLog(
        t_ns=t_ns,
        accel=np.ascontiguousarray(array[:, 3:]),
        gyro=np.ascontiguousarray(array[:, :3]) if has_gyro else None,
        temperature=None,
        where=locator,
        gyro_unit=lay.gyro_unit,
        accel_unit=lay.accel_unit,
        notes=notes,
    )
