"""Joint axes and joint vectors of a mechanism from its recording (``imucal identify``).

After Seel, Raisch & Schauer (2014), "IMU-based joint angle measurement for gait
analysis": the axis of a revolute joint from the two adjacent bodies' gyroscopes, the
joint position from their accelerometers, by robust least squares over a stretch of
motion. See ``docs/identify.md``.
"""

from imucal.identify.run import (
    IdentifiedJoint,
    IdentifyResult,
    IdentifySettings,
    identify,
    mechanism_mapping,
)

__all__ = [
    "IdentifiedJoint",
    "IdentifyResult",
    "IdentifySettings",
    "identify",
    "mechanism_mapping",
]
