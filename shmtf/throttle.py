"""ReportThrottle: say a repeated error at most once per period, counting the ones held back.

The writer keeps running through bad messages; what it logs about them must not flood the
journal when a publisher sends garbage a thousand times a second. One throttle serves every
rate-limited report of the writer, and the refusals of writer and Buffer alike
(``shmtf/refusals.py``): each report has a key (a rejection reason, say), and each key gets its
own period and its own count of reports held back.
"""

from __future__ import annotations

import math
import time
from collections.abc import Hashable

__all__ = ["ReportThrottle"]


class ReportThrottle:
    """One report per key per ``period_s``; the others are counted and named in the next one."""

    def __init__(self, period_s: float = 5.0) -> None:
        self.period_s = period_s
        self._last: dict[Hashable, float] = {}
        self._held: dict[Hashable, int] = {}

    def admit(self, key: Hashable = None) -> str | None:
        """None if this report is held back; else the suffix for it (the count held back)."""
        now = time.monotonic()
        if now - self._last.get(key, -math.inf) < self.period_s:
            self._held[key] = self._held.get(key, 0) + 1
            return None
        held = self._held.pop(key, 0)
        self._last[key] = now
        return f" ({held} more since the last report)" if held else ""

    def hold(self, key: Hashable, count: int) -> None:
        """Count ``count`` reports of ``key`` as held back without offering them (reports lost
        before they reached the throttle, whose number is known)."""
        if count > 0:
            self._held[key] = self._held.get(key, 0) + count

    def due(self) -> list[tuple[Hashable, int]]:
        """Keys with reports held back whose period is over, and how many; each is then
        counted as reported now. So every key that occurred reaches the log at least once
        per period with its count, even when no later report of it comes to carry the count."""
        now = time.monotonic()
        out = [
            (key, held)
            for key, held in self._held.items()
            if held and now - self._last.get(key, -math.inf) >= self.period_s
        ]
        for key, _ in out:
            del self._held[key]
            self._last[key] = now
        return out
