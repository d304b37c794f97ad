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

import time as _time
from collections.abc import Callable
from typing import TYPE_CHECKING, Any, TypeVar

import numpy as np

from shmtf import _core
from shmtf.errors import SegmentSupersededError, TransformException
from shmtf.messages import to_transform_stamped
from shmtf.reader.attach import Attachment, attach, detach
from shmtf.stamps import duration_to_seconds, stamp_to_ns

if TYPE_CHECKING:
    from types import TracebackType

    import numpy.typing as npt

__all__ = ["Buffer"]

T = TypeVar("T")

#: How long a Buffer waits for the segment to appear by default (MTB's tf_server_timeout_ms is 5 s).
DEFAULT_ATTACH_TIMEOUT = 5.0
_POLL_S = 0.001


class Buffer(_core.BufferBase):
    """A tf2_ros-compatible transform buffer backed by the shmtf segment.

    Args:
        cache_time: accepted for tf2_ros compatibility; the history kept is the
            writer's cache time (the segment's), which this cannot change.
        node: an rclpy node; optional (used for its clock in ``*_async`` calls).
        name: segment name; default from ``$SHMTF_SEGMENT`` or ``ROS_DOMAIN_ID``.
        timeout: seconds to wait for the segment to exist (the writer to start).

    Raises:
        SegmentNotFoundError: no writer created the segment within ``timeout``;
            the message says how to start it.
    """

    def __init__(
        self,
        cache_time: Any = None,
        node: Any = None,
        *,
        name: str | None = None,
        timeout: float = DEFAULT_ATTACH_TIMEOUT,
    ) -> None:
        if isinstance(cache_time, str):
            raise TypeError("Buffer's first argument is cache_time (tf2_ros order); pass name= as a keyword")
        self.node = node
        self._att: Attachment | None = None
        self._att = attach(name, duration_to_seconds(timeout))
        self._reader = self._att.reader

    # ------------------------------------------------------------------ plumbing

    def _current(self) -> _core.Reader:
        """The attachment's reader, re-attaching first if the writer was replaced."""
        att = self._att
        if att is None or att.reader is None:
            raise ValueError("Buffer is closed")
        reader = att.reader
        if reader.state() == _core.STATE_SUPERSEDED:
            reader = att.reconnect()
        self._reader = reader
        return reader

    def _call(self, fn: Callable[[_core.Reader], T]) -> T:
        try:
            return fn(self._current())
        except SegmentSupersededError:
            assert self._att is not None
            self._reader = self._att.reconnect()
            return fn(self._reader)

    def _wait(self, fn: Callable[[_core.Reader], T], timeout: Any) -> T:
        """Call ``fn`` until it stops raising a TransformException or ``timeout`` seconds pass."""
        seconds = duration_to_seconds(timeout)
        if seconds <= 0:
            return self._call(fn)
        deadline = _time.monotonic() + seconds
        while True:
            try:
                return self._call(fn)
            except TransformException:
                if _time.monotonic() >= deadline:
                    raise
            _time.sleep(_POLL_S)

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

    def lookup_transform(self, target_frame: str, source_frame: str, time: Any, timeout: Any = None) -> Any:
        """tf2_ros ``lookup_transform``: a ``geometry_msgs/TransformStamped`` from source into target."""
        return to_transform_stamped(self.lookup(target_frame, source_frame, time, timeout))

    def lookup_full(
        self, target_frame: str, target_time: Any, source_frame: str, source_time: Any,
        fixed_frame: str, timeout: Any = 0.0,
    ) -> _core.Transform:
        """The transform from ``source_frame`` at ``source_time`` into ``target_frame`` at ``target_time``.

        It goes through ``fixed_frame``, the frame assumed not to move between the two times.
        """
        tt, st = stamp_to_ns(target_time, "target_time"), stamp_to_ns(source_time, "source_time")
        return self._wait(lambda r: r.lookup_full(target_frame, tt, source_frame, st, fixed_frame), timeout)

    def lookup_transform_full(
        self, target_frame: str, target_time: Any, source_frame: str, source_time: Any,
        fixed_frame: str, timeout: Any = None,
    ) -> Any:
        """tf2_ros ``lookup_transform_full``, returning a ``geometry_msgs/TransformStamped``."""
        return to_transform_stamped(
            self.lookup_full(target_frame, target_time, source_frame, source_time, fixed_frame, timeout)
        )

    def can_transform(
        self, target_frame: str, source_frame: str, time: Any, timeout: Any = None,
        return_debug_tuple: bool = False,
    ) -> bool | tuple[bool, str]:
        """tf2_ros ``can_transform``: whether the lookup would succeed, waiting up to ``timeout``."""
        stamp = stamp_to_ns(time)
        seconds = duration_to_seconds(timeout)
        deadline = _time.monotonic() + seconds
        while True:
            ok, msg = self._call(lambda r: r.can_transform(target_frame, source_frame, stamp))
            if ok or _time.monotonic() >= deadline:
                return (bool(ok), str(msg)) if return_debug_tuple else bool(ok)
            _time.sleep(_POLL_S)

    def can_transform_full(
        self, target_frame: str, target_time: Any, source_frame: str, source_time: Any,
        fixed_frame: str, timeout: Any = None, return_debug_tuple: bool = False,
    ) -> bool | tuple[bool, str]:
        """tf2_ros ``can_transform_full``."""
        try:
            self.lookup_full(target_frame, target_time, source_frame, source_time, fixed_frame, timeout)
        except TransformException as exc:
            return (False, str(exc)) if return_debug_tuple else False
        return (True, "") if return_debug_tuple else True

    def all_frames_as_string(self) -> str:
        """tf2's allFramesAsString: ``Frame CHILD exists with parent PARENT.`` per frame."""
        return self._call(lambda r: r.all_frames_as_string())

    def all_frames_as_yaml(self) -> str:
        """tf2's allFramesAsYAML, byte for byte (the input of view_frames)."""
        return frames_yaml(self._call(lambda r: r.frames()))

    # ------------------------------------------------------------------ the segment itself

    def frames(self) -> list[str]:
        """Names of every frame the segment knows, in tf2 id order."""
        return list(self._call(lambda r: r.frame_names()))

    def _frame_info(self) -> list[dict[str, Any]]:
        return list(self._call(lambda r: r.frames()))

    def close(self) -> None:
        """Stop using the segment (the mapping is shared; it goes with its last Buffer)."""
        if self._att is not None:
            detach(self._att)
            self._att = None
            self._reader = None

    def __enter__(self) -> Buffer:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()

    def __del__(self) -> None:
        try:
            if getattr(self, "_att", None) is not None:
                self.close()
        except Exception:  # noqa: BLE001 - interpreter shutdown
            pass


