"""Where the real TCMA development recordings are (``shared/real/tcma``, beside the repo).

CI clones the repository with a copy of ``shared/`` beside it; a developer's checkout has
it at ``/work/shared``. Tests on the full recordings skip where neither is present; the
slice in ``tests/data/tcma`` (first seconds of both trials) is always there.
"""

from __future__ import annotations

from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
_CANDIDATES = (REPO.parent / "shared" / "real" / "tcma", Path("/work/shared/real/tcma"))
REAL_TCMA: Path = next((p for p in _CANDIDATES if p.is_dir()), _CANDIDATES[0])
"""The folder of the full recordings (may not exist: tests then skip)."""


def real_imu_logs() -> list[Path]:
    """Every unit's log of the full recordings, sorted; empty where they are absent."""
    return sorted(REAL_TCMA.glob("*/run/*imu*.csv"))
