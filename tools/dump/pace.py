"""When ``--watch`` redraws: on its interval while data flows, at once when a quiet segment changes.

The writer bumps the header's notify word (a futex, docs/format.md "Notify word") after every
store, clear and state change, and wakes every process sleeping on it. ``--watch`` keeps one
read-only mapping of the segment open between refreshes and sleeps on that word
(:meth:`shmtf._core.Reader.wait_notify`: one ``FUTEX_WAIT`` for the whole wait, no polling),
so that:

* while the segment keeps changing (a live ``/tf``; see :meth:`Pacer.refreshing`), the table
  is redrawn every ``--interval``, the window the rates are measured over, as tf2_monitor
  prints on a period;
* when nothing changed since the previous refresh began, the watch sleeps on the word until the
  writer stores something (a frame appears, a publisher starts, the writer stops or is
  replaced) and redraws then, without waiting for the end of the interval; but not sooner
  than :meth:`Pacer.min_gap_s` after the previous refresh (half the interval, at most 1 s):
  a table redrawn faster cannot be read, and rates over a shorter time are noise (a busy
  segment can look quiet for the few milliseconds the first refresh takes to draw);
* at the latest every ``--interval``, it redraws anyway, so that ages keep moving and a
  writer that died (it bumps nothing) shows as stale.

An idle watch therefore sleeps in the kernel for a whole interval at a time. Without a
segment (no writer yet, or one being replaced) there is no word to sleep on: the watch then
looks for the segment every :data:`PROBE_S` seconds, a timed retry.
"""

from __future__ import annotations

import time
from typing import NamedTuple

from shmtf.reader.attach import Attachment

from shmtf import _core
from shmtf.errors import SegmentError

__all__ = ["COALESCE_S", "MAX_MIN_GAP_S", "PROBE_S", "Change", "Pacer", "SegmentChanges"]

#: How often a watch looks for a segment that does not exist (there is no word to wait on).
PROBE_S = 0.25
#: The longest an early redraw (a quiet segment changed) waits after the previous refresh.
MAX_MIN_GAP_S = 1.0
#: After a quiet segment's first change, how long the watch lets the rest of that burst land
#: (one ``/tf`` message is several stores, ``/tf_static`` often dozens) before it redraws.
COALESCE_S = 0.02


class Change(NamedTuple):
    """Where the segment stands: which incarnation of it, and its notify word."""

    incarnation: int
    word: int


class SegmentChanges:
    """The notify word of segment ``name``, mapped read-only and kept open between refreshes.

    The mapping follows the writer: when its segment is superseded by a new writer's (which
    bumps the old word, so a waiting watch wakes), the next :meth:`now` maps the new one.
    """

    def __init__(self, name: str) -> None:
        self._name = name
        self._att: Attachment | None = None

    def _reader(self) -> _core.Reader | None:
        """The current segment's reader, (re)mapping it as needed; None without a segment."""
        att = self._att
        reader = att.reader if att is not None else None
        if reader is not None and reader.state() != _core.STATE_SUPERSEDED:
            return reader
        try:
            att = att or Attachment(self._name)
            reader = att.connect(0.0)
        except (SegmentError, OSError, ValueError):  # absent, being created, unreadable
            self.close()
            return None
        self._att = att
        return reader

    def now(self) -> Change | None:
        """The segment's incarnation and notify word now; None when there is no segment."""
        reader = self._reader()
        if reader is None:
            return None
        try:
            return Change(int(reader.incarnation), int(reader.notify_word()))
        except ValueError:  # released under us
            return None

    def wait(self, since: Change | None, seconds: float) -> bool:
        """Sleep until the segment differs from ``since`` or ``seconds`` pass; whether it did.

        A segment appearing, disappearing or being replaced counts as a change.
        """
        deadline = time.monotonic() + max(0.0, seconds)
        while True:
            current = self.now()
            if current != since:
                return True
            left = deadline - time.monotonic()
            if left <= 0:
                return False
            att = self._att
            reader = att.reader if att is not None else None
            if current is None or reader is None:
                time.sleep(min(left, PROBE_S))  # no segment: nothing to sleep on but the clock
                continue
            try:
                reader.wait_notify(current.word & 0xFFFFFFFF, int(left * 1e9))
            except ValueError:  # released under us: look again
                continue

    def close(self) -> None:
        """Unmap the segment."""
        if self._att is not None:
            self._att.close()
            self._att = None


class Pacer:
    """When the next ``--watch`` refresh is due, by the rules in this module's docstring.

    Call :meth:`refreshing` as each refresh begins (before its snapshot) and :meth:`sleep`
    after it is drawn.
    """

    def __init__(self, changes: SegmentChanges, interval_s: float) -> None:
        self._changes = changes
        self._interval = interval_s
        self._next_at = time.monotonic()
        self._began = self._next_at  # when the latest refresh began
        self._this: Change | None = None  # the segment as the latest refresh began
        self._since: Change | None = None  # what it is compared with to tell flowing data
        self._settled: Change | None = None  # the segment once an early wake's burst landed
        self._started = self._woke = False

    def refreshing(self) -> None:
        """A refresh begins: remember where the segment stands (a store after this is new).

        Data flows when the segment changed between the start of the previous refresh and
        this one's; after an early refresh, between the end of the burst that woke it and this
        refresh (one event, a frame appearing, is not a flow); the first refresh counts as
        quiet.
        """
        state = self._changes.now()
        self._began = time.monotonic()
        if not self._started:
            self._since = state
        else:
            self._since = self._settled if self._woke else self._this
        self._this, self._started, self._woke = state, True, False

    @property
    def min_gap_s(self) -> float:
        """The least time from one refresh to an early one: half the interval, at most 1 s."""
        return min(self._interval / 2, MAX_MIN_GAP_S)

    def sleep(self) -> bool:
        """Sleep until the next refresh is due; whether it came early (a quiet segment changed).

        While data flows (:meth:`refreshing`), the next refresh is one interval after this
        one. Otherwise the watch sleeps on the notify word until the segment differs from
        what this refresh showed, which may already be the case (a store while it was drawn).
        """
        self._next_at = max(self._next_at + self._interval, time.monotonic())
        left = self._next_at - time.monotonic()
        if self._this != self._since:
            time.sleep(max(0.0, left))
            return False
        if not self._changes.wait(self._this, left):
            return False
        time.sleep(COALESCE_S)
        self._settled, self._woke = self._changes.now(), True
        time.sleep(max(0.0, self._began + self.min_gap_s - time.monotonic()))
        self._next_at = time.monotonic()  # the interval runs from this refresh
        return True
