"""``echo TARGET SOURCE``: one transform, in the forms tf2_echo prints.

The transform maps points given in SOURCE into TARGET, the same argument order
as ``tf2_echo`` (its first argument is the lookup's target) and as
``Buffer.lookup(target, source)``. Rotations are quaternions (x, y, z, w) as in
ROS, and roll/pitch/yaw are tf2's ``Matrix3x3::getRPY`` angles (fixed axes
X, Y, Z; the rotation is ``Rz(yaw) * Ry(pitch) * Rx(roll)``).
"""

from __future__ import annotations

import decimal
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from shmtf.reader.buffer import Buffer

__all__ = ["EchoResult", "echo", "parse_time", "rpy_from_quaternion"]

Vec3 = tuple[float, float, float]


@dataclass(frozen=True)
class EchoResult:
    """The transform from ``source`` into ``target`` at ``stamp_ns``.

    Attributes:
        requested_ns: the time asked for (0: tf2's latest common time).
        stamp_ns: the time of the result (for a chain of static frames, the requested time).
        translation: x, y, z in metres, of SOURCE's origin in TARGET.
        rotation: quaternion x, y, z, w as computed (not renormalized).
        rpy_rad: roll, pitch, yaw in radians.
        matrix: the 4x4 homogeneous matrix, row-major, that maps SOURCE points into TARGET.
    """

    target: str
    source: str
    requested_ns: int
    stamp_ns: int
    translation: Vec3
    rotation: tuple[float, float, float, float]
    rpy_rad: Vec3
    matrix: tuple[tuple[float, ...], ...]

    @property
    def rpy_deg(self) -> Vec3:
        """roll, pitch, yaw in degrees."""
        r, p, y = self.rpy_rad
        return (math.degrees(r), math.degrees(p), math.degrees(y))


def rpy_from_quaternion(x: float, y: float, z: float, w: float) -> Vec3:
    """Roll, pitch, yaw (radians) of a quaternion, as tf2's ``Matrix3x3::getRPY`` computes them.

    The quaternion is normalized first, as ``tf2::Matrix3x3(q)`` does.
    """
    n = math.sqrt(x * x + y * y + z * z + w * w)
    if n == 0.0:
        return (0.0, 0.0, 0.0)
    x, y, z, w = x / n, y / n, z / n, w / n
    m00 = 1.0 - 2.0 * (y * y + z * z)
    m01 = 2.0 * (x * y - z * w)
    m02 = 2.0 * (x * z + y * w)
    m10 = 2.0 * (x * y + z * w)
    m20 = 2.0 * (x * z - y * w)
    m21 = 2.0 * (y * z + x * w)
    m22 = 1.0 - 2.0 * (x * x + y * y)
    if abs(m20) >= 1.0:  # gimbal lock: tf2 sets yaw to 0
        if m20 < 0.0:
            return (math.atan2(m01, m02), math.pi / 2.0, 0.0)
        return (math.atan2(-m01, -m02), -math.pi / 2.0, 0.0)
    pitch = -math.asin(m20)
    c = math.cos(pitch)
    return (math.atan2(m21 / c, m22 / c), pitch, math.atan2(m10 / c, m00 / c))


def parse_time(text: str) -> int:
    """Parse ``--time``: seconds of ROS time, exactly (``1.9`` is 1_900_000_000 ns, not 1 ns less).

    Raises:
        ValueError: not a non-negative decimal number.
    """
    try:
        value = decimal.Decimal(text.strip())
    except decimal.InvalidOperation:
        raise ValueError(f"not a time in seconds: {text!r}") from None
    if not value.is_finite() or value < 0:
        raise ValueError(f"a time must be a non-negative number of seconds, not {text!r}")
    return int((value * 1_000_000_000).to_integral_value(rounding=decimal.ROUND_HALF_EVEN))


def echo(buffer: Buffer, target: str, source: str, time_ns: int = 0,
         timeout_s: float = 0.0) -> EchoResult:
    """Look the transform up and express it every way tf2_echo does.

    With ``timeout_s``, wait that long for a transform that cannot be computed yet: the
    Buffer's lookup with a timeout, which sleeps on the segment's notify word and looks
    again each time the writer stores.

    Raises:
        TransformException: tf2's lookup error (LookupException, ExtrapolationException...).
    """
    t = buffer.lookup(target, source, time_ns, timeout_s)
    tx, ty, tz = (float(v) for v in t.translation)
    qx, qy, qz, qw = (float(v) for v in t.rotation)
    matrix = tuple(tuple(float(v) for v in row) for row in t.as_matrix())
    return EchoResult(
        target=target,
        source=source,
        requested_ns=time_ns,
        stamp_ns=int(t.stamp_ns),
        translation=(tx, ty, tz),
        rotation=(qx, qy, qz, qw),
        rpy_rad=rpy_from_quaternion(qx, qy, qz, qw),
        matrix=matrix,
    )
