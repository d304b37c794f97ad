"""Serialized tf2_msgs/TFMessage by hand: the CDR bytes a raw /tf subscriber receives.

The tests and benches that feed the writer's C parser (``ingest_cdr``) or publish raw bytes
build their messages here, the one owner of the layout outside the parser itself. The layout
(XCDR1, plain CDR as rmw_fastrtps gives it): a 4-byte encapsulation header (``00 01 00 00``
little-endian, ``00 00 00 00`` big-endian), then, aligned from the end of that header, the
``uint32`` count of transforms and for each: ``int32 sec``, ``uint32 nanosec``, two strings
(``frame_id``, ``child_frame_id``: a ``uint32`` length counting the NUL, the bytes, the NUL),
and seven ``float64`` (translation x y z, rotation x y z w), 8-aligned.

``tests/writer/test_cdr_encoder.py`` holds these bytes equal to rclpy's ``serialize_message``.
Benches import it with tests/ on ``sys.path`` (as ``bench/concurrency.py`` does).
"""

from __future__ import annotations

import struct
from collections.abc import Iterable, Sequence

__all__ = [
    "ENCAPSULATION_BE",
    "ENCAPSULATION_LE",
    "Transform",
    "first_child_frame",
    "tfmessage",
    "transform",
]

ENCAPSULATION_LE = b"\x00\x01\x00\x00"
"""The encapsulation header of little-endian plain CDR (what every ROS 2 host here sends)."""
ENCAPSULATION_BE = b"\x00\x00\x00\x00"
"""The encapsulation header of big-endian plain CDR."""

Name = str | bytes
Transform = tuple[int, int, Name, Name, Sequence[float], Sequence[float]]
"""One TransformStamped: (sec, nanosec, frame_id, child_frame_id, (x, y, z), (qx, qy, qz, qw))."""

IDENTITY_Q = (0.0, 0.0, 0.0, 1.0)


def transform(
    parent: Name,
    child: Name,
    stamp_ns: int,
    xyz: Sequence[float] = (0.0, 0.0, 0.0),
    q: Sequence[float] = IDENTITY_Q,
) -> Transform:
    """A :data:`Transform` of ``child`` in ``parent`` stamped ``stamp_ns`` (ns since the epoch)."""
    sec, nanosec = divmod(int(stamp_ns), 1_000_000_000)
    return (sec, nanosec, parent, child, xyz, q)


def tfmessage(
    transforms: Iterable[Transform], *, big_endian: bool = False, count: int | None = None
) -> bytes:
    """The CDR bytes of a TFMessage holding ``transforms``.

    Anything the layout can carry is taken as it is, so that a test can send what no ROS
    publisher would: ``sec`` and ``nanosec`` out of range (packed modulo 2**32), non-finite
    floats, names with surrogates (encoded with ``surrogatepass``) or given as bytes.

    Args:
        transforms: the transforms, in order.
        big_endian: big-endian CDR (the parser must swap every field).
        count: the count field, if it should differ from ``len(transforms)`` (a damaged message).
    """
    items = list(transforms)
    e = ">" if big_endian else "<"
    out = bytearray(struct.pack(e + "I", len(items) if count is None else count % 2**32))

    def align(n: int) -> None:
        out.extend(bytes(-len(out) % n))

    def string(name: Name) -> None:
        data = name if isinstance(name, bytes) else name.encode("utf-8", "surrogatepass")
        align(4)
        out.extend(struct.pack(e + "I", len(data) + 1) + data + b"\0")

    for sec, nanosec, parent, child, xyz, q in items:
        align(4)
        out.extend(struct.pack(e + "II", sec % 2**32, nanosec % 2**32))
        string(parent)
        string(child)
        align(8)
        out.extend(struct.pack(e + "7d", *xyz, *q))
    return (ENCAPSULATION_BE if big_endian else ENCAPSULATION_LE) + bytes(out)


def first_child_frame(data: bytes) -> bytes:
    """The first transform's ``child_frame_id`` in little-endian TFMessage bytes, without NUL.

    Cheap enough for a subscriber's callback: two lengths read, no message built.
    """
    n = struct.unpack_from("<I", data, 4 + 12)[0]  # frame_id's length, after count and stamp
    at = 4 + 16 + n
    at += -(at - 4) % 4
    m = struct.unpack_from("<I", data, at)[0]
    return data[at + 4 : at + 4 + m - 1]
