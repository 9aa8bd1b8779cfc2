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
import numpy.typing as npt

from imucal.errors import LogError
from imucal.io.layout import LogLayout
from imucal.io.logs import FloatArray, IntArray
from imucal.io.raw import RawLog, RowLocator, check_increasing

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
    topic = _imu_topic(reader, path, lay)
    connections = [c for c in reader.connections if c.topic == topic]
    use_header = lay.time_source == "header"
    stamp_ns, array, gyro_flags, record_ns = _decode_messages(reader, connections, path)
    t_ns = stamp_ns if use_header else record_ns
    has_gyro = bool(gyro_flags.any()) if gyro_flags.size else True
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


def _imu_topic(reader: Any, path: Path, lay: LogLayout) -> str:
    """The Imu topic to read: ``lay.topic``, else the bag's only Imu topic."""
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
        return str(imu_topics[0])
    topic = lay.topic
    if topic not in imu_topics:
        raise LogError(
            f"topic {topic!r} is not a sensor_msgs/msg/Imu topic of the bag; Imu topics: "
            + (", ".join(imu_topics) or "none"),
            path=path,
        )
    return topic


def _decode_messages(
    reader: Any, connections: list[Any], path: Path
) -> tuple[IntArray, FloatArray, npt.NDArray[np.bool_], IntArray]:
    """Header stamps (N,) int64 ns, the (N, 37) floats, per message whether it has a
    gyroscope, and record times (N,) int64 ns, decoded by chunks (memory stays bounded)."""
    msgtype = connections[0].msgtype
    raws: list[bytes] = []
    record: list[int] = []
    parts: list[tuple[IntArray, FloatArray, npt.NDArray[np.bool_]]] = []
    record_parts: list[IntArray] = []

    def flush() -> None:  # decode a chunk of messages: memory stays bounded
        first = sum(part[0].shape[0] for part in parts)
        chunk_record = np.array(record, dtype=np.int64)
        decoded = _decode_fixed(raws, ros1=not reader.is2)
        if decoded is None or not _agrees(decoded, reader, raws, msgtype):
            decoded = _decode_each(reader, raws, msgtype, chunk_record, first, path)
        parts.append(decoded)
        record_parts.append(chunk_record)
        raws.clear()
        record.clear()

    for _connection, record_time, data in reader.messages(connections=connections):
        raws.append(bytes(data))
        record.append(int(record_time))
        if len(raws) >= _CHUNK_MESSAGES:
            flush()
    if raws or not parts:
        flush()
    stamp_ns = np.concatenate([part[0] for part in parts])
    array = np.concatenate([part[1] for part in parts])
    gyro_flags = np.concatenate([part[2] for part in parts])
    record_ns = np.concatenate(record_parts)
    return stamp_ns, array, gyro_flags, record_ns


_CHUNK_MESSAGES = 65536
_FLOATS = 37  # orientation 4, covariance 9, rate 3, covariance 9, acceleration 3, covariance 9


def _decode_fixed(
    raws: list[bytes], *, ros1: bool
) -> tuple[IntArray, FloatArray, npt.NDArray[np.bool_]] | None:
    """Decode serialized Imu messages of one length with numpy, or ``None``.

    ROS1: header (seq, stamp sec, nsec, frame_id) then 37 float64, unaligned. ROS2 CDR
    (little endian only): a 4-byte encapsulation header, stamp (int32 sec, uint32 nsec),
    frame_id (uint32 length with the NUL, then text), float64s aligned to 8 bytes from
    the end of the encapsulation header.

    Returns
    -------
    tuple or None
        Header stamps (n,) int64 ns, (n, 6) gyro x,y,z and accel x,y,z, and (n,) whether
        ``angular_velocity_covariance[0] != -1``; ``None`` when the messages differ in
        length or do not have the expected layout.
    """
    if not raws or any(len(r) != len(raws[0]) for r in raws):
        return None
    size = len(raws[0])
    buffer = np.frombuffer(b"".join(raws), dtype=np.uint8).reshape(len(raws), size)
    if ros1:
        if size < 16:
            return None
        name_length = int(np.frombuffer(raws[0][12:16], dtype="<u4")[0])
        start = 16 + name_length
        sec = buffer[:, 4:8].copy().view("<u4")[:, 0].astype(np.int64)
        nsec = buffer[:, 8:12].copy().view("<u4")[:, 0].astype(np.int64)
        lengths = buffer[:, 12:16].copy().view("<u4")[:, 0]
    else:
        if size < 16 or raws[0][:2] != b"\x00\x01":  # CDR little endian
            return None
        name_length = int(np.frombuffer(raws[0][12:16], dtype="<u4")[0])
        start = 4 + (((8 + 4 + name_length) + 7) // 8) * 8
        sec = buffer[:, 4:8].copy().view("<i4")[:, 0].astype(np.int64)
        nsec = buffer[:, 8:12].copy().view("<u4")[:, 0].astype(np.int64)
        lengths = buffer[:, 12:16].copy().view("<u4")[:, 0]
    if start + 8 * _FLOATS != size or np.any(lengths != name_length):
        return None
    floats = buffer[:, start:].copy().view("<f8")
    values = floats[:, [13, 14, 15, 25, 26, 27]]
    return sec * 1_000_000_000 + nsec, np.ascontiguousarray(values), floats[:, 16] != -1.0


def _agrees(
    decoded: tuple[IntArray, FloatArray, npt.NDArray[np.bool_]],
    reader: Any,
    raws: list[bytes],
    msgtype: str,
) -> bool:
    """Check the fast decoding against rosbags' deserializer on the first and last message."""
    stamps, values, flags = decoded
    for k in {0, len(raws) - 1}:
        try:
            msg = reader.deserialize(raws[k], msgtype)
        except Exception:
            return False
        w, a = msg.angular_velocity, msg.linear_acceleration
        expected = np.array([w.x, w.y, w.z, a.x, a.y, a.z])
        stamp = int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)
        if (
            stamp != stamps[k]
            or not np.array_equal(expected, values[k], equal_nan=True)
            or (float(msg.angular_velocity_covariance[0]) != -1.0) != bool(flags[k])
        ):
            return False
    return True


def _decode_each(
    reader: Any, raws: list[bytes], msgtype: str, record_ns: IntArray, first: int, path: Path
) -> tuple[IntArray, FloatArray, npt.NDArray[np.bool_]]:
    """Decode message by message with rosbags (any layout, slower); ``first`` is the
    index of ``raws[0]`` in the topic, for messages."""
    stamps = np.empty(len(raws), dtype=np.int64)
    values = np.empty((len(raws), 6))
    flags = np.empty(len(raws), dtype=bool)
    for k, data in enumerate(raws):
        try:
            msg = reader.deserialize(data, msgtype)
        except Exception as exc:
            raise LogError(
                f"message {first + k + 1} (recorded at {record_ns[k]} ns): cannot decode: {exc}",
                path=path,
            ) from exc
        stamps[k] = int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)
        w, a = msg.angular_velocity, msg.linear_acceleration
        values[k] = (w.x, w.y, w.z, a.x, a.y, a.z)
        flags[k] = float(msg.angular_velocity_covariance[0]) != -1.0
    return stamps, values, flags
