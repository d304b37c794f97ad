"""Buffer: tf2_ros.Buffer's lookups, answered from the shared-memory segment.

Replacing tf2_ros is a two-line change::

    # from tf2_ros import Buffer, TransformListener
    from shmtf import Buffer
    self.buffer = Buffer(node=self)        # no TransformListener: the writer listens for everyone

Names, arguments, return types, exception classes and messages are tf2_ros's.
The fast path (:meth:`Buffer.lookup`, :meth:`Buffer.lookup_many`,
:meth:`Buffer.transform_points`) returns numpy arrays and needs no ROS at all.

Every transform returned maps points given in the *source* frame into the
*target* frame; quaternions are (x, y, z, w) as in ROS.
"""

from __future__ import annotations

import threading
import time as _time
from collections.abc import Callable
from typing import TYPE_CHECKING, Any, TypeVar

import numpy as np
from shmtf.reader.attach import Attachment, attach, detach
from shmtf.reader.buffer_core import BufferCoreMixin
from shmtf.reader.fallback import Fallback, WriterProbe, probe_writer
from shmtf.reader.health import STALE_AFTER_S, WriterStatus, writer_status
from shmtf.reader.local import LocalStore, empty_reader
from shmtf.reader.transform_objects import TransformMixin
from shmtf.reader.waiter import Check, TransformWaiter, notify_word, wait_for_change

from shmtf import _core
from shmtf.errors import (
    LookupException,
    SegmentError,
    SegmentNotFoundError,
    SegmentSupersededError,
    TransformException,
)
from shmtf.messages import to_transform_stamped
from shmtf.naming import normalize_segment_name
from shmtf.stamps import duration_to_seconds, stamp_to_ns

if TYPE_CHECKING:
    from types import TracebackType

    import numpy.typing as npt

__all__ = ["Buffer"]

T = TypeVar("T")

#: How long a Buffer waits at construction for the segment by default: not at all. A Buffer
#: made before the writer starts answers from its local transforms and attaches by itself.
DEFAULT_ATTACH_TIMEOUT = 0.0
_POLL_S = 0.001
_STALE_NS = int(STALE_AFTER_S * 1e9)
_DEFAULT_CACHE_NS = 10_000_000_000
_UNKNOWN = "does not exist"  # in tf2's messages about a frame it has not seen


