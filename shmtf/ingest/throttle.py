"""ReportThrottle's old home: it lives in :mod:`shmtf.throttle` (the reader's refusals use it too).

Re-exported here so that the writer's imports stay as they are.
"""

from __future__ import annotations

from shmtf.throttle import ReportThrottle

__all__ = ["ReportThrottle"]
