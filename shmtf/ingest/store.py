"""TransformStore: the segment as a tf2 buffer you write into.

Inserts follow tf2's ``BufferCore::setTransform`` exactly (leading '/'
stripped, sorted insert, exact copies dropped, old data refused, pruning,
per-sample parents, static/dynamic switches dropping history, tf2's
validation tags). Every refusal is counted in the segment header by reason and
logged, rate-limited; the store keeps going.
"""

from __future__ import annotations

import contextlib
import logging
import os
import threading
import time
from collections.abc import Iterable, Sequence
from typing import TYPE_CHECKING, Any

from shmtf import _core
from shmtf.errors import MalformedMessageError
from shmtf.refusals import REASONS, RefusalReporter
from shmtf.segment import Capacities, Mapping, create_segment, unlink_segment
from shmtf.stamps import stamp_to_ns

if TYPE_CHECKING:
    from types import TracebackType

__all__ = ["DEFAULT_HEARTBEAT_HZ", "REJECTION_REASONS", "TransformStore"]

log = logging.getLogger("shmtf.writer")

#: Reason names as counted in the header; index 0 means "stored" (owned by shmtf.refusals).
REJECTION_REASONS: tuple[str, ...] = REASONS
_STORED = 0
_DUPLICATE = REJECTION_REASONS.index("TF_DUPLICATE")
_MALFORMED = REJECTION_REASONS.index("TF_MALFORMED_MESSAGE")

#: Header clock and heartbeat rate; readers call a writer stale after 1 s without one.
DEFAULT_HEARTBEAT_HZ = 20.0

_NAME_CHECK_PERIOD_S = 1.0  # how often a heartbeat looks whether the name still points here


