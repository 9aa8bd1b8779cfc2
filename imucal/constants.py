"""Physical constants and unit factors shared by every layer (no imports of imucal).

``STANDARD_GRAVITY`` is the conventional g (CGPM 1901) that converts the "g"
accelerometer unit and is the default gravity of calibration and simulation; a local
gravity (latitude, height) is computed where it is needed
(:func:`imucal.calibration.accelerometer.normal_gravity`).
"""

from __future__ import annotations

import math

#: Standard gravity, m/s² (exact by definition).
STANDARD_GRAVITY = 9.80665
#: One degree in radians.
DEG = math.pi / 180.0
#: One radian in degrees.
RAD_TO_DEG = 180.0 / math.pi

#: Largest ``filter.constraint_update_every`` (``--constraint-update-every``) accepted: a
#: K beyond it leaves a mechanism's constraints out for seconds at usual rates.
MAX_CONSTRAINT_UPDATE_EVERY = 1000