class Buffer(TransformMixin, BufferCoreMixin, _core.BufferBase):
    """A tf2_ros-compatible transform buffer backed by the shmtf segment.

    Transforms set on the Buffer itself (``set_transform``, ``set_transform_static``)
    belong to it, as in tf2_ros, and are answered together with the shared segment: one
    chain may mix local and shared frames (see ``reader/local.py``).

    Start-up order does not matter: ``Buffer()`` does not fail when the writer is not up.
    Until the writer creates the segment the Buffer answers from its local transforms; a
    lookup of a frame it has not seen raises tf2's ``LookupException``, whose message adds
    that the shmtf writer is not running and how to start it; the Buffer attaches by itself
    once the segment exists, and ``timeout=`` on a lookup covers a writer that starts late.

    Args:
        cache_time: the history kept for local transforms (tf2_ros's cache_time,
            default 10 s); the shared segment's history is the writer's cache time.
        node: an rclpy node; optional, but needed for ``fallback=True``.
        name: segment name; default from ``$SHMTF_SEGMENT`` or ``ROS_DOMAIN_ID``.
        timeout: seconds to wait at construction for the segment to exist (the
            writer to start), default 0; with ``fallback=True``, for a segment whose
            writer is alive.
        require_writer: fail fast: raise ``SegmentNotFoundError`` if the segment
            does not exist within ``timeout`` (the behaviour before start-up
            independence, for those who want it).
        fallback: if no live writer turns up within ``timeout``, subscribe to
            ``/tf`` and ``/tf_static`` on ``node`` (as a tf2_ros TransformListener
            would) and answer from that, behind the same API, until a writer
            starts; then switch to the shared segment by itself (see
            ``reader/fallback.py``). ``cache_time`` then sets the history kept.

    Timeouts of lookups and ``can_transform`` are measured on the writer's ROS
    time: with a writer that follows ``/clock`` (``use_sim_time``), they follow
    sim time, as tf2_ros's do on the node's clock (while the writer's heartbeat
    is fresh; a dead writer's clock does not move, so wall time is used then).

    Raises:
        SegmentNotFoundError: with ``require_writer=True`` only: no writer created the
            segment within ``timeout``; the message says how to start it.
        SegmentCorruptError, SegmentVersionError: the segment exists but cannot be read.
    """

    def __init__(
        self,
        cache_time: Any = None,
        node: Any = None,
        *,
        name: str | None = None,
        timeout: float = DEFAULT_ATTACH_TIMEOUT,
        fallback: bool = False,
        require_writer: bool = False,
    ) -> None:
        if isinstance(cache_time, str):
            raise TypeError(
                "Buffer's first argument is cache_time (tf2_ros order); pass name= as a keyword"
            )
        self.node = node
        self._closed = False
        self._local: LocalStore | None = None
        cache_s = duration_to_seconds(cache_time, "cache_time") if cache_time is not None else 0.0
        self._cache_ns = int(cache_s * 1e9) if cache_s > 0 else _DEFAULT_CACHE_NS
        self._att: Attachment | None = None
        self._fallback: Fallback | None = None
        self._retired: Attachment | None = None  # the fallback's mapping, kept until close()
        self._swap = threading.Lock()
        self._waiter: TransformWaiter | None = None
        self._name = normalize_segment_name(name)
        self._fallback_mode = fallback
        seconds = duration_to_seconds(timeout)
        if not fallback:
            try:
                self._att = attach(self._name, seconds)
            except SegmentNotFoundError:  # absent, or still being created
                if require_writer:
                    raise
        else:
            if node is None:
                raise ValueError(
                    "fallback=True needs node=: the fallback listener subscribes on it"
                )
            self._att = _attach_alive(self._name, seconds)
            if self._att is None:
                self._start_fallback(cache_time, seconds)
        self._reader = None
        if self._att is not None:
            self._current()  # publishes the reader to the C fast path

    # ------------------------------------------------------------------ fallback

    def _start_fallback(self, cache_time: Any, waited_s: float) -> None:
        cache_s = duration_to_seconds(cache_time, "cache_time") if cache_time is not None else 0.0
        cache_ns = int(cache_s * 1e9) if cache_s > 0 else _DEFAULT_CACHE_NS
        fb = Fallback(
            self.node,
            self._name,
            self._leave_fallback,
            self._fallback_frames,
            cache_time_ns=cache_ns,
        )
        try:
            self._att = attach(fb.private_name, 1.0)
        except BaseException:
            fb.close()
            raise
        fb.forget_name()
        self._fallback = fb
        self.node.get_logger().warning(
            f"no live shmtf writer on {self._name} after {waited_s:g} s: answering lookups from an "
            "in-process /tf listener on this node until one starts (`shmtf-writer`, or "
            "`systemctl start shmtf-writer`)"
        )

    def _fallback_frames(self) -> list[str]:
        att = self._att
        reader = att.reader if att is not None else None
        return list(reader.frame_names()) if reader is not None else []

    def _leave_fallback(self, probe: WriterProbe) -> bool:
        """Fallback's timer callback: read the shared segment from now on; whether it did."""
        try:
            att = attach(self._name, 0.0)
        except SegmentError:
            return False  # gone again, or still being created: the next probe tries again
        with self._swap:
            if self._fallback is None:  # closed meanwhile
                detach(att)
                return False
            self._retired, self._att = self._att, att
            self._reader = None  # the next call links the new reader (and the local store)
            self._fallback = None
        self.node.get_logger().info(
            f"shmtf writer (pid {probe.pid}) is up on {self._name}: lookups read the shared "
            "segment again; the in-process listener is gone"
        )
        return True

    @property
    def fallback_active(self) -> bool:
        """Whether lookups are answered by the in-process listener (no shmtf writer yet)."""
        return self._fallback is not None

    # ------------------------------------------------------------ the writer's clock and health

    def _clock(self) -> tuple[int, int, int]:
        """``(heartbeat_mono_ns, writer_time_ns, clock_kind)`` from the header."""
        hb, wt, kind = self._call(lambda r: (r.shared or r).clock())  # the writer's, not ours
        return int(hb), int(wt), int(kind)

    def now_ns(self) -> int:
        """The writer's ROS time, integer nanoseconds: tf2_ros's ``node.get_clock().now()``.

        With a writer on sim time this is the ``/clock`` time it last wrote (at
        its heartbeat rate, 20 Hz by default); on system time it is the system
        clock, which is what the writer uses then.
        """
        _hb, wt, kind = self._clock()
        return wt if kind == _core.CLOCK_SIM else _time.time_ns()

    def writer_status(self) -> WriterStatus:
        """The health of the writer of the segment this Buffer reads (the fallback's: ALIVE).

        Raises:
            SegmentNotFoundError: no writer has created the segment yet.
        """
        current = self._current()
        if self._att is None:
            raise SegmentNotFoundError(self._not_running_note().strip("()"))
        reader = current.shared or current  # the segment's reader, not the local store's
        heartbeat_age_s = (_time.monotonic_ns() - int(reader.clock()[0])) / 1e9
        return writer_status(int(reader.state() or 0), heartbeat_age_s)

    # ------------------------------------------------------------------ plumbing

    def _current(self) -> _core.Reader:
        """The reader lookups go to, attaching or re-attaching first as needed.

        That is the shared segment's reader, or, once transforms were set on this Buffer,
        the local store's reader linked to it; before the writer is up, the local one alone.
        """
        if self._closed:
            raise ValueError("Buffer is closed")
        att = self._att
        if att is None and not self._fallback_mode:
            att = self._try_attach()
        base: _core.Reader | None = None
        if att is not None:
            base = att.reader
            if base is None:
                raise ValueError("Buffer is closed")
            if base.state() == _core.STATE_SUPERSEDED:
                base = att.reconnect()
        local = self._local
        if local is not None:
            local.link(base)
            reader = local.reader
        elif base is not None:
            reader = base
        else:
            reader = empty_reader()  # nothing shared, nothing set: tf2's errors
        with self._swap:
            if att is self._att:  # not switched to or from the fallback meanwhile
                self._reader = reader if base is not None else None
        return reader

    def _notify_reader(self) -> _core.Reader | None:
        """The reader whose notify word moves on new data: the attached segment's (the writer's,
        or the fallback's private one); None before any (waits then poll)."""
        att = self._att
        return att.reader if att is not None else None

    def _wait_bound(self, deadline: _Deadline) -> float:
        """How long one wait for new data may sleep: what is left of the timeout, or a
        millisecond once this Buffer holds transforms of its own (another thread's
        ``set_transform`` does not move the shared segment's notify word)."""
        left = deadline.left_s()
        return min(left, _POLL_S) if self._local is not None else left

    def _try_attach(self) -> Attachment | None:
        """Map the shared segment if the writer has created it by now (no waiting)."""
        try:
            att = attach(self._name, 0.0)
        except SegmentNotFoundError:
            return None
        with self._swap:
            if self._closed or self._att is not None:
                detach(att)
                return self._att
            self._att = att
        return att

    def _local_store(self) -> LocalStore:
        """This Buffer's own transforms (created on first use: until then lookups stay as fast).

        A new store is linked to the segment at once (when one is attached), so that the frames
        it names from the start take their place after the segment's frames in the frame order.
        """
        with self._swap:
            local = self._local
            if local is None:
                local = self._local = LocalStore(self._cache_ns)
                self._reader = None  # the next call links it
        if local.reader.shared is None and self._att is not None:
            self._current()
        return local

    @property
    def attached(self) -> bool:
        """Whether the Buffer reads a segment (the writer's, or the fallback's)."""
        return self._att is not None

    def _not_running_note(self) -> str:
        """Added to tf2's message about an unknown frame while no segment is attached."""
        return (
            f"(the shmtf writer is not running: no segment {self._name!r} yet; start it with "
            "`shmtf-writer`, or `systemctl start shmtf-writer`)"
        )

    def _call(self, fn: Callable[[_core.Reader], T]) -> T:
        try:
            try:
                return fn(self._current())
            except SegmentSupersededError:  # replaced under us: _current links the new one
                return fn(self._current())
        except LookupException as exc:
            text = str(exc)
            if self._att is not None or self._fallback_mode or _UNKNOWN not in text:
                raise
            sep = "" if text.endswith(" ") else " "
            raise LookupException(f"{text}{sep}{self._not_running_note()}") from None

    def _wait(self, fn: Callable[[_core.Reader], T], timeout: Any) -> T:
        """Call ``fn`` until it stops raising a TransformException or ``timeout`` seconds pass."""
        seconds = duration_to_seconds(timeout)
        if seconds <= 0:
            return self._call(fn)
        deadline = _Deadline(seconds)
        while True:
            reader = self._notify_reader()
            last = notify_word(reader)  # before the try: a store after it wakes the wait
            # a frame left mid-write is waited out for what is left of the timeout, no longer
            budget = _core.set_contended_budget(max(1, int(deadline.left_s() * 1e9)))
            try:
                return self._call(fn)
            except TransformException:
                if deadline.expired(self._clock()):
                    raise
            finally:
                _core.set_contended_budget(budget)
            wait_for_change(reader, last, self._wait_bound(deadline))

    # ------------------------------------------------------------------ fast path (no ROS types)

    def _lookup_slow(
        self, target_frame: str, source_frame: str, time: Any = 0, timeout: Any = 0.0
    ) -> _core.Transform:
        """Buffer.lookup for what the C fast path does not take (see BufferBase.lookup).

        Returns the transform from ``source_frame`` into ``target_frame`` at ``time``.

        Args:
            target_frame: frame the result maps points into.
            source_frame: frame the points are given in.
            time: integer nanoseconds (or an rclpy Time); 0 means the latest time
                at which the whole chain is known, as in tf2.
            timeout: seconds (or an rclpy Duration) to wait for the transform.

        Returns:
            A :class:`shmtf.Transform` with ``translation`` (3,), ``rotation``
            (4,) x, y, z, w, ``stamp_ns`` and ``as_matrix()``.

        Raises:
            LookupException, ConnectivityException, ExtrapolationException,
            InvalidArgumentException: as tf2, with tf2's messages.
        """
        stamp = stamp_to_ns(time)
        return self._wait(lambda r: r.lookup(target_frame, source_frame, stamp), timeout)

    def lookup_many(
        self, target_frame: str, source_frame: str, stamps_ns: npt.ArrayLike
    ) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
        """Look the same frame pair up at many times.

        Args:
            stamps_ns: integer nanoseconds, shape (N,).

        Returns:
            ``(translations, rotations)`` of shapes (N, 3) and (N, 4) (x, y, z, w).

        Raises:
            The tf2 exception of the first stamp that cannot be answered.
        """
        stamps = _stamps_array(stamps_ns)
        out_t = np.empty((stamps.shape[0], 3), dtype=np.float64)
        out_q = np.empty((stamps.shape[0], 4), dtype=np.float64)
        self._call(lambda r: r.lookup_many(target_frame, source_frame, stamps, out_t, out_q))
        return out_t, out_q

    def transform_points(
        self, points: npt.ArrayLike, target_frame: str, source_frame: str, stamps_ns: Any = 0
    ) -> npt.NDArray[np.float64]:
        """Map (N, 3) points from ``source_frame`` into ``target_frame``.

        Args:
            points: (N, 3) coordinates in ``source_frame``.
            stamps_ns: one time for all points, or one per point (N,): the
                per-point form de-skews a lidar sweep.

        Returns:
            (N, 3) coordinates in ``target_frame``.
        """
        pts = np.ascontiguousarray(points, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1] != 3:
            raise ValueError(f"points must have shape (N, 3), not {pts.shape}")
        if np.ndim(stamps_ns) == 0:
            stamps = np.array([stamp_to_ns(stamps_ns, "stamps_ns")], dtype=np.int64)
        else:
            stamps = _stamps_array(stamps_ns)
            if stamps.shape[0] != pts.shape[0]:
                raise ValueError(f"{stamps.shape[0]} stamps for {pts.shape[0]} points")
        out = np.empty_like(pts)
        self._call(lambda r: r.transform_points(target_frame, source_frame, stamps, pts, out))
        return out

    # ------------------------------------------------------------------ tf2_ros surface

    # lookup_transform(target_frame, source_frame, time, timeout=None) is BufferBase's, in C: it
    # builds the TransformStamped there. What it does not take (timeouts, other time types, the
    # first call, before the message classes are loaded) comes here.

    def _lookup_transform_slow(
        self, target_frame: str, source_frame: str, time: Any, timeout: Any = None
    ) -> Any:
        """tf2_ros ``lookup_transform``: a ``TransformStamped`` from source into target."""
        return to_transform_stamped(self.lookup(target_frame, source_frame, time, timeout))

    def lookup_full(
        self,
        target_frame: str,
        target_time: Any,
        source_frame: str,
        source_time: Any,
        fixed_frame: str,
        timeout: Any = 0.0,
    ) -> _core.Transform:
        """The transform from ``source_frame`` at ``source_time`` into ``target_frame``
        at ``target_time``.

        The lookup goes through ``fixed_frame``, the frame assumed not to move between the times.
        """
        tt, st = stamp_to_ns(target_time, "target_time"), stamp_to_ns(source_time, "source_time")
        return self._wait(
            lambda r: r.lookup_full(target_frame, tt, source_frame, st, fixed_frame), timeout
        )

    def lookup_transform_full(
        self,
        target_frame: str,
        target_time: Any,
        source_frame: str,
        source_time: Any,
        fixed_frame: str,
        timeout: Any = None,
    ) -> Any:
        """tf2_ros ``lookup_transform_full``, returning a ``geometry_msgs/TransformStamped``."""
        return to_transform_stamped(
            self.lookup_full(
                target_frame, target_time, source_frame, source_time, fixed_frame, timeout
            )
        )

    def can_transform(
        self,
        target_frame: str,
        source_frame: str,
        time: Any,
        timeout: Any = None,
        return_debug_tuple: bool = False,
    ) -> bool | tuple[bool, str]:
        """tf2_ros ``can_transform``: whether the lookup would succeed, waiting ``timeout``."""
        stamp = stamp_to_ns(time)
        return self._poll_can(
            lambda r: r.can_transform(target_frame, source_frame, stamp),
            timeout,
            return_debug_tuple,
        )

    def can_transform_full(
        self,
        target_frame: str,
        target_time: Any,
        source_frame: str,
        source_time: Any,
        fixed_frame: str,
        timeout: Any = None,
        return_debug_tuple: bool = False,
    ) -> bool | tuple[bool, str]:
        """tf2_ros ``can_transform_full``: whether the full lookup would succeed, waiting."""
        tt, st = stamp_to_ns(target_time, "target_time"), stamp_to_ns(source_time, "source_time")
        return self._poll_can(
            lambda r: r.can_transform_full(target_frame, tt, source_frame, st, fixed_frame),
            timeout,
            return_debug_tuple,
        )

    def _poll_can(
        self,
        check: Callable[[_core.Reader], tuple[bool, str]],
        timeout: Any,
        return_debug_tuple: bool,
    ) -> bool | tuple[bool, str]:
        """Repeat a ``can_transform*`` check until true or ``timeout`` (writer's clock) ends."""
        seconds = duration_to_seconds(timeout)
        deadline = _Deadline(seconds)
        while True:
            reader = self._notify_reader()
            last = notify_word(reader)
            ok, msg = self._call(check)
            if ok or seconds <= 0 or deadline.expired(self._clock()):
                if not ok and self._att is None and not self._fallback_mode and _UNKNOWN in msg:
                    msg = f"{msg} {self._not_running_note()}"
                return (bool(ok), str(msg)) if return_debug_tuple else bool(ok)
            wait_for_change(reader, last, self._wait_bound(deadline))

    def wait_for_transform_async(self, target_frame: str, source_frame: str, time: Any) -> Any:
        """tf2_ros ``wait_for_transform_async``: an ``rclpy.task.Future`` that resolves, once the
        transform from ``source_frame`` into ``target_frame`` at ``time`` is available, with
        that ``TransformStamped`` (as tf2_ros's does)."""
        stamp = stamp_to_ns(time)

        def check() -> tuple[bool, Any]:
            if not self.can_transform(target_frame, source_frame, stamp):
                return False, None
            return True, self.lookup_transform(target_frame, source_frame, stamp)

        return self._future_when(check)

    def wait_for_transform_full_async(
        self,
        target_frame: str,
        target_time: Any,
        source_frame: str,
        source_time: Any,
        fixed_frame: str,
    ) -> Any:
        """tf2_ros ``wait_for_transform_full_async``: a future that resolves with the full
        lookup's ``TransformStamped`` once ``can_transform_full`` holds."""
        tt, st = stamp_to_ns(target_time, "target_time"), stamp_to_ns(source_time, "source_time")

        def check() -> tuple[bool, Any]:
            if not self.can_transform_full(target_frame, tt, source_frame, st, fixed_frame):
                return False, None
            return True, self.lookup_transform_full(target_frame, tt, source_frame, st, fixed_frame)

        return self._future_when(check)

    def _new_data(self) -> None:
        """Transforms were set on this Buffer: resolve the futures they complete, now."""
        waiter = self._waiter
        if waiter is not None:
            waiter.poll()

    def _future_when(self, check: Check) -> Any:
        from rclpy import task  # rclpy only when asked for: readers do not need ROS

        future_type: Any = task.Future  # rclpy has no type hints here
        future = future_type()
        ok, result = check()
        if ok:
            future.set_result(result)
            return future
        if self._waiter is None:
            self._waiter = TransformWaiter(self._notify_reader)
        self._waiter.add(future, check)
        return future

    async def lookup_transform_async(self, target_frame: str, source_frame: str, time: Any) -> Any:
        """tf2_ros ``lookup_transform_async``: await the transform, then return the
        ``geometry_msgs/TransformStamped``."""
        return await self.wait_for_transform_async(target_frame, source_frame, time)

    async def lookup_transform_full_async(
        self,
        target_frame: str,
        target_time: Any,
        source_frame: str,
        source_time: Any,
        fixed_frame: str,
    ) -> Any:
        """tf2_ros ``lookup_transform_full_async``: wait for both legs, then look up."""
        return await self.wait_for_transform_full_async(
            target_frame, target_time, source_frame, source_time, fixed_frame
        )

    def all_frames_as_string(self) -> str:
        """tf2's allFramesAsString: ``Frame CHILD exists with parent PARENT.`` per frame."""
        return self._call(lambda r: r.all_frames_as_string())

    def all_frames_as_yaml(self) -> str:
        """tf2's allFramesAsYAML, byte for byte (the input of view_frames; text by the C core).

        Local frames are listed with the shared ones (a frame the Buffer holds data for itself
        shows its own bookkeeping)."""
        return _core.frames_yaml(self._frame_info())

    # ------------------------------------------------------------------ the segment itself

    def frames(self) -> list[str]:
        """Names of every frame this Buffer knows, in tf2's id order: the order in which the
        Buffer learned of them (its own frames among the segment's, ``reader/local.py``)."""
        return list(self._current().ordered_frame_names())

    def _frame_info(self) -> list[dict[str, Any]]:
        """Per-frame bookkeeping, in frame order; a frame the Buffer holds data for itself
        shows its own, any other the segment's (as lookups answer)."""
        reader = self._current()
        shared = reader.shared
        if shared is None:
            return list(reader.frames())
        own = {f["name"]: f for f in reader.frames()}
        theirs = {f["name"]: f for f in shared.frames()}
        info = []
        for name in reader.ordered_frame_names():
            mine = own.get(name)
            if mine is None or (name in theirs and not (mine["kind"] != "none" and mine["count"])):
                info.append(theirs[name])
            else:
                info.append(mine)
        return info

    def close(self) -> None:
        """Stop using the segment (the mapping is shared; it goes with its last Buffer).

        A running fallback listener is stopped and its private segment removed; futures
        still waiting for a transform are cancelled.
        """
        waiter = getattr(self, "_waiter", None)
        if waiter is not None:
            waiter.close()
            self._waiter = None
        with self._swap:
            self._closed = True
            fb, self._fallback = self._fallback, None
            att, self._att = self._att, None
            retired, self._retired = self._retired, None
            local, self._local = self._local, None
            self._reader = None
        if fb is not None:
            fb.close()
        if local is not None:
            local.close()
        for a in (att, retired):
            if a is not None:
                detach(a)

    def __enter__(self) -> Buffer:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def __del__(self) -> None:
        try:
            if not getattr(self, "_closed", True):
                self.close()
        except Exception:
            pass


