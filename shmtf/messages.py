"""Conversion between shmtf.Transform and geometry_msgs/TransformStamped.

geometry_msgs is imported on first use only: a reader in a plain Python
process never needs ROS. The C core builds the message: it creates the
generated classes' instances without running their ``__init__`` and fills their
slots directly; the values come from a Transform (already float and str), so
the setters' checks would only cost time.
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
        _core.set_message_classes(*_classes)
    return _classes


def to_transform_stamped(t: _core.Transform) -> Any:
    """Build a ``geometry_msgs/TransformStamped`` equal to ``t``."""
    _load()
    return _core.to_message(t)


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
