"""The rotation matrix of a quaternion, as tf2_geometry_msgs and tf2_sensor_msgs build it."""

from __future__ import annotations

import numpy as np

__all__ = ["Matrix", "rotation_matrix"]

#: A 3x3 matrix, row-major.
Matrix = tuple[float, float, float, float, float, float, float, float, float]

_EPS = float(np.finfo(np.float64).eps)


def rotation_matrix(x: float, y: float, z: float, w: float) -> Matrix:
    """Row-major rotation matrix of quaternion (x, y, z, w), as tf2's Python conversions build it.

    The factor 2/|q|² makes any non-zero quaternion a rotation (that of q/|q|); below
    float64's epsilon in squared norm the identity is returned. The operations and their
    order are those of tf2_geometry_msgs' ``_get_mat_from_quat``, so the numbers are too.
    """
    nq = w * w + x * x + y * y + z * z
    if nq < _EPS:
        return (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)
    sx, sy, sz = x * 2.0 / nq, y * 2.0 / nq, z * 2.0 / nq
    wx, wy, wz = sx * w, sy * w, sz * w
    xx, xy, xz = sx * x, sy * x, sz * x
    yy, yz = sy * y, sz * y
    zz = sz * z
    return (
        1.0 - (yy + zz), xy - wz, xz + wy,
        xy + wz, 1.0 - (xx + zz), yz - wx,
        xz - wy, yz + wx, 1.0 - (xx + yy),
    )  # fmt: skip