class _Deadline:
    """A timeout measured on the writer's ROS time: sim time when the writer follows /clock.

    Time is accumulated poll by poll in whichever base applies at that poll:
    the writer's sim clock while it is on sim time and alive (a paused
    simulation pauses the timeout, as in tf2_ros; a clock that jumps back does
    not extend it beyond what passed), ``CLOCK_MONOTONIC`` otherwise.
    """

    def __init__(self, seconds: float) -> None:
        self.timeout_ns = int(seconds * 1e9)
        self.elapsed_ns = 0
        self._mono = _time.monotonic_ns()
        self._sim: int | None = None

    def expired(self, clock: tuple[int, int, int]) -> bool:
        """Account for the time since the last call; whether the timeout has passed."""
        heartbeat_ns, writer_ns, kind = clock
        mono = _time.monotonic_ns()
        if kind == _core.CLOCK_SIM and mono - heartbeat_ns <= _STALE_NS:
            if self._sim is not None and writer_ns > self._sim:
                self.elapsed_ns += writer_ns - self._sim
            self._sim = writer_ns
        else:
            self.elapsed_ns += mono - self._mono
            self._sim = None
        self._mono = mono
        return self.elapsed_ns >= self.timeout_ns

    def left_s(self) -> float:
        """Seconds of the timeout not yet accounted for (a sleep bound, not a deadline)."""
        return max(0.0, (self.timeout_ns - self.elapsed_ns) / 1e9)


def _attach_alive(name: str, timeout_s: float) -> Attachment | None:
    """Attach to ``name`` once its writer is alive, waiting ``timeout_s``; None if never."""
    deadline = _time.monotonic() + timeout_s
    while True:
        if probe_writer(name).alive:
            try:
                return attach(name, 0.0)
            except SegmentNotFoundError:
                pass  # replaced between the probe and the attach: look again
        if _time.monotonic() >= deadline:
            return None
        _time.sleep(0.05)


def _stamps_array(stamps_ns: Any) -> npt.NDArray[np.int64]:
    arr = np.asarray(stamps_ns)
    if arr.dtype.kind == "f":
        raise TypeError(
            "stamps_ns must be integer nanoseconds, not floats: shmtf does not guess the unit"
        )
    if arr.ndim != 1:
        raise ValueError(f"stamps_ns must have shape (N,), not {arr.shape}")
    return np.ascontiguousarray(arr, dtype=np.int64)
