"""tf2_py BufferCore's methods, which tf2_ros.Buffer inherits, on shmtf's Buffer.

Nodes and tests call them on a tf2_ros Buffer: ``set_transform``, ``clear``,
``get_latest_common_time``, the ``*_core`` lookups (no waiting, tf2's
exceptions) and the velocity lookups. Names, arguments, return values and
messages are tf2_py's (tf2_py 0.36, ROS 2 Jazzy); times may also be integer
nanoseconds, durations float seconds.

Transforms set here belong to this Buffer (``reader/local.py``); lookups
answer them together with the shared segment.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from shmtf.messages import to_transform_stamped
from shmtf.stamps import stamp_to_ns

if TYPE_CHECKING:
    import numpy.typing as npt
    from shmtf.reader.host import BufferHost

__all__ = ["BufferCoreMixin"]

Vec3 = tuple[float, float, float]


def interval_to_ns(interval: Any, what: str = "averaging_interval") -> int:
    """A duration as integer nanoseconds: rclpy/builtin Duration, or float seconds."""
    nanoseconds = getattr(interval, "nanoseconds", None)  # rclpy.duration.Duration
    if isinstance(nanoseconds, int):
        return nanoseconds
    sec, nanosec = getattr(interval, "sec", None), getattr(interval, "nanosec", None)
    if isinstance(sec, int) and isinstance(nanosec, int):  # builtin_interfaces Duration
        return sec * 1_000_000_000 + nanosec
    if isinstance(interval, (int, float)) and not isinstance(interval, bool):
        return round(interval * 1e9)
    raise TypeError(
        f"{what} must be an rclpy Duration or float seconds, not {type(interval).__name__}"
    )


def _velocity(
    host: BufferHost,
    tracking_frame: str,
    observation_frame: str,
    reference_frame: str,
    reference_point: Sequence[float],
    reference_point_frame: str,
    time: Any,
    averaging_interval: Any,
) -> tuple[Vec3, Vec3, int]:
    """tf2's ``lookupVelocity`` on ``host``: ``(linear, angular, stamp_ns)``."""
    stamp = stamp_to_ns(time)
    interval = interval_to_ns(averaging_interval)
    px, py, pz = (float(v) for v in reference_point)
    args = (
        tracking_frame,
        observation_frame,
        reference_frame,
        (px, py, pz),
        reference_point_frame,
        stamp,
        interval,
    )
    lin, ang, at = host._call(lambda r: r.velocity(*args))
    return lin, ang, int(at)


