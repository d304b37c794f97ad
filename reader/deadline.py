"""Timeouts of lookups and ``can_transform``, measured on the writer's ROS time.

tf2_ros waits on its node's clock, so with ``use_sim_time`` a timeout follows sim time: a
paused simulation pauses it. A shmtf Buffer has no clock of its own; the writer publishes its
ROS time in the segment header at its heartbeat rate (``Reader.clock()``), and a
:class:`Deadline` accumulates time poll by poll in whichever base applies at that poll:

============================================  ===============================================
the writer, at this poll                      what the poll adds to the elapsed time
============================================  ===============================================
alive (``health.writer_status``) on sim time  how far its sim clock moved since the last
                                              poll (nothing if it stood still or went back)
on system time, or not alive (a dead          ``CLOCK_MONOTONIC`` since the last poll (a dead
writer's clock does not move), or none        writer's clock would never end the wait)
============================================  ===============================================
"""

from __future__ import annotations

import time
from typing import NamedTuple

from shmtf.reader.health import WriterStatus, writer_status

from shmtf import _core

__all__ = ["Deadline", "WriterClock"]


class WriterClock(NamedTuple):
    """What the header says about the writer's time, read in one go (``Reader.clock``)."""

    heartbeat_mono_ns: int
    writer_time_ns: int
    clock_kind: int
    state: int


class Deadline:
    """A timeout of ``seconds`` on the writer's ROS time (see the module's table)."""

    __slots__ = ("_mono", "_sim", "elapsed_ns", "timeout_ns")

    def __init__(self, seconds: float) -> None:
        self.timeout_ns = int(seconds * 1e9)
        self.elapsed_ns = 0
        self._mono = time.monotonic_ns()
        self._sim: int | None = None

    def expired(self, clock: WriterClock | None) -> bool:
        """Account for the time since the last call; whether the timeout has passed.

        ``clock`` is None when no writer's segment is read (no segment yet: wall time).
        """
        mono = time.monotonic_ns()
        sim = False
        if clock is not None and clock.clock_kind == _core.CLOCK_SIM:
            age_s = (mono - clock.heartbeat_mono_ns) / 1e9
            sim = writer_status(clock.state, age_s) is WriterStatus.ALIVE
        if sim:
            assert clock is not None
            if self._sim is not None and clock.writer_time_ns > self._sim:
                self.elapsed_ns += clock.writer_time_ns - self._sim
            self._sim = clock.writer_time_ns
        else:
            self.elapsed_ns += mono - self._mono
            self._sim = None
        self._mono = mono
        return self.elapsed_ns >= self.timeout_ns

    def left_s(self) -> float:
        """Seconds of the timeout not yet accounted for (a sleep bound, not a deadline)."""
        return max(0.0, (self.timeout_ns - self.elapsed_ns) / 1e9)
