"""tf2_geometry_msgs for shmtf: transform geometry_msgs by a ``TransformStamped``.

The functions of ROS 2 Jazzy's ``tf2_geometry_msgs`` (Python), with the same names,
arguments and results, written for shmtf (that package is not on PyPI). Importing this
module registers them for :meth:`shmtf.Buffer.transform`, as importing tf2_geometry_msgs
does for tf2_ros's (see :mod:`shmtf.registration`; where tf2_ros is importable, its
registries are the ones filled).

tf2_geometry_msgs' arithmetic, which these follow:

* A quaternion (x, y, z, w) becomes a rotation matrix with the factor 2/|q|², so a
  quaternion that is not of unit length rotates as its normalised self; one whose squared
  norm is below float64's epsilon is the identity.
* A point maps to ``R p + t``; a vector to ``R v`` (the translation is ignored).
* A pose's orientation is the rotation ``R_transform R_pose`` read back as a unit
  quaternion with ``w >= 0``.
* A covariance (6x6, row-major, 36 numbers) has each of its four 3x3 blocks mapped to
  ``R B Rᵀ``, with ``R`` built from the *unnormalised* formula ``2(w² + x²) - 1, ...``
  (tf2_geometry_msgs' ``transform_covariance``); the result is a numpy array of 36.
* Results carry the transform's header (its ``frame_id`` is the target frame, its stamp
  the lookup's time).

One difference: tf2_geometry_msgs' ``do_transform_vector3`` zeroes the translation of the
``TransformStamped`` it is given, as a side effect; this one leaves its arguments alone.

Quaternions are (x, y, z, w) in the messages, as in ROS.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import (
    Point,
    Point32,
    PointStamped,
    PolygonStamped,
    Pose,
    PoseStamped,
    PoseWithCovarianceStamped,
    Quaternion,
    TransformStamped,
    Vector3,
    Vector3Stamped,
)
from std_msgs.msg import Header

from shmtf import _msgfast, _msgkernels
from shmtf._rotation import Matrix, rotation_matrix
from shmtf.registration import ConvertRegistration, TransformRegistration, register_fast_path

if TYPE_CHECKING:
    from collections.abc import Sequence

    import numpy.typing as npt

    from shmtf._core import Transform

__all__ = [
    "do_transform_point",
    "do_transform_polygon_stamped",
    "do_transform_pose",
    "do_transform_pose_stamped",
    "do_transform_pose_with_covariance_stamped",
    "do_transform_vector3",
    "from_msg_msg",
    "to_msg_msg",
    "transform_covariance",
]

_EPS = float(np.finfo(np.float64).eps)


def _apply(m: Matrix, x: float, y: float, z: float) -> tuple[float, float, float]:
    return (
        m[0] * x + m[1] * y + m[2] * z,
        m[3] * x + m[4] * y + m[5] * z,
        m[6] * x + m[7] * y + m[8] * z,
    )


def _unit(x: float, y: float, z: float, w: float) -> tuple[float, float, float, float]:
    """q/|q| (the rotation tf2_geometry_msgs' matrix stands for); identity when |q|² < eps."""
    nq = w * w + x * x + y * y + z * z
    if nq < _EPS:
        return (0.0, 0.0, 0.0, 1.0)
    n = math.sqrt(nq)
    return (x / n, y / n, z / n, w / n)


def _compose(
    a: tuple[float, float, float, float], b: tuple[float, float, float, float]
) -> tuple[float, float, float, float]:
    """Unit quaternion of rotation a·b, with w >= 0 (tf2_geometry_msgs' read-back sign)."""
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    x = aw * bx + ax * bw + ay * bz - az * by
    y = aw * by - ax * bz + ay * bw + az * bx
    z = aw * bz + ax * by - ay * bx + az * bw
    w = aw * bw - ax * bx - ay * by - az * bz
    n = math.sqrt(x * x + y * y + z * z + w * w)
    if w < 0.0:
        n = -n
    return (x / n, y / n, z / n, w / n)


def _parts(transform: Any) -> tuple[float, float, float, float, float, float, float]:
    """(tx, ty, tz, qx, qy, qz, qw) of a TransformStamped (or a bare Transform)."""
    tf = getattr(transform, "transform", transform)
    tr, q = tf.translation, tf.rotation
    return (tr.x, tr.y, tr.z, q.x, q.y, q.z, q.w)


# ----------------------------------------------------------------------------- conversions


def to_msg_msg(msg: Any) -> Any:
    """The message itself (these types are their own message form)."""
    return msg


def from_msg_msg(msg: Any) -> Any:
    """The message itself (these types are their own message form)."""
    return msg


# ----------------------------------------------------------------------------- points, vectors


def _point_stamped(hdr: Any, x: float, y: float, z: float) -> PointStamped:
    res = _msgfast.blank(PointStamped)
    res._header = hdr
    res._point = _msgfast.point(Point, x, y, z)
    return res


def do_transform_point(point: PointStamped, transform: TransformStamped) -> PointStamped:
    """Map a ``PointStamped`` by ``transform``: ``R p + t``, in the transform's frame.

    Args:
        point: the point, given in the transform's child (source) frame.
        transform: the transform from the point's frame into the target frame.

    Returns:
        A new ``PointStamped`` with the transform's header.
    """
    tx, ty, tz, qx, qy, qz, qw = _parts(transform)
    p = point.point
    rx, ry, rz = _apply(rotation_matrix(qx, qy, qz, qw), p.x, p.y, p.z)
    return _point_stamped(transform.header, rx + tx, ry + ty, rz + tz)


def do_transform_vector3(vector3: Vector3Stamped, transform: TransformStamped) -> Vector3Stamped:
    """Rotate a ``Vector3Stamped`` by ``transform`` (``R v``; the translation does not apply).

    Returns:
        A new ``Vector3Stamped`` with the transform's header.
    """
    _tx, _ty, _tz, qx, qy, qz, qw = _parts(transform)
    v = vector3.vector
    rx, ry, rz = _apply(rotation_matrix(qx, qy, qz, qw), v.x, v.y, v.z)
    res = _msgfast.blank(Vector3Stamped)
    res._header = transform.header
    res._vector = _msgfast.vector3(Vector3, rx, ry, rz)
    return res


# ----------------------------------------------------------------------------- poses


def _pose(parts: tuple[float, float, float, float, float, float, float], pose: Pose) -> Pose:
    tx, ty, tz, qx, qy, qz, qw = parts
    p, o = pose.position, pose.orientation
    rx, ry, rz = _apply(rotation_matrix(qx, qy, qz, qw), p.x, p.y, p.z)
    ox, oy, oz, ow = _compose(_unit(qx, qy, qz, qw), _unit(o.x, o.y, o.z, o.w))
    res = _msgfast.blank(Pose)
    res._position = _msgfast.point(Point, rx + tx, ry + ty, rz + tz)
    res._orientation = _msgfast.quaternion(Quaternion, ox, oy, oz, ow)
    return res


def do_transform_pose(pose: Pose, transform: TransformStamped) -> Pose:
    """Map a ``Pose`` by ``transform``: position ``R p + t``, orientation ``q_t q_p`` (w >= 0).

    Returns:
        A new ``Pose`` (it has no header; the stamped variants carry the transform's).
    """
    return _pose(_parts(transform), pose)


def do_transform_pose_stamped(pose: PoseStamped, transform: TransformStamped) -> PoseStamped:
    """Map a ``PoseStamped`` by ``transform``; the result has the transform's header."""
    res = _msgfast.blank(PoseStamped)
    res._pose = _pose(_parts(transform), pose.pose)
    res._header = transform.header
    return res


def transform_covariance(cov_in: Sequence[float], transform: TransformStamped) -> npt.NDArray[Any]:
    """Rotate a 6x6 pose covariance (36 numbers, row-major) by ``transform``'s rotation.

    Each 3x3 block B becomes ``R B Rᵀ``; R comes from the quaternion by the unnormalised
    formula ``r00 = 2(w² + x²) - 1`` etc., as in tf2_geometry_msgs (so the quaternion
    should be of unit length).

    Returns:
        The 36 transformed values, a float64 numpy array.
    """
    q = getattr(transform, "transform", transform).rotation
    q0, q1, q2, q3 = q.w, q.x, q.y, q.z
    r = np.array(
        [
            [2 * (q0 * q0 + q1 * q1) - 1, 2 * (q1 * q2 - q0 * q3), 2 * (q1 * q3 + q0 * q2)],
            [2 * (q1 * q2 + q0 * q3), 2 * (q0 * q0 + q2 * q2) - 1, 2 * (q2 * q3 - q0 * q1)],
            [2 * (q1 * q3 - q0 * q2), 2 * (q2 * q3 + q0 * q1), 2 * (q0 * q0 + q3 * q3) - 1],
        ]
    )
    cov = np.asarray(cov_in, dtype=np.float64).reshape(6, 6)
    out = np.empty((6, 6), dtype=np.float64)
    rt = r.T
    for i in (0, 3):
        for j in (0, 3):
            out[i : i + 3, j : j + 3] = r @ cov[i : i + 3, j : j + 3] @ rt
    return out.reshape(36)


def do_transform_pose_with_covariance_stamped(
    pose: PoseWithCovarianceStamped, transform: TransformStamped
) -> PoseWithCovarianceStamped:
    """Map a ``PoseWithCovarianceStamped``: the pose as a pose, the covariance rotated."""
    res = PoseWithCovarianceStamped()
    res.pose.pose = _pose(_parts(transform), pose.pose.pose)
    res.pose.covariance = transform_covariance(pose.pose.covariance, transform)
    res.header = transform.header
    return res


# ----------------------------------------------------------------------------- polygons


def do_transform_polygon_stamped(
    polygon: PolygonStamped, transform: TransformStamped
) -> PolygonStamped:
    """Map every vertex of a ``PolygonStamped`` as a point (``R p + t``).

    The vertices stay ``Point32``; as in tf2_geometry_msgs their values are the double
    results (a Point32 rounds to float32 only when serialised).
    """
    tx, ty, tz, qx, qy, qz, qw = _parts(transform)
    m = rotation_matrix(qx, qy, qz, qw)
    res = PolygonStamped()
    points = res.polygon.points
    for v in polygon.polygon.points:
        rx, ry, rz = _apply(m, v.x, v.y, v.z)
        points.append(_msgfast.point(Point32, rx + tx, ry + ty, rz + tz))
    res.header = transform.header
    return res


# ----------------------------------------------------------------------------- Buffer fast paths
# Buffer.transform() looks up a shmtf.Transform (no TransformStamped built) and calls these
# when the registered function is the one above: the same arithmetic, the same result.


def _core_parts(t: Transform) -> tuple[Any, tuple[float, float, float, float, float, float, float]]:
    """(header, (tx, ty, tz, qx, qy, qz, qw)) of a shmtf.Transform, in one call into C.

    ``__reduce__`` gives the Transform's constructor arguments as plain tuples (translation,
    rotation, stamp, frame_id, child_frame_id): cheaper than two numpy arrays.
    """
    reduced: Any = t.__reduce__()
    _cls, (tr, q, stamp_ns, frame_id, _child) = reduced
    return _msgfast.header(Header, Time, frame_id, stamp_ns), (*tr, *q)


def _fast_point(point: PointStamped, t: Transform) -> PointStamped:
    p = point.point
    return _msgkernels.point_stamped(t, p.x, p.y, p.z)


def _fast_pose_stamped(pose: PoseStamped, t: Transform) -> PoseStamped:
    hdr, parts = _core_parts(t)
    res = _msgfast.blank(PoseStamped)
    res._pose = _pose(parts, pose.pose)
    res._header = hdr
    return res


_msgkernels.set_point_classes(PointStamped, Header, Time, Point)
TransformRegistration().add(PointStamped, do_transform_point)
TransformRegistration().add(Vector3Stamped, do_transform_vector3)
TransformRegistration().add(PoseStamped, do_transform_pose_stamped)
TransformRegistration().add(PoseWithCovarianceStamped, do_transform_pose_with_covariance_stamped)
TransformRegistration().add(PolygonStamped, do_transform_polygon_stamped)
for _cls in (Vector3Stamped, PoseStamped, PointStamped):
    ConvertRegistration().add_to_msg(_cls, to_msg_msg)
    ConvertRegistration().add_from_msg(_cls, from_msg_msg)
register_fast_path(do_transform_point, _fast_point)
register_fast_path(do_transform_pose_stamped, _fast_pose_stamped)
