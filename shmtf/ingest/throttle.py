"""ReportThrottle: say a repeated error at most once per period, counting the ones held back.

The writer keeps running through bad messages; what it logs about them must not flood the
journal when a publisher sends garbage a thousand times a second.
"""

from __future__ import annotations

import time

__all__ = ["ReportThrottle"]


class ReportThrottle:
    """One report per ``period_s``; the others are counted and mentioned in the next one."""

    def __init__(self, period_s: float = 5.0) -> None:
        self.period_s = period_s
        self._held = 0
        self._last = -float("inf")

    def admit(self) -> str | None:
        """None if this one is held back; else the suffix for the report (the count held)."""
        now = time.monotonic()
        if now - self._last < self.period_s:
            self._held += 1
            return None
        extra = f" ({self._held} more since the last report)" if self._held else ""
        self._held, self._last = 0, now
        return extra