class TransformStore:
    """The writer's handle on a segment: tf2's ``setTransform`` into shared memory.

    Create one with :meth:`create`. There is one writer per segment: a second
    ``create`` on a segment whose writer is alive raises ``WriterRunningError``.
    A daemon thread keeps the header's heartbeat fresh (``heartbeat_hz``) so
    that readers can tell a live writer from a dead one.
    """

    def __init__(self, mapping: Mapping, writer: _core.Writer, caps: Capacities) -> None:
        self._mapping = mapping
        self._writer = writer
        self.capacities = caps
        self._refusals = RefusalReporter(log)
        self._lock = threading.Lock()
        self._closed = False
        self._clock_ns: int | None = None
        self._clock_kind = _core.CLOCK_SYSTEM
        self._stop = threading.Event()
        self._beat: threading.Thread | None = None
        self._name_checked = 0.0
        self._name_lost: str | None = None

    @classmethod
    def create(
        cls,
        name: str | None = None,
        *,
        max_frames: int = Capacities.max_frames,
        ring_capacity: int = Capacities.ring_capacity,
        name_capacity: int = Capacities.name_capacity,
        cache_time_ns: int = Capacities.cache_time_ns,
        heartbeat_hz: float = DEFAULT_HEARTBEAT_HZ,
    ) -> TransformStore:
        """Create a new incarnation of segment ``name`` (default: from ``ROS_DOMAIN_ID``).

        Args:
            name: POSIX shared-memory name; see :func:`shmtf.naming.default_segment_name`.
            max_frames: frames the segment can hold, parents included.
            ring_capacity: samples kept per dynamic frame; a full ring drops its oldest.
            name_capacity: longest frame name in bytes (a multiple of 8).
            cache_time_ns: tf2's cache time: how much history a dynamic frame keeps.
            heartbeat_hz: rate of the heartbeat thread; 0 disables it (call :meth:`heartbeat`).

        Raises:
            WriterRunningError: another live writer owns the segment.
        """
        if isinstance(cache_time_ns, float):
            raise TypeError("cache_time_ns must be integer nanoseconds")
        caps = Capacities(
            int(max_frames), int(ring_capacity), int(name_capacity), int(cache_time_ns)
        )
        mapping, writer = create_segment(name, caps)
        store = cls(mapping, writer, caps)
        store.heartbeat()
        if heartbeat_hz > 0:
            store._beat = threading.Thread(
                target=store._beat_loop,
                args=(1.0 / heartbeat_hz,),
                name="shmtf-heartbeat",
                daemon=True,
            )
            store._beat.start()
        log.info(
            "created segment %s (%.1f MB: %d frames, %d samples per frame, cache %.1f s)",
            mapping.name,
            caps.segment_size() / 1e6,
            caps.max_frames,
            caps.ring_capacity,
            caps.cache_time_ns / 1e9,
        )
        return store

    # ------------------------------------------------------------------ writing

    def set_transform(
        self,
        parent_or_msg: Any,
        child_or_authority: str = "",
        stamp_ns: Any = None,
        translation: Sequence[float] | None = None,
        rotation: Sequence[float] | None = None,
        *,
        static: bool = False,
        authority: str = "",
    ) -> bool:
        """Store one transform; return whether it was stored.

        Two forms:

        * ``set_transform(parent, child, stamp_ns, translation, rotation, *, static=False,
          authority="")``: the transform that maps points in ``child`` into ``parent`` at
          ``stamp_ns`` (int nanoseconds), translation (x, y, z) in metres, rotation a
          quaternion (x, y, z, w);
        * ``set_transform(transform_stamped, authority)``: tf2's form, with a
          ``geometry_msgs/TransformStamped``.

        A refused transform is counted by reason and logged; nothing else changes.

        Raises:
            ValueError: ``stamp_ns`` is one a ``builtin_interfaces/Time`` cannot carry (int32
                seconds: ``_core.STAMP_MIN`` to ``_core.STAMP_MAX`` ns). In the message form such
                a stamp (a ``nanosec`` past 10^9 at the largest ``sec``) is counted as
                ``TF_MALFORMED_MESSAGE`` and logged instead, as the CDR path does.
        """
        if translation is None and rotation is None and stamp_ns is None:
            return self._set_msg(parent_or_msg, child_or_authority or authority, static)
        if translation is None or rotation is None:
            raise TypeError(
                "set_transform(parent, child, stamp_ns, translation, rotation) needs all five"
            )
        stamp = stamp_to_ns(stamp_ns, "stamp_ns")
        tx, ty, tz = translation
        qx, qy, qz, qw = rotation
        return self._store(
            str(parent_or_msg),
            str(child_or_authority),
            stamp,
            float(tx),
            float(ty),
            float(tz),
            float(qx),
            float(qy),
            float(qz),
            float(qw),
            static,
            authority,
        )

    def set_transform_static(self, transform_stamped: Any, authority: str = "") -> bool:
        """tf2's ``setTransformStatic``: store a ``TransformStamped`` as a static transform."""
        return self._set_msg(transform_stamped, authority, True)

    def _set_msg(self, msg: Any, authority: str, static: bool) -> bool:
        tr, rot = msg.transform.translation, msg.transform.rotation
        stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        if not _core.STAMP_MIN <= stamp <= _core.STAMP_MAX:  # a message is counted, not raised
            with self._lock:
                self._check_open()
                self._writer.reject(_MALFORMED)
            self._refusals.malformed(
                f"stamp {stamp} ns of child_frame_id {str(msg.child_frame_id)!r} is out of range"
            )
            return False
        return self._store(
            msg.header.frame_id,
            msg.child_frame_id,
            stamp,
            tr.x,
            tr.y,
            tr.z,
            rot.x,
            rot.y,
            rot.z,
            rot.w,
            static,
            authority,
        )

    def _store(
        self,
        parent: str,
        child: str,
        stamp: int,
        tx: float,
        ty: float,
        tz: float,
        qx: float,
        qy: float,
        qz: float,
        qw: float,
        static: bool,
        authority: str,
    ) -> bool:
        with self._lock:
            self._check_open()
            reason, every = self._writer.set_transform(
                parent, child, stamp, tx, ty, tz, qx, qy, qz, qw, static, authority
            )
        if reason == _STORED:
            return True
        if reason == _DUPLICATE:  # tf2 drops it silently and reports success
            return True
        self._refusals.refused(
            reason,
            every,
            parent=parent,
            child=child,
            authority=authority,
            stamp_ns=stamp,
            translation=(tx, ty, tz),
            rotation=(qx, qy, qz, qw),
        )
        return False

    def set_transforms(
        self, msgs: Iterable[Any], authority: str = "", *, static: bool = False
    ) -> int:
        """Store each ``TransformStamped`` of an iterable (a TFMessage's ``transforms``).

        Returns how many were stored.
        """
        with self._lock:
            self._check_open()
            self._writer.count_message()
        return sum(self._set_msg(m, authority, static) for m in msgs)

    def ingest_cdr(
        self, data: bytes | bytearray | memoryview, *, static: bool, authority: str = ""
    ) -> int:
        """Store every transform of a serialized ``tf2_msgs/msg/TFMessage``; return how many.

        This is the writer's fast path: the C core parses the CDR bytes straight
        into the segment. A malformed buffer is counted (``TF_MALFORMED_MESSAGE``),
        logged and dropped whole; this method then returns 0.
        """
        rejects: list[tuple[int, Any, Any, int]] = []
        try:
            with self._lock:
                self._check_open()
                stored = int(self._writer.ingest_cdr(data, static, authority, rejects))
        except MalformedMessageError as exc:
            self._refusals.malformed(str(exc))
            return 0
        for reason, child, parent, every in rejects:
            self._refusals.refused(
                reason, every, parent=str(parent), child=str(child), authority=authority
            )
        return stored

    @property
    def core_writer(self) -> _core.Writer:
        """The C writer (for ``shmtf._rclloop``, which stores into it under its own mutex)."""
        self._check_open()
        return self._writer

    def report_refusal(
        self, reason: int, child: bytes, parent: bytes, every: int, why: str = ""
    ) -> None:
        """Log a refusal made outside Python (the C take loop): rate-limited, as any other."""
        if reason == _MALFORMED:
            self._refusals.malformed(why)
            return
        name = lambda b: b.decode("utf-8", "backslashreplace")  # noqa: E731
        self._refusals.refused(reason, every, parent=name(parent), child=name(child), authority="")

    def report_unlisted(self, reason: int, count: int) -> None:
        """Count refusals the C take loop could not list one by one (its report ring was full):
        the next report of that reason, or :meth:`periodic_reports`, gives their number."""
        self._refusals.unlisted(reason, count)

    def periodic_reports(self) -> None:
        """Log every reason with refusals held back once its period is over (with their count),
        and say so when the segment's name was taken from this writer. The writer's timer calls
        this at its heartbeat rate."""
        self._refusals.periodic()
        self._watch_name()

    # ------------------------------------------------------------------ housekeeping

    def clear(self) -> None:
        """Drop every dynamic frame's history, as tf2's ``BufferCore::clear`` (static ones stay)."""
        with self._lock:
            self._check_open()
            self._writer.clear()

    def set_clock(self, now_ns: int | None, *, sim: bool = False) -> None:
        """Set the writer's ROS time published in the header (``None``: follow the system clock)."""
        self._clock_ns = now_ns
        self._clock_kind = _core.CLOCK_SIM if sim else _core.CLOCK_SYSTEM
        self.heartbeat()

    def heartbeat(self) -> None:
        """Refresh the heartbeat and the writer's time in the header."""
        now = self._clock_ns if self._clock_ns is not None else time.time_ns()
        with self._lock:
            if not self._closed:
                self._writer.heartbeat(now, self._clock_kind)
        self._watch_name()

    def _watch_name(self) -> None:
        """Say so when the segment's name is taken from this writer (removed, or given to
        another file: another writer's, say), and when it is back; at most once a second."""
        mono = time.monotonic()
        if self._closed or mono - self._name_checked < _NAME_CHECK_PERIOD_S:
            return
        self._name_checked = mono
        lost = self._mapping.name_taken()
        if lost is not None and lost != self._name_lost:
            log.error("%s; this writer (pid %d) keeps writing its own segment", lost, os.getpid())
        elif lost is None and self._name_lost is not None:
            log.info("segment name %s points at this writer's segment again", self._mapping.name)
        self._name_lost = lost

    def _beat_loop(self, period: float) -> None:
        while not self._stop.wait(period):
            with contextlib.suppress(ValueError):
                self.heartbeat()

    def counters(self) -> dict[str, int]:
        """Transforms stored, overwritten, clears, messages, and rejections by reason."""
        with self._lock:
            self._check_open()
            head = self._writer.header()
        out = {k: int(head[k]) for k in ("stored", "overwritten", "clears", "messages")}
        out.update({k: int(v) for k, v in head["rejected"].items()})
        return out

    def header(self) -> dict[str, Any]:
        """The raw header fields (see docs/format.md)."""
        with self._lock:
            self._check_open()
            return dict(self._writer.header())

    @property
    def name(self) -> str:
        """The segment's POSIX shared-memory name."""
        return self._mapping.name

    def _check_open(self) -> None:
        if self._closed:
            raise ValueError(f"TransformStore for {self._mapping.name!r} is closed")

    def close(self) -> None:
        """Mark the segment closed and let go of it. Readers keep the last data."""
        if self._closed:
            return
        self._stop.set()
        if self._beat is not None:
            self._beat.join(timeout=2.0)
        with self._lock:
            self._writer.set_state(_core.STATE_CLOSED)
            self._writer.release()
            self._closed = True
        self._mapping.close()

    def unlink(self) -> None:
        """Remove the segment's name (tests and tools; a writer leaves it for readers)."""
        unlink_segment(self._mapping.name)

    def __enter__(self) -> TransformStore:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()
