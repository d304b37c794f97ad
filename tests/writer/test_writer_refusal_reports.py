"""Refusals in the log: every reason that occurred is logged at least once per period, counted.

The C take loop hands refusals to Python through a small report ring. Under a flood of one
reason the ring used to keep only the latest 64 records, so the rarer reasons before the flood
(a malformed message, a name too long) were counted in the header but never logged, and the
number lost went to the debug log. Now the ring keeps at least one record of every reason, the
rest are counted by reason, and the count appears in the log once the reason's period is over.
"""

from __future__ import annotations

import logging
import os
import time
import uuid
from collections.abc import Iterator

import pytest
from shmtf.writer import TransformStore
from support.writer import needs_ros, wait_until

pytestmark = [pytest.mark.slow, pytest.mark.ros, needs_ros]

FLOOD = 300


@pytest.fixture
def store() -> Iterator[TransformStore]:
    st = TransformStore.create(
        f"/shmtf_wrefuse_{os.getpid()}_{uuid.uuid4().hex[:10]}", max_frames=64, heartbeat_hz=0
    )
    try:
        yield st
    finally:
        st.close()
        st.unlink()


def _message(pairs: list[tuple[str, str]]) -> object:
    from geometry_msgs.msg import TransformStamped
    from tf2_msgs.msg import TFMessage

    out = []
    for parent, child in pairs:
        m = TransformStamped()
        m.header.frame_id, m.child_frame_id = parent, child
        m.header.stamp.sec = 1
        m.transform.rotation.w = 1.0
        out.append(m)
    return TFMessage(transforms=out)


def test_a_flood_of_one_refusal_does_not_hide_the_rarer_ones_and_every_count_is_logged(
    ros_context, store, caplog
):
    import rclpy
    from tf2_msgs.msg import TFMessage

    from shmtf.ingest.listener import StoreListener, tf_qos
    from shmtf.ingest.rclloop import CTakeLoop, unavailable

    if unavailable() is not None:
        pytest.skip(f"the C take loop is unavailable: {unavailable()}")
    node = rclpy.create_node("shmtf_test_refusals", context=ros_context)
    pub_node = rclpy.create_node("shmtf_test_refusals_pub", context=ros_context)
    listener = None
    try:
        pub = pub_node.create_publisher(TFMessage, "/tf", tf_qos())
        listener = StoreListener(node, store, raw=True, thread=True)
        assert isinstance(listener.ingest, CTakeLoop)
        store._refusals._throttle.period_s = 0.3  # (5 s in the writer)
        wait_until(lambda: pub.get_subscription_count() >= 1, 15.0, "/tf matched")
        # the rare ones first, then the flood, all before the ring is drained
        pub.publish(_message([("map", "x" * 200)]))  # TF_NAME_TOO_LONG
        pub.publish(b"\x00\x01\x00\x00\xff\xff\xff\x7f")  # TF_MALFORMED_MESSAGE
        pub.publish(_message([("odom", "odom")] * FLOOD))  # TF_SELF_TRANSFORM
        wait_until(
            lambda: store.counters()["TF_SELF_TRANSFORM"] == FLOOD, 10.0, "the flood counted"
        )
        assert store.counters()["TF_NAME_TOO_LONG"] == 1
        assert store.counters()["TF_MALFORMED_MESSAGE"] == 1
        with caplog.at_level(logging.DEBUG, logger="shmtf"):
            listener.tick()  # drains the ring and logs
            first = caplog.text
            time.sleep(0.4)  # past the period
            listener.tick()
        assert "TF_NAME_TOO_LONG" in first and "TF_MALFORMED_MESSAGE" in first, first
        assert 'TF_SELF_TRANSFORM: Ignoring transform from authority ""' in first
        assert f"TF_SELF_TRANSFORM: {FLOOD - 1} more refused transforms" in caplog.text
        assert "not reported" not in caplog.text
    finally:
        if listener is not None:
            listener.close()
        pub_node.destroy_node()
        node.destroy_node()
