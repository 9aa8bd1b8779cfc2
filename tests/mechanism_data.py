"""The paper's 2-DoF pendulum as a plain ``imucal.mechanism/1`` mapping (SPEC §5), shared
by the tests that build mechanisms from it."""

from __future__ import annotations

from typing import Any

ELBOW_VECTORS = {
    "imu0": [0.0, -0.65, 0.0],
    "imu1": [0.0, -0.15, 0.0],
    "imu2": [0.0, 0.15, 0.0],
    "imu3": [0.0, 0.65, 0.0],
}


def pendulum_data(
    *,
    elbow_vectors: dict[str, list[float]] | None = None,
    elbow_axis: list[float] | None = None,
    log_folder: str = "",
) -> dict[str, Any]:
    """Two 0.8 m rods, units 0.15 m and 0.65 m below each revolute joint (about z), y up.

    Parameters
    ----------
    elbow_vectors
        Unit -> u to the elbow, m (default: the nominal ones).
    elbow_axis
        The elbow's axis (default z; any non-zero length).
    log_folder
        Prefix of the log paths (``"run/"`` gives ``run/imu0.csv`` ...).
    """
    return {
        "gravity": [0.0, -9.80665, 0.0],
        "bodies": {
            "rod1": {"units": ["imu0", "imu1"], "offsets": {"imu1": [0.0, -0.5, 0.0]}},
            "rod2": {"units": ["imu2", "imu3"], "offsets": {"imu3": [0.0, -0.5, 0.0]}},
        },
        "joints": {
            "base": {
                "type": "revolute",
                "parent": "ground",
                "child": "rod1",
                "axis": [0.0, 0.0, 1.0],
                "vectors": {"imu0": [0.0, 0.15, 0.0], "imu1": [0.0, 0.65, 0.0]},
            },
            "elbow": {
                "type": "revolute",
                "parent": "rod1",
                "child": "rod2",
                "axis": elbow_axis or [0.0, 0.0, 1.0],
                "vectors": elbow_vectors or dict(ELBOW_VECTORS),
            },
        },
        "logs": {u: f"{log_folder}{u}.csv" for u in ("imu0", "imu1", "imu2", "imu3")},
    }
