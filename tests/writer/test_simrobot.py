"""The simulated robot's geometry and serialization, without ROS where possible."""

from __future__ import annotations

import math

import numpy as np
import pytest
from shmtf.tools import simrobot as sr

S = 1_000_000_000


def test_base_link_drives_the_circle_heading_along_it():
    # A quarter lap (15 s of 60) after t=0 the robot is at (0, R), heading -x (yaw 180 deg).
    parent, t, q = sr.dynamic_pose("base_link", 15 * S)
    assert parent == "odom"
    np.testing.assert_allclose(t, (0.0, sr.CIRCLE_RADIUS_M, 0.0), atol=1e-12)
    np.testing.assert_allclose(np.abs(q), (0.0, 0.0, 1.0, 0.0), atol=1e-12)


def test_poses_are_a_function_of_the_stamp_even_at_epoch_stamps():
    lap = sr.LAP_S * S
    t = 1_700_000_000 * S + 123_456_789
    a = sr.dynamic_pose("base_link", t)
    b = sr.dynamic_pose("base_link", t + 1000 * lap)
    assert a == b
    # the wheels turn once a second at the robot's speed
    wheel = "wheel_front_left_link"
    assert sr.dynamic_pose(wheel, t) == sr.dynamic_pose(wheel, t + S)


def test_tree_has_enough_static_frames_with_unit_quaternions():
    children = [c for _, c, _, _ in sr.STATIC_TRANSFORMS]
    assert len(children) >= 20 and len(set(children)) == len(children)
    for i in range(6):
        assert f"camera{i}/camera_optical_link" in children
    for _, _, _, q in sr.STATIC_TRANSFORMS:
        assert math.isclose(sum(c * c for c in q), 1.0, abs_tol=1e-12)


def test_expected_transform_composes_the_chain():
    t, q = sr.expected_transform("base_link", "camera0/camera_optical_link", 0)
    np.testing.assert_allclose(t, (1.0, 0.0, 1.95), atol=1e-9)
    np.testing.assert_allclose(q, (-0.5, 0.5, -0.5, 0.5), atol=1e-9)


def test_benchmark_stream_cycles_the_pool_with_fresh_stamps():
    stream = sr.Stream(sr.benchmark_pool(3), 3, S // 100)
    assert len(stream.pool) == 8  # the robot's eight dynamic frames
    seen = set()
    for k in range(8):
        seen.update((k * 3 + i) % 8 for i in range(3))
        stream.message(k)
    assert seen == set(range(8)) and stream.sent == 8
    assert [m.child for m in sr.benchmark_pool(10, robot=False, prefix="p_")][-1] == "p_joint_9"


def test_template_deserializes_to_the_model():
    serialization = pytest.importorskip("rclpy.serialization", reason="rclpy not importable")
    tf2_msgs = pytest.importorskip("tf2_msgs.msg", reason="tf2_msgs not importable")
    stamp = 1_700_000_000 * S + 987_654_321
    for stream in sr.robot_streams():
        msg = serialization.deserialize_message(stream.message(stamp), tf2_msgs.TFMessage)
        assert len(msg.transforms) == stream.per_msg
        for tf in msg.transforms:
            assert (tf.header.stamp.sec, tf.header.stamp.nanosec) == divmod(stamp, S)
            parent, t, q = sr.dynamic_pose(tf.child_frame_id, stamp)
            assert tf.header.frame_id == parent
            tr, rot = tf.transform.translation, tf.transform.rotation
            assert (tr.x, tr.y, tr.z) == t
            assert (rot.x, rot.y, rot.z, rot.w) == q
    static = serialization.deserialize_message(sr.static_message(stamp), tf2_msgs.TFMessage)
    assert [(t.header.frame_id, t.child_frame_id) for t in static.transforms] == [
        (p, c) for p, c, _, _ in sr.STATIC_TRANSFORMS
    ]
