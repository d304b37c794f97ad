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

This module is the tf2_ros surface only. Where lookups are answered from (the writer's
segment, the fallback, the Buffer's own transforms, and when that changes) is
``reader/connection.py``; timeouts on the writer's clock are ``reader/deadline.py``; the
BufferCore and ``transform()`` methods are mixins (``buffer_core.py``,
``transform_objects.py``) typed against ``reader/host.py``.
"""

from __future__ import annotations

import time as _time
from collections.abc import Callable
from typing import TYPE_CHECKING, Any, TypeVar

import numpy as np
from shmtf.reader.buffer_core import BufferCoreMixin
from shmtf.reader.connection import Connection
from shmtf.reader.deadline import Deadline
from shmtf.reader.transform_objects import TransformMixin
from shmtf.reader.waiter import Check, TransformWaiter, notify_word, wait_for_change

from shmtf import _core
from shmtf.errors import LookupException, SegmentSupersededError, TransformException
from shmtf.messages import to_transform_stamped
from shmtf.naming import normalize_segment_name
from shmtf.stamps import duration_to_seconds, stamp_to_ns

if TYPE_CHECKING:
    from types import TracebackType

    import numpy.typing as npt
    from shmtf.reader.attach import Attachment
    from shmtf.reader.health import WriterStatus

__all__ = ["Buffer"]

T = TypeVar("T")

#: How long a Buffer waits at construction for the segment by default: not at all. A Buffer
#: made before the writer starts answers from its local transforms and attaches by itself.
DEFAULT_ATTACH_TIMEOUT = 0.0
_POLL_S = 0.001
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
        cache_s = duration_to_seconds(cache_time, "cache_time") if cache_time is not None else 0.0
        cache_ns = int(cache_s * 1e9) if cache_s > 0 else _DEFAULT_CACHE_NS
        self._waiter: TransformWaiter | None = None
        self._reader = None
        self._conn = Connection(normalize_segment_name(name), cache_ns, self._publish)
        seconds = duration_to_seconds(timeout)
        if not fallback:
            self._conn.start(seconds, require_writer=require_writer)
        else:
            if node is None:
                raise ValueError(
                    "fallback=True needs node=: the fallback listener subscribes on it"
                )
            self._conn.start_with_fallback(node, seconds)

    @classmethod
    def from_bag(cls, path: Any, **options: Any) -> Buffer:
        """A Buffer over a whole recording's ``/tf`` and ``/tf_static`` (needs ``shmtf[bag]``).

        Delegates to :func:`shmtf.bag.buffer_from_bag`, which documents the options.
        """
        from shmtf.bag import buffer_from_bag

        return buffer_from_bag(path, **options)

    def _publish(self, reader: _core.Reader | None) -> None:
        """Hand the reader to BufferBase's C fast path (None: every call goes through Python)."""
        self._reader = reader

    @property
    def fallback_active(self) -> bool:
        """Whether lookups are answered by the in-process listener (no shmtf writer yet)."""
        return self._conn.fallback is not None

    # ------------------------------------------------------------ the writer's clock and health

    def now_ns(self) -> int:
        """The writer's ROS time, integer nanoseconds: tf2_ros's ``node.get_clock().now()``.

        With a writer on sim time this is the ``/clock`` time it last wrote (at
        its heartbeat rate, 20 Hz by default); on system time it is the system
        clock, which is what the writer uses then.
        """
        clock = self._conn.writer_clock()
        if clock is not None and clock.clock_kind == _core.CLOCK_SIM:
            return clock.writer_time_ns
        return _time.time_ns()

    def writer_status(self) -> WriterStatus:
        """The health of the writer of the segment this Buffer reads (the fallback's while it
        runs); ``WriterStatus.NO_SEGMENT`` while no writer has created the segment yet."""
        return self._conn.writer_status()

    # ------------------------------------------------------------------ plumbing

    @property
    def attached(self) -> bool:
        """Whether the Buffer reads a segment (the writer's, or the fallback's)."""
        return self._conn.att is not None

    @property
    def _att(self) -> Attachment | None:
        """The attachment read (the writer's segment or the fallback's), for tests and tools."""
        return self._conn.att

    def _current(self) -> _core.Reader:
        """The reader lookups go to, attaching or re-attaching first (``reader/connection.py``)."""
        return self._conn.current()

    def _wait_bound(self, deadline: Deadline) -> float:
        """How long one wait for new data may sleep: what is left of the timeout, or a
        millisecond once this Buffer holds transforms of its own (another thread's
        ``set_transform`` does not move the shared segment's notify word)."""
        left = deadline.left_s()
        return min(left, _POLL_S) if self._conn.local is not None else left

    def _call(self, fn: Callable[[_core.Reader], T]) -> T:
        """``fn`` on the reader lookups go to now; tf2's "does not exist" gets the note that
        the writer is not running while the Buffer waits for its segment."""
        try:
            try:
                return fn(self._conn.current())
            except SegmentSupersededError:  # replaced under us: current() links the new one
                return fn(self._conn.current())
        except LookupException as exc:
            raise self._noted(exc) from None

    def _noted(self, exc: TransformException) -> TransformException:
        """``exc``, or a LookupException with the writer-not-running note when that applies."""
        text = str(exc)
        if not isinstance(exc, LookupException) or not self._conn.waiting_for_writer():
            return exc
        if _UNKNOWN not in text:
            return exc
        sep = "" if text.endswith(" ") else " "
        return LookupException(f"{text}{sep}{self._conn.not_running_note()}")

    def _wait(self, fn: Callable[[_core.Reader], T], timeout: Any) -> T:
        """Call ``fn`` until it stops raising a TransformException or ``timeout`` seconds pass.

        The waiting path, kept lean between a store and the answer: a wake on a new notify
        word retries ``fn`` at once on the reader already resolved (a segment replaced
        meanwhile raises SegmentSupersededError, and the reader is resolved again); the
        word the wait returned is the one the next wait compares with (a store after it was
        read wakes that wait). A wait that ends with no change (the 50 ms cap, or the
        millisecond of a Buffer with transforms of its own) does not retry the lookup unless
        where the Buffer reads from changed or it holds transforms of its own: it checks the
        deadline and waits again.
        """
        seconds = duration_to_seconds(timeout)
        if seconds <= 0:
            return self._call(fn)
        conn = self._conn
        deadline = Deadline(seconds)
        waited_on = conn.notify_reader()
        last = notify_word(waited_on)  # before the first attempt: a store after it wakes us
        reader = conn.current()
        fresh = True  # reader resolved just now, not carried over a wait
        while True:
            # a frame left mid-write is waited out for what is left of the timeout, no longer
            budget = _core.set_contended_budget(max(1, int(deadline.left_s() * 1e9)))
            try:
                return fn(reader)
            except SegmentSupersededError:  # replaced under us: read the new segment at once
                reader, fresh = conn.current(), True
                continue
            except ValueError:  # released meanwhile (another Buffer re-attached): resolve again
                if fresh:
                    raise
                reader, fresh = conn.current(), True
                continue
            except TransformException as exc:
                failed = exc
            finally:
                _core.set_contended_budget(budget)
            if deadline.expired(conn.writer_clock()):
                raise self._noted(failed) from None
            if conn.notify_reader() is not waited_on:  # attached, re-attached, fallback left
                waited_on = conn.notify_reader()
                last = notify_word(waited_on)
                reader, fresh = conn.current(), True
                continue
            while True:  # until something may answer differently
                word = wait_for_change(waited_on, last, self._wait_bound(deadline))
                if word != last:
                    last, fresh = word, False
                    break
                if deadline.expired(conn.writer_clock()):
                    raise self._noted(failed) from None
                now = conn.current()  # re-attaches when the writer was replaced
                if now is not reader or conn.local is not None:
                    reader, fresh = now, True
                    break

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
        conn = self._conn
        deadline = Deadline(seconds)
        waited_on = conn.notify_reader()
        last = notify_word(waited_on)
        while True:
            ok, msg = self._call(check)
            if ok or seconds <= 0 or deadline.expired(conn.writer_clock()):
                if not ok and conn.waiting_for_writer() and _UNKNOWN in msg:
                    msg = f"{msg} {conn.not_running_note()}"
                return (bool(ok), str(msg)) if return_debug_tuple else bool(ok)
            last = wait_for_change(waited_on, last, self._wait_bound(deadline))
            reader = conn.notify_reader()
            if reader is not waited_on:
                waited_on, last = reader, notify_word(reader)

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
            self._waiter = TransformWaiter(self._conn.notify_reader)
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
        conn = getattr(self, "_conn", None)
        if conn is not None:
            conn.close()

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
            conn = getattr(self, "_conn", None)
            if conn is not None and not conn.closed:
                self.close()
        except Exception:
            pass


def _stamps_array(stamps_ns: Any) -> npt.NDArray[np.int64]:
    arr = np.asarray(stamps_ns)
    if arr.dtype.kind == "f":
        raise TypeError(
            "stamps_ns must be integer nanoseconds, not floats: shmtf does not guess the unit"
        )
    if arr.ndim != 1:
        raise ValueError(f"stamps_ns must have shape (N,), not {arr.shape}")
    return np.ascontiguousarray(arr, dtype=np.int64)
