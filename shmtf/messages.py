"""Conversion between shmtf.Transform and geometry_msgs/TransformStamped.

geometry_msgs is imported on first use only: a reader in a plain Python
process never needs ROS. The message is filled through the generated
classes' slots rather than their validating property setters; the values come
from a Transform (already float and str), so the checks would only cost time.
"""

from __future__ import annotations

from typing import Any

from shmtf import _core

__all__ = ["from_transform_stamped", "to_transform_stamped"]

_classes: tuple[Any, ...] | None = None


def _load() -> tuple[Any, ...]:
    global _classes  # noqa: PLW0603 - a lazily filled module cache
    if _classes is None:
        try:
            from builtin_interfaces.msg import Time
            from geometry_msgs.msg import Quaternion, Transform, TransformStamped, Vector3
            from std_msgs.msg import Header
        except ImportError as exc:  # pragma: no cover - depends on the environment
            raise ImportError(
                "geometry_msgs is not importable: install ROS 2 (or the ros-jazzy-geometry-msgs "
                "wheel) "
                "for TransformStamped results, or use Buffer.lookup() for plain numpy results"
            ) from exc
        _classes = (TransformStamped, Header, Time, Transform, Vector3, Quaternion)
    return _classes


def to_transform_stamped(t: _core.Transform) -> Any:
    """Build a ``geometry_msgs/TransformStamped`` equal to ``t``."""
    ts_cls, header_cls, time_cls, tf_cls, vec_cls, quat_cls = _load()
    new = object.__new__
    stamp = new(time_cls)
    sec, nanosec = divmod(t.stamp_ns, 1_000_000_000)
    stamp._sec = sec
    stamp._nanosec = nanosec
    header = new(header_cls)
    header._stamp = stamp
    header._frame_id = t.frame_id
    tx, ty, tz = t.translation.tolist()
    qx, qy, qz, qw = t.rotation.tolist()
    vec = new(vec_cls)
    vec._x, vec._y, vec._z = tx, ty, tz
    quat = new(quat_cls)
    quat._x, quat._y, quat._z, quat._w = qx, qy, qz, qw
    tf = new(tf_cls)
    tf._translation = vec
    tf._rotation = quat
    msg = new(ts_cls)
    msg._header = header
    msg._child_frame_id = t.child_frame_id
    msg._transform = tf
    _fill_check_fields(msg, header, stamp, tf, vec, quat)
    return msg


def _fill_check_fields(*msgs: Any) -> None:
    # Jazzy's generated classes carry a per-instance _check_fields flag read by their setters.
    for m in msgs:
        if "_check_fields" in getattr(type(m), "__slots__", ()):
            m._check_fields = False


def from_transform_stamped(msg: Any) -> _core.Transform:
    """Build a Transform from a ``geometry_msgs/TransformStamped``."""
    tr, rot = msg.transform.translation, msg.transform.rotation
    return _core.Transform(
        (tr.x, tr.y, tr.z),
        (rot.x, rot.y, rot.z, rot.w),
        msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec,
        msg.header.frame_id,
        msg.child_frame_id,
    )
