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

    from shmtf.reader.inspect import SegmentSnapshot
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
    """What one ``--watch`` session remembers between refreshes."""

    def __init__(self) -> None:
        self._incarnation: int | None = None
        self._inserts: dict[str, int] = {}
        self._taken_ns = 0
        self._max_delay: dict[str, float] = {}

    def update(self, snap: SegmentSnapshot, rows: Sequence[FrameRow], now_ns: int) -> None:
        """Fill ``observed_hz``, ``delay_s`` and ``max_delay_s`` of ``rows`` from this refresh.

        ``now_ns`` is this refresh's CLOCK_MONOTONIC time, which the rates are taken over.
        """
        incarnation = int(snap.header["incarnation"])
        if incarnation != self._incarnation:  # a new writer: counts from the old one mean nothing
            self._incarnation, self._inserts, self._max_delay = incarnation, {}, {}
            self._taken_ns = 0
        dt = (now_ns - self._taken_ns) / 1e9 if self._taken_ns else 0.0
        for row in rows:
            before = self._inserts.get(row.name)
            if row.kind == "dynamic" and before is not None and dt > 0:
                row.observed_hz = max(0, row.inserts - before) / dt
            if row.kind == "dynamic":
                row.delay_s = arrival_delay_s(snap, row)
            if row.delay_s is not None:
                worst = max(self._max_delay.get(row.name, row.delay_s), row.delay_s)
                self._max_delay[row.name] = worst
                row.max_delay_s = worst
            self._inserts[row.name] = row.inserts
        self._taken_ns = now_ns
