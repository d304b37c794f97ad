"""tf2_sensor_msgs for shmtf: transform a ``sensor_msgs/PointCloud2`` (and bare point arrays).

The functions of ROS 2 Jazzy's ``tf2_sensor_msgs`` (Python), with the same names,
arguments and numbers, written for shmtf (that package is not on PyPI). Importing this
module registers ``PointCloud2`` for :meth:`shmtf.Buffer.transform`.

What a cloud may look like: x, y and z as float32 or float64 fields (count 1) at any
offset inside the point, any ``point_step`` and ``row_step`` (padding at the end of rows
is kept), organised (height > 1) or not, either byte order. The output has the input's
layout and every byte that is not x, y or z (other fields, padding) copied unchanged.
Only x, y, z are rewritten: each is widened to double, mapped by ``R p + t`` in
tf2_sensor_msgs' order of operations, and rounded back to its field's type, in C
(``shmtf._msgkernels``), with no Python per point.

Differences from tf2_sensor_msgs, all about layout, none about the points' values:
tf2_sensor_msgs repacks the result into a height-1 cloud with ``is_dense = False`` in the
machine's byte order and reads rows as if ``row_step`` were ``width * point_step``; this
keeps the input's height, width, steps, byte order and ``is_dense``.

A lidar sweep whose points were taken at different times is de-skewed with
:func:`deskew_cloud`, which maps each point by the transform at its own stamp (one batch
lookup, :meth:`shmtf.Buffer.transform_points`).
"""

from __future__ import annotations

import array
import sys
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np
from geometry_msgs.msg import Transform, TransformStamped
from sensor_msgs.msg import PointCloud2, PointField
from std_msgs.msg import Header

from shmtf import _msgkernels
from shmtf._rotation import rotation_matrix
from shmtf.errors import InvalidArgumentException
from shmtf.registration import ConvertRegistration, TransformRegistration, register_fast_path

if TYPE_CHECKING:
    import numpy.typing as npt

    from shmtf import _core

__all__ = [
    "deskew_cloud",
    "do_transform_cloud",
    "from_msg_msg",
    "to_msg_msg",
    "transform_points",
]

_SIZES = {PointField.FLOAT32: 4, PointField.FLOAT64: 8}
_NATIVE_BIG = sys.byteorder == "big"


class _Layout(NamedTuple):
    """Where x, y and z are in a cloud's data, checked against its length."""

    offsets: tuple[int, int, int]
    sizes: tuple[int, int, int]
    swap: bool  # the cloud's byte order is not this machine's


def to_msg_msg(msg: Any) -> Any:
    """The message itself (a PointCloud2 is its own message form)."""
    return msg


def from_msg_msg(msg: Any) -> Any:
    """The message itself (a PointCloud2 is its own message form)."""
    return msg


def transform_points(point_cloud: npt.ArrayLike, transform: Transform) -> npt.NDArray[Any]:
    """Map an (N, 3) array of points by a ``geometry_msgs/Transform``: ``R p + t`` per row.

    Args:
        point_cloud: (N, 3) coordinates in the transform's child (source) frame.
        transform: a ``geometry_msgs/Transform`` (a ``TransformStamped``'s ``.transform``).

    Returns:
        (N, 3) float64 coordinates in the target frame (tf2_sensor_msgs' numbers exactly:
        the same matrix and the same contraction).
    """
    tr, q = transform.translation, transform.rotation
    m = np.array(rotation_matrix(q.x, q.y, q.z, q.w)).reshape(3, 3)
    pts = np.asarray(point_cloud)
    out: npt.NDArray[Any] = np.einsum("ij, pj -> pi", m, pts) + np.array([tr.x, tr.y, tr.z])
    return out


def _layout(cloud: PointCloud2) -> _Layout:
    """Find x, y, z in ``cloud.fields`` and check that every point lies inside ``cloud.data``."""
    found: dict[str, tuple[int, int]] = {}
    for f in cloud.fields:
        if f.name in ("x", "y", "z"):
            if f.name in found:
                raise InvalidArgumentException(f"PointCloud2 has two fields named {f.name!r}")
            size = _SIZES.get(f.datatype)
            if size is None or f.count != 1:
                raise InvalidArgumentException(
                    f"PointCloud2 field {f.name!r} must be one FLOAT32 or FLOAT64 "
                    f"(datatype {f.datatype}, count {f.count})"
                )
            if f.offset + size > cloud.point_step:
                raise InvalidArgumentException(
                    f"PointCloud2 field {f.name!r} at offset {f.offset} does not fit in "
                    f"point_step {cloud.point_step}"
                )
            found[f.name] = (int(f.offset), size)
    missing = [n for n in ("x", "y", "z") if n not in found]
    if missing:
        raise InvalidArgumentException(
            f"Point cloud needs the fields x, y, and z for the transformation (missing: "
            f"{', '.join(missing)})"
        )
    h, w, step, row = (
        int(cloud.height),
        int(cloud.width),
        int(cloud.point_step),
        int(cloud.row_step),
    )
    if h and w:
        need = (h - 1) * row + w * step
        if h > 1 and row < w * step:
            raise InvalidArgumentException(
                f"PointCloud2 row_step {row} is shorter than width * point_step ({w} * {step})"
            )
        if len(cloud.data) < need:
            raise InvalidArgumentException(
                f"PointCloud2 data has {len(cloud.data)} bytes; height {h}, width {w}, "
                f"point_step {step}, row_step {row} need {need}"
            )
    xo, xs = found["x"]
    yo, ys = found["y"]
    zo, zs = found["z"]
    return _Layout((xo, yo, zo), (xs, ys, zs), bool(cloud.is_bigendian) != _NATIVE_BIG)


