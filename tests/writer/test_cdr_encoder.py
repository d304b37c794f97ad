"""The tests' hand-made TFMessage bytes (support/cdr.py) are rclpy's, byte for byte.

Byte for byte but for the alignment padding: support.cdr writes zeros there, Fast DDS leaves
whatever its buffer held.

The writer's C parser is fed these bytes by the in-process, misuse and fuzz tests; if they drifted
from what rclpy (Fast DDS's CDR) puts on /tf, those tests would check a parser against a format
no publisher sends.
"""

from __future__ import annotations

import math

import pytest
from support import cdr
from support.writer import S, needs_ros

pytestmark = [pytest.mark.ros, needs_ros]

CASES = {
    "empty": [],
    "one": [cdr.transform("map", "odom", 5 * S + 7, (1.0, 2.0, 3.0), (0.0, 0.0, 0.6, 0.8))],
    "names_of_every_length_mod_8": [
        cdr.transform("m" * n, "c" * (n + 3), n * S, (n, -n, 0.5), (0.0, 0.0, 0.0, 1.0))
        for n in range(1, 10)
    ],
    "negative_stamp_and_nan": [cdr.transform("a", "b", -3 * S + 1, (math.nan, math.inf, -0.0))],
    "utf8_names": [cdr.transform("carte_é", "base_ß", S)],
}


def _message(transforms: list[cdr.Transform]) -> object:
    from geometry_msgs.msg import TransformStamped
    from tf2_msgs.msg import TFMessage

    msgs = []
    for sec, nanosec, parent, child, xyz, q in transforms:
        m = TransformStamped()
        m.header.stamp.sec, m.header.stamp.nanosec = sec, nanosec
        m.header.frame_id, m.child_frame_id = str(parent), str(child)
        tr, rot = m.transform.translation, m.transform.rotation
        tr.x, tr.y, tr.z = (float(v) for v in xyz)
        rot.x, rot.y, rot.z, rot.w = (float(v) for v in q)
        msgs.append(m)
    return TFMessage(transforms=msgs)


def _rclpy_bytes(transforms: list[cdr.Transform]) -> bytes:
    from rclpy.serialization import serialize_message

    return bytes(serialize_message(_message(transforms)))


@pytest.mark.parametrize("case", sorted(CASES))
def test_support_cdr_encodes_a_tfmessage_as_rclpy_serializes_it(case):
    from rclpy.serialization import deserialize_message
    from tf2_msgs.msg import TFMessage

    transforms = CASES[case]
    ours, theirs = cdr.tfmessage(transforms), _rclpy_bytes(transforms)
    assert len(ours) == len(theirs)
    differ = [i for i, (a, b) in enumerate(zip(ours, theirs, strict=True)) if a != b]
    assert all(ours[i] == 0 for i in differ), differ  # padding only: zeros here, not in Fast DDS
    assert repr(deserialize_message(ours, TFMessage)) == repr(_message(transforms))  # NaN too


def test_first_child_frame_reads_the_first_child_frame_id():
    data = _rclpy_bytes(CASES["names_of_every_length_mod_8"])
    assert cdr.first_child_frame(data) == b"cccc"


def test_big_endian_cdr_carries_the_same_fields_swapped():
    (t,) = CASES["one"]
    little, big = cdr.tfmessage([t]), cdr.tfmessage([t], big_endian=True)
    assert big[:4] == cdr.ENCAPSULATION_BE and little[:4] == cdr.ENCAPSULATION_LE
    assert len(big) == len(little)
    assert big[4:8] == little[4:8][::-1]  # the count
    assert big[-8:] == little[-8:][::-1]  # rotation w
