"""The Buffer's fallback: an in-process /tf listener for while no shmtf writer runs.

A node built with ``shmtf.Buffer(node=self, fallback=True)`` keeps working on a
machine where nobody started ``shmtf-writer``: the Buffer then subscribes to
``/tf`` and ``/tf_static`` itself, on the node it was given, exactly as a
tf2_ros TransformListener would, and answers lookups from what it received.

To keep tf2's semantics without a second implementation, the fallback is the
writer in miniature: a :class:`~shmtf.ingest.listener.StoreListener` (same QoS,
raw CDR ingest, same time rules) feeding a private
:class:`~shmtf.ingest.store.TransformStore`, which the Buffer reads through
the same C reader as the shared segment. The private segment's name is
unlinked as soon as the Buffer has mapped it, so nothing is left in
``/dev/shm`` whatever happens to the process.

A steady timer on the node probes the shared segment once a second. When a
writer is alive there, and either it already knows every frame the fallback
knows or it has been alive for ``settle_s`` (static transforms take a moment to
arrive over DDS), the Buffer switches back to it and the fallback's
subscriptions and store go away.

This module imports rclpy (through the listener) only when a fallback starts.
"""

from __future__ import annotations

import os
import secrets
import time
from collections.abc import Callable, Iterable
from typing import TYPE_CHECKING, Any

from shmtf.reader.health import WriterStatus, writer_status

from shmtf import _core
from shmtf.errors import SegmentError
from shmtf.segment import open_segment, unlink_segment
from shmtf.visibility import FALLBACK_PREFIX

if TYPE_CHECKING:
    from shmtf.ingest.listener import StoreListener
    from shmtf.ingest.store import TransformStore

__all__ = ["Fallback", "WriterProbe", "probe_writer"]

#: How often the shared segment is probed while the fallback runs.
PROBE_PERIOD_S = 1.0
#: Switch back after a writer has been alive this long, even if it lacks some of our frames.
SETTLE_S = 5.0


class WriterProbe:
    """What a quick look at the shared segment found: a live writer (and its pid and frames)?"""

    def __init__(self, alive: bool, pid: int = 0, frames: frozenset[str] = frozenset()) -> None:
        self.alive = alive
        self.pid = pid
        self.frames = frames


def probe_writer(name: str) -> WriterProbe:
    """Map segment ``name`` briefly: is its writer alive (``health.writer_status`` says so)?"""
    try:
        mapping = open_segment(name)
    except SegmentError:
        return WriterProbe(False)
    try:
        if mapping.map[: len(_core.MAGIC)] != _core.MAGIC:
            return WriterProbe(False)
        reader = _core.Reader(mapping.map)
        try:
            age_s = (time.monotonic_ns() - int(reader.clock()[0])) / 1e9
            if writer_status(int(reader.state() or 0), age_s) is not WriterStatus.ALIVE:
                return WriterProbe(False)
            head = reader.header()
            return WriterProbe(True, int(head["writer_pid"]), frozenset(reader.frame_names()))
        finally:
            reader.release()
    except (SegmentError, ValueError):
        return WriterProbe(False)
    finally:
        mapping.close()


class Fallback:
    """A private segment fed by an in-process listener on ``node``.

    Args:
        node: the rclpy node to subscribe on; it must be spun for anything to arrive.
        shared_name: the shared segment to watch for a writer.
        on_writer_alive: called (from the node's executor) with the probe once the
            Buffer should switch back; it returns whether it did, and then
            calls :meth:`close`.
        known_frames: the frames the fallback has so far (the Buffer reads them).
        cache_time_ns: history the private store keeps (tf2_ros Buffer's cache_time).
    """

    def __init__(
        self,
        node: Any,
        shared_name: str,
        on_writer_alive: Callable[[WriterProbe], bool],
        known_frames: Callable[[], Iterable[str]],
        *,
        cache_time_ns: int = 10_000_000_000,
        probe_period_s: float = PROBE_PERIOD_S,
        settle_s: float = SETTLE_S,
    ) -> None:
        from rclpy.clock import Clock
        from rclpy.clock_type import ClockType

        from shmtf.ingest.listener import StoreListener
        from shmtf.ingest.store import TransformStore

        self.node = node
        self.shared_name = shared_name
        self.private_name = f"{FALLBACK_PREFIX}{os.getpid()}_{secrets.token_hex(6)}"
        self._on_writer_alive = on_writer_alive
        self._known_frames = known_frames
        self._settle_ns = int(settle_s * 1e9)
        self._alive_since: int | None = None
        self._closed = False
        self.store: TransformStore = TransformStore.create(
            self.private_name, cache_time_ns=int(cache_time_ns), heartbeat_hz=0
        )
        self.listener: StoreListener | None = None
        self._timer: Any = None
        try:
            self.listener = StoreListener(node, self.store, raw=True)
            self._timer = node.create_timer(
                probe_period_s, self.probe, clock=Clock(clock_type=ClockType.STEADY_TIME)
            )
        except BaseException:
            self.close()
            raise

    def forget_name(self) -> None:
        """Unlink the private segment's name (call once it is mapped: mappings stay valid)."""
        unlink_segment(self.private_name)

    def probe(self) -> None:
        """Timer callback: switch the Buffer back once the shared writer is up and caught up."""
        if self._closed:
            return
        found = probe_writer(self.shared_name)
        if not found.alive:
            self._alive_since = None
            return
        now = time.monotonic_ns()
        if self._alive_since is None:
            self._alive_since = now
        caught_up = frozenset(self._known_frames()) <= found.frames
        if (caught_up or now - self._alive_since >= self._settle_ns) and self._on_writer_alive(
            found
        ):
            self.close()

    def close(self) -> None:
        """Destroy the subscriptions and the timer, mark the private segment closed, unlink it."""
        if self._closed:
            return
        self._closed = True
        if self._timer is not None:
            self.node.destroy_timer(self._timer)
            self._timer = None
        if self.listener is not None:
            self.listener.close()
            self.listener = None
        self.store.close()
        unlink_segment(self.private_name)