def _copy_data(cloud: PointCloud2) -> array.array[int]:
    """A copy of the cloud's bytes (a memcpy for the array.array a message holds)."""
    return array.array("B", cloud.data)


def _result(cloud: PointCloud2, header: Header, data: array.array[int]) -> PointCloud2:
    res = PointCloud2(
        header=header,
        height=cloud.height,
        width=cloud.width,
        fields=list(cloud.fields),
        is_bigendian=cloud.is_bigendian,
        point_step=cloud.point_step,
        row_step=cloud.row_step,
        is_dense=cloud.is_dense,
    )
    # Set the slot itself: the generated setter copies an array.array('B') once more (unless
    # ROS_PYTHON_CHECK_FIELDS is set), and ``data`` is already this message's own copy.
    res._data = data
    return res


def _transformed(
    cloud: PointCloud2,
    header: Header,
    parts: tuple[float, float, float, float, float, float, float],
) -> PointCloud2:
    layout = _layout(cloud)
    tx, ty, tz, qx, qy, qz, qw = parts
    m = (*rotation_matrix(qx, qy, qz, qw), tx, ty, tz)
    data = _copy_data(cloud)
    _msgkernels.transform_xyz(
        data,
        int(cloud.height),
        int(cloud.width),
        int(cloud.row_step),
        int(cloud.point_step),
        layout.offsets,
        layout.sizes,
        layout.swap,
        m,
    )
    return _result(cloud, header, data)


def do_transform_cloud(cloud: PointCloud2, transform: Transform | TransformStamped) -> PointCloud2:
    """Map a ``PointCloud2``'s x, y, z by ``transform``; everything else is copied.

    Args:
        cloud: the cloud, in the transform's child (source) frame; it is not modified.
        transform: a ``TransformStamped`` (the result then takes its ``frame_id``) or a
            bare ``Transform`` (the result keeps the cloud's ``frame_id``).

    Returns:
        A new cloud with the input's stamp and layout.

    Raises:
        InvalidArgumentException: the cloud lacks float x, y or z, or its layout does
            not fit its data.
    """
    hdr = Header(stamp=cloud.header.stamp, frame_id=cloud.header.frame_id)
    if isinstance(transform, TransformStamped):
        hdr.frame_id = transform.header.frame_id
        transform = transform.transform
    tr, q = transform.translation, transform.rotation
    return _transformed(cloud, hdr, (tr.x, tr.y, tr.z, q.x, q.y, q.z, q.w))


def _fast_cloud(cloud: PointCloud2, t: _core.Transform) -> PointCloud2:
    """do_transform_cloud with a shmtf.Transform: Buffer.transform()'s path, same result."""
    reduced: Any = t.__reduce__()  # the Transform's constructor arguments, as tuples
    _cls, (tr, q, _stamp, frame_id, _child) = reduced
    hdr = Header(stamp=cloud.header.stamp, frame_id=frame_id)
    return _transformed(cloud, hdr, (*tr, *q))


def _coordinate_views(cloud: PointCloud2, data: Any, layout: _Layout) -> list[npt.NDArray[Any]]:
    """(height, width) views of x, y and z inside ``data`` (writable when ``data`` is)."""
    order = ">" if bool(cloud.is_bigendian) else "<"
    shape = (int(cloud.height), int(cloud.width))
    strides = (int(cloud.row_step), int(cloud.point_step))
    return [
        np.ndarray(shape, np.dtype(f"{order}f{size}"), data, offset, strides)
        for offset, size in zip(layout.offsets, layout.sizes, strict=True)
    ]


def deskew_cloud(
    buffer: Any,
    cloud: PointCloud2,
    target_frame: str,
    stamps_ns: npt.ArrayLike,
) -> PointCloud2:
    """Map each point of ``cloud`` into ``target_frame`` by the transform at its own time.

    A spinning lidar takes a sweep's points over its whole period; mapping each by the
    transform at the time it was taken (into a frame that does not move with the sensor,
    e.g. ``odom``) removes the smear of the sensor's own motion.

    Args:
        buffer: a :class:`shmtf.Buffer`.
        cloud: the sweep, in its sensor frame (``cloud.header.frame_id``); not modified.
        target_frame: the frame to map the points into.
        stamps_ns: integer nanoseconds, one per point in row-major order (N = height * width).

    Returns:
        A new cloud in ``target_frame`` with the input's stamp and layout.

    Raises:
        The tf2 exception of the first point whose time cannot be answered (all of them
        are TransformExceptions); InvalidArgumentException for a bad layout.
    """
    layout = _layout(cloud)
    n = int(cloud.height) * int(cloud.width)
    stamps = np.asarray(stamps_ns)
    if stamps.shape != (n,):
        raise InvalidArgumentException(
            f"deskew_cloud needs one stamp per point: {n} points, stamps of shape {stamps.shape}"
        )
    data = _copy_data(cloud)
    views = _coordinate_views(cloud, memoryview(data).cast("B"), layout)
    pts = np.empty((n, 3), dtype=np.float64)
    for i, v in enumerate(views):
        pts[:, i] = v.reshape(n)
    out = buffer.transform_points(pts, target_frame, cloud.header.frame_id, stamps)
    for i, v in enumerate(views):
        v[...] = out[:, i].reshape(v.shape)
    hdr = Header(stamp=cloud.header.stamp, frame_id=target_frame)
    return _result(cloud, hdr, data)


TransformRegistration().add(PointCloud2, do_transform_cloud)
ConvertRegistration().add_to_msg(PointCloud2, to_msg_msg)
ConvertRegistration().add_from_msg(PointCloud2, from_msg_msg)
register_fast_path(do_transform_cloud, _fast_cloud)
