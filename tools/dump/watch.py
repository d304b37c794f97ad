"""``--watch``: what only changes over time: rates seen between refreshes, and arrival delays.

A single snapshot gives tf2's rate (samples held over the time they span) and
each frame's age. Watching adds what tf2_monitor reports: how many samples
the writer accepted per second since the last refresh, and how late samples
arrived, with the worst delay seen. The state follows the writer across
restarts: a new incarnation starts the counts again.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from collections.abc import Sequence

    from shmtf.reader.health import SegmentSnapshot
    from shmtf.tools.dump.model import FrameRow

__all__ = ["WatchState", "arrival_delay_s"]


def arrival_delay_s(snap: SegmentSnapshot, row: FrameRow) -> float | None:
    """How late the newest sample of a dynamic frame arrived, in seconds of the writer's clock.

    The writer's ROS time is known at its heartbeat; the sample arrived
    ``heartbeat_mono_ns - last_insert_mono_ns`` earlier on the monotonic clock,
    so its arrival time is estimated as the heartbeat's ROS time minus that
    (exact with system time; with simulated time it assumes /clock runs at 1x).
    """
    if row.newest_ns is None or row.last_insert_mono_ns <= 0:
        return None
    since_insert = int(snap.header["heartbeat_mono_ns"]) - row.last_insert_mono_ns
    return (snap.writer_time_ns - since_insert - row.newest_ns) / 1e9


class WatchState:
    """What one ``--watch`` session remembers between refreshes.

    Args:
        min_window_s: the shortest time a rate is measured over. A refresh that comes soon
            after the previous one (``--watch`` redraws at once when a quiet segment changes)
            measures its rates from an earlier refresh instead, one at least this old; with
            none that old, it shows no rate rather than one sample over a few milliseconds.
    """

    def __init__(self, min_window_s: float = 0.0) -> None:
        self._incarnation: int | None = None
        self._min_window_ns = int(min_window_s * 1e9)
        self._seen: list[tuple[int, dict[str, int]]] = []  # (taken_ns, inserts), oldest first
        self._max_delay: dict[str, float] = {}

    def _since(self, now_ns: int) -> tuple[int, dict[str, int]] | None:
        """The newest earlier refresh at least the minimum window ago (older ones are dropped)."""
        window = self._min_window_ns
        old = [k for k, (taken, _) in enumerate(self._seen) if now_ns - taken >= window]
        if not old:
            return None
        del self._seen[:old[-1]]
        return self._seen[0]

    def update(self, snap: SegmentSnapshot, rows: Sequence[FrameRow], now_ns: int) -> None:
        """Fill ``observed_hz``, ``delay_s`` and ``max_delay_s`` of ``rows`` from this refresh.

        ``now_ns`` is this refresh's CLOCK_MONOTONIC time, which the rates are taken over.
        """
        incarnation = int(snap.header["incarnation"])
        if incarnation != self._incarnation:  # a new writer: counts from the old one mean nothing
            self._incarnation, self._seen, self._max_delay = incarnation, [], {}
        since = self._since(now_ns)
        taken_ns, inserts = since if since is not None else (0, {})
        dt = (now_ns - taken_ns) / 1e9 if taken_ns else 0.0
        for row in rows:
            before = inserts.get(row.name)
            if row.kind == "dynamic" and before is not None and dt > 0:
                row.observed_hz = max(0, row.inserts - before) / dt
            if row.kind == "dynamic":
                row.delay_s = arrival_delay_s(snap, row)
            if row.delay_s is not None:
                worst = max(self._max_delay.get(row.name, row.delay_s), row.delay_s)
                self._max_delay[row.name] = worst
                row.max_delay_s = worst
        self._seen.append((now_ns, {row.name: row.inserts for row in rows}))