class BufferCoreMixin:
    """tf2_py ``BufferCore``'s surface; the Buffer supplies the plumbing (``reader/host.py``)."""

    __slots__ = ()

    # ------------------------------------------------------------------ local transforms

    def set_transform(self: BufferHost, transform: Any, authority: str) -> None:
        """tf2 ``setTransform``: store a ``TransformStamped`` in this Buffer (not shared).

        A transform tf2 refuses is logged with tf2's reason, and dropped; as tf2_py this
        returns None either way.
        """
        self._conn.local_store().store(transform, authority, False)
        self._new_data()

    def set_transform_static(self: BufferHost, transform: Any, authority: str) -> None:
        """tf2 ``setTransform(..., is_static=true)``: a static transform of this Buffer's."""
        self._conn.local_store().store(transform, authority, True)
        self._new_data()

    def clear(self: BufferHost) -> None:
        """tf2 ``clear``: drop this Buffer's dynamic history (its static transforms stay).

        The shared segment is not touched: it is the writer's, and other processes read it.
        """
        local = self._conn.local
        if local is not None:
            local.clear()

    # ------------------------------------------------------------------ lookups without waiting

    def get_latest_common_time(self: BufferHost, target_frame: str, source_frame: str) -> Any:
        """tf2 ``getLatestCommonTime``: the latest time both frames' chains are known at,
        as an ``rclpy.time.Time``; tf2's exceptions (a failed walk: ``TransformException``)."""
        ns = int(self._call(lambda r: r.latest_common_time(target_frame, source_frame)))
        from rclpy.time import Time

        sec = -(-ns // 1_000_000_000) if ns < 0 else ns // 1_000_000_000  # towards zero, as tf2
        return Time(seconds=sec, nanoseconds=ns - sec * 1_000_000_000)

    def lookup_transform_core(
        self: BufferHost, target_frame: str, source_frame: str, time: Any
    ) -> Any:
        """tf2_py ``lookup_transform_core``: the ``TransformStamped`` now, without waiting."""
        stamp = stamp_to_ns(time)
        return to_transform_stamped(
            self._call(lambda r: r.lookup(target_frame, source_frame, stamp))
        )

    def lookup_transform_full_core(
        self: BufferHost,
        target_frame: str,
        target_time: Any,
        source_frame: str,
        source_time: Any,
        fixed_frame: str,
    ) -> Any:
        """tf2_py ``lookup_transform_full_core``: the full lookup, without waiting."""
        tt, st = stamp_to_ns(target_time, "target_time"), stamp_to_ns(source_time, "source_time")
        return to_transform_stamped(
            self._call(lambda r: r.lookup_full(target_frame, tt, source_frame, st, fixed_frame))
        )

    def can_transform_core(
        self: BufferHost, target_frame: str, source_frame: str, time: Any
    ) -> tuple[bool, str]:
        """tf2_py ``can_transform_core``: ``(ok, tf2's error message or "")``."""
        result = self.can_transform(target_frame, source_frame, time, None, True)
        assert isinstance(result, tuple)
        return result

    def can_transform_full_core(
        self: BufferHost,
        target_frame: str,
        target_time: Any,
        source_frame: str,
        source_time: Any,
        fixed_frame: str,
    ) -> tuple[bool, str]:
        """tf2_py ``can_transform_full_core``: ``(ok, tf2's error message or "")``."""
        result = self.can_transform_full(
            target_frame, target_time, source_frame, source_time, fixed_frame, None, True
        )
        assert isinstance(result, tuple)
        return result

    # ------------------------------------------------------------------ velocity

    def lookupVelocityCore(  # noqa: N802 (tf2_py's name)
        self: BufferHost,
        tracking_frame: str,
        observation_frame: str,
        time: Any,
        averaging_interval: Any,
    ) -> tuple[Vec3, Vec3]:
        """tf2 ``lookupVelocity``: the twist of ``tracking_frame`` seen from
        ``observation_frame``, averaged over ``averaging_interval`` around ``time``:
        ``((vx, vy, vz), (wx, wy, wz))``, tf2's arithmetic."""
        lin, ang, _ = _velocity(
            self,
            tracking_frame,
            observation_frame,
            observation_frame,
            (0.0, 0.0, 0.0),
            tracking_frame,
            time,
            averaging_interval,
        )
        return lin, ang

    def lookupVelocityFullCore(  # noqa: N802 (tf2_py's name)
        self: BufferHost,
        tracking_frame: str,
        observation_frame: str,
        reference_frame: str,
        reference_point: Sequence[float],
        reference_point_frame: str,
        time: Any,
        averaging_interval: Any,
    ) -> tuple[Vec3, Vec3]:
        """tf2 ``lookupVelocity`` with a reference frame and a reference point (given in
        ``reference_point_frame``): ``((vx, vy, vz), (wx, wy, wz))`` in ``reference_frame``."""
        lin, ang, _ = _velocity(
            self,
            tracking_frame,
            observation_frame,
            reference_frame,
            reference_point,
            reference_point_frame,
            time,
            averaging_interval,
        )
        return lin, ang

    def lookup_velocity(
        self: BufferHost,
        tracking_frame: str,
        observation_frame: str,
        time: Any = 0,
        averaging_interval: Any = 0.1,
        *,
        reference_frame: str | None = None,
        reference_point: Sequence[float] = (0.0, 0.0, 0.0),
        reference_point_frame: str | None = None,
    ) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
        """The velocity of ``tracking_frame`` relative to ``observation_frame`` as numpy arrays.

        tf2's ``lookupVelocity``: the motion between ``time - interval/2`` and
        ``time + interval/2`` (clamped to the latest data), expressed in
        ``reference_frame`` (default: the observation frame) about ``reference_point``
        given in ``reference_point_frame`` (default: the tracking frame's origin).

        Returns:
            ``(linear, angular)``: (3,) float64 each, m/s and rad/s.
        """
        lin, ang, _ = _velocity(
            self,
            tracking_frame,
            observation_frame,
            reference_frame if reference_frame is not None else observation_frame,
            reference_point,
            reference_point_frame if reference_point_frame is not None else tracking_frame,
            time,
            averaging_interval,
        )
        return np.array(lin, dtype=np.float64), np.array(ang, dtype=np.float64)

    # ------------------------------------------------------------------ tf2_py's helpers

    def _frameExists(self: BufferHost, frame_id: str) -> bool:  # noqa: N802 (tf2_py's name)
        """tf2_py ``_frameExists``: whether this Buffer knows ``frame_id``."""
        return frame_id in self.frames()

    def _getFrameStrings(self: BufferHost) -> list[str]:  # noqa: N802 (tf2_py's name)
        """tf2_py ``_getFrameStrings``: the names of every known frame."""
        return self.frames()
