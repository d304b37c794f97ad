"""Building result messages without their generated ``__init__``.

A generated ROS message's constructor imports and builds every nested default and runs
every setter's checks: a ``PointStamped()`` costs about 3.5 µs here, more than the lookup
behind ``transform()``. The conversions fill messages whose field values they made
themselves (Python floats, ints and strs), so they create blank instances and set the slots
directly, as the C core does for ``TransformStamped``. The messages are the generated
classes' own instances: equal, printable and serialisable as usual.

How a blank instance is made, and the ``_check_fields`` it gets, has one implementation
(shmtf/core/msgblank.h), which ``shmtf._core`` and ``shmtf._msgkernels`` compile; ``blank``
and ``check_fields`` here are ``_msgkernels``'.
"""

from __future__ import annotations

from typing import Any

from shmtf import _msgkernels

__all__ = ["blank", "check_fields", "header", "point", "quaternion", "vector3"]

_NS = 1_000_000_000

blank = _msgkernels.blank
"""An instance of message class ``cls`` with no slot set but ``_check_fields``."""

check_fields = _msgkernels.check_fields
"""The ``_check_fields`` value ``blank(cls)`` sets: a default-constructed ``cls``'s (rosidl reads
ROS_PYTHON_CHECK_FIELDS), or None when ``cls`` has no such slot."""


def header(cls_header: type, cls_time: type, frame_id: str, stamp_ns: int) -> Any:
    """A ``std_msgs/Header`` with ``frame_id`` and the stamp of ``stamp_ns``."""
    stamp = blank(cls_time)
    stamp._sec, stamp._nanosec = divmod(stamp_ns, _NS)
    h = blank(cls_header)
    h._stamp = stamp
    h._frame_id = frame_id
    return h


def point(cls: type, x: float, y: float, z: float) -> Any:
    """A ``Point`` (or ``Point32``) of three Python floats."""
    p = blank(cls)
    p._x, p._y, p._z = x, y, z
    return p


vector3 = point  # Vector3 has the same three slots


def quaternion(cls: type, x: float, y: float, z: float, w: float) -> Any:
    """A ``geometry_msgs/Quaternion`` of four Python floats."""
    q = blank(cls)
    q._x, q._y, q._z, q._w = x, y, z, w
    return q
