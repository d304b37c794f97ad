"""Buffer.transform() and transform_full(): tf2_ros BufferInterface's conversion API.

``buffer.transform(pose, "map")`` looks up the transform from the object's
``header.frame_id`` at its ``header.stamp`` into ``target_frame``, hands it to the function
registered for the object's type (:mod:`shmtf.registration`; :mod:`shmtf.tf2_geometry_msgs`
and :mod:`shmtf.tf2_sensor_msgs` register the usual ones, as do tf2_geometry_msgs and user
code through tf2_ros's registry where tf2_ros is installed), and converts the result with
``new_type`` if one is given, exactly as tf2_ros does.

When the registered function is one of shmtf's own, the lookup returns a
:class:`shmtf.Transform` (no ``TransformStamped`` is built) and the function's fast variant
applies it: the same numbers, a fraction of the cost.

Everything these raise is a ``TransformException``: the lookup's tf2 errors,
:class:`~shmtf.errors.TypeException` for an unregistered type, and
:class:`~shmtf.errors.InvalidArgumentException` for an object the conversion cannot take.
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from shmtf.errors import TypeException
from shmtf.registration import convert, lookup_conversion
from shmtf.stamps import stamp_to_ns

if TYPE_CHECKING:
    from shmtf.reader.host import BufferHost

__all__ = ["TransformMixin"]

_NS = 1_000_000_000

#: The shmtf module that registers the conversions of a message package's types, named in the
#: TypeException of an unregistered type of that package while it is not imported yet.
REGISTERING_MODULE = {
    "geometry_msgs": "shmtf.tf2_geometry_msgs",
    "sensor_msgs": "shmtf.tf2_sensor_msgs",
}


def _conversion(
    obj_type: type,
) -> tuple[Callable[[Any, Any], Any], Callable[[Any, Any], Any] | None]:
    """The registered conversion of ``obj_type`` (see ``lookup_conversion``).

    Raises:
        TypeException: nothing is registered: tf2_ros's message, followed by the module to
            import when ``obj_type`` is of a package shmtf converts and that module is not
            imported yet.
    """
    try:
        return lookup_conversion(obj_type)
    except TypeException as exc:
        package = getattr(obj_type, "__module__", "").partition(".")[0]
        module = REGISTERING_MODULE.get(package)
        if module is None or module in sys.modules:
            raise
        raise TypeException(
            f"{exc} (import {module} to register the conversions of {package} types)"
        ) from None


def _header_ns(stamp: Any) -> int:
    """A header's ``builtin_interfaces/Time`` as nanoseconds (any stamp_to_ns type too)."""
    try:
        return int(stamp.sec * _NS + stamp.nanosec)
    except AttributeError:
        return stamp_to_ns(stamp, "header.stamp")


class TransformMixin:
    """tf2_ros ``BufferInterface.transform`` and ``transform_full`` for :class:`shmtf.Buffer`."""

    __slots__ = ()

    def transform(
        self: BufferHost,
        object_stamped: Any,
        target_frame: str,
        timeout: Any = 0.0,
        new_type: Any = None,
    ) -> Any:
        """Transform a stamped object into ``target_frame`` (tf2_ros ``transform``).

        Args:
            object_stamped: a message with a ``header`` whose type has a registered
                conversion (PointStamped, PoseStamped, PointCloud2, ... once
                ``shmtf.tf2_geometry_msgs`` / ``shmtf.tf2_sensor_msgs`` are imported).
            target_frame: the frame to express the object in.
            timeout: seconds (or an rclpy Duration) to wait for the transform.
            new_type: convert the result to this type (tf2_ros ``convert``).

        Returns:
            The object in ``target_frame`` at its own stamp.

        Raises:
            TransformException: the lookup failed (its tf2 subclass), or TypeException
                for a type nothing is registered for.
        """
        do_transform, fast = _conversion(type(object_stamped))
        header = object_stamped.header
        if fast is not None:
            stamp = header.stamp
            try:
                ns = stamp.sec * _NS + stamp.nanosec
            except AttributeError:
                ns = _header_ns(stamp)
            t = self.lookup(target_frame, header.frame_id, ns, timeout)
            res = fast(object_stamped, t)
        else:
            res = do_transform(
                object_stamped,
                self.lookup_transform(target_frame, header.frame_id, header.stamp, timeout),
            )
        return res if new_type is None else convert(res, new_type)

    def transform_full(
        self: BufferHost,
        object_stamped: Any,
        target_frame: str,
        target_time: Any,
        fixed_frame: str,
        timeout: Any = 0.0,
        new_type: Any = None,
    ) -> Any:
        """Transform a stamped object into ``target_frame`` at ``target_time`` (tf2_ros
        ``transform_full``), through ``fixed_frame``, the frame taken not to move between
        the object's stamp and ``target_time``.

        Returns:
            The object in ``target_frame``, stamped ``target_time``.
        """
        do_transform, fast = _conversion(type(object_stamped))
        header = object_stamped.header
        if fast is not None:
            t = self.lookup_full(
                target_frame,
                target_time,
                header.frame_id,
                _header_ns(header.stamp),
                fixed_frame,
                timeout,
            )
            res = fast(object_stamped, t)
        else:
            res = do_transform(
                object_stamped,
                self.lookup_transform_full(
                    target_frame, target_time, header.frame_id, header.stamp, fixed_frame, timeout
                ),
            )
        return res if new_type is None else convert(res, new_type)