def frames_yaml(frames: list[dict[str, Any]]) -> str:
    """Format frame bookkeeping exactly as tf2's BufferCore::allFramesAsYAML."""
    if not frames:
        return "[]"
    out = []
    for f in frames:
        if f["kind"] == "none" or f["count"] == 0:
            continue
        newest, oldest = (0, 0) if f["kind"] == "static" else (f["newest_ns"], f["oldest_ns"])
        span = newest - oldest
        rate = f["count"] * 1e9 / (span if span > 100_000 else 100_000)
        out.append(
            f"{f['name']}: \n"
            f"  parent: '{f['parent']}'\n"
            f"  broadcaster: '{f['authority']}'\n"
            f"  rate: {rate:.3f}\n"
            f"  most_recent_transform: {newest / 1e9:.6f}\n"
            f"  oldest_transform: {oldest / 1e9:.6f}\n"
            f"  buffer_length: {span / 1e9:.3f}\n"
        )
    return "".join(out)


def _stamps_array(stamps_ns: Any) -> npt.NDArray[np.int64]:
    arr = np.asarray(stamps_ns)
    if arr.dtype.kind == "f":
        raise TypeError("stamps_ns must be integer nanoseconds, not floats: shmtf does not guess the unit")
    if arr.ndim != 1:
        raise ValueError(f"stamps_ns must have shape (N,), not {arr.shape}")
    return np.ascontiguousarray(arr, dtype=np.int64)
