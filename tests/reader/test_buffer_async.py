"""tf2_ros's asynchronous calls: futures that resolve when the writer stores the transform."""

from __future__ import annotations

import asyncio
import time

import pytest
from support.store import S, open_store_and_buffer

pytest.importorskip("rclpy")
pytest.importorskip("geometry_msgs.msg")


def wait_done(future, seconds=5.0):
    deadline = time.monotonic() + seconds
    while not future.done() and time.monotonic() < deadline:
        time.sleep(0.005)
    return future.done()


def test_wait_for_transform_async_resolves_with_the_transform_once_it_is_stored():
    with open_store_and_buffer() as (store, buf):
        store.set_transform("map", "odom", 1 * S, (1.0, 0.0, 0.0), (0, 0, 0, 1))
        future = buf.wait_for_transform_async("map", "base", 1 * S)
        time.sleep(0.05)
        assert not future.done()  # base does not exist yet
        store.set_transform("odom", "base", 1 * S, (0.0, 2.0, 0.0), (0, 0, 0, 1))
        assert wait_done(future)
        msg = future.result()  # tf2_ros sets the looked-up TransformStamped
        assert (msg.header.frame_id, msg.child_frame_id) == ("map", "base")
        assert (msg.transform.translation.x, msg.transform.translation.y) == (1.0, 2.0)


def test_wait_for_transform_async_is_done_at_once_when_the_transform_is_there():
    with open_store_and_buffer() as (store, buf):
        store.set_transform("map", "odom", 1 * S, (1.0, 0.0, 0.0), (0, 0, 0, 1))
        assert buf.wait_for_transform_async("map", "odom", 1 * S).done()


def test_lookup_transform_async_returns_the_transform_stamped():
    with open_store_and_buffer() as (store, buf):
        store.set_transform("map", "odom", 1 * S, (1.0, 0.0, 0.0), (0, 0, 0, 1))
        store.set_transform("map", "odom", 3 * S, (3.0, 0.0, 0.0), (0, 0, 0, 1))
        msg = asyncio.run(buf.lookup_transform_async("map", "odom", 2 * S))
        assert (msg.header.frame_id, msg.child_frame_id) == ("map", "odom")
        assert msg.transform.translation.x == pytest.approx(2.0, abs=1e-12)


def test_close_cancels_futures_still_waiting():
    with open_store_and_buffer() as (_store, buf):
        future = buf.wait_for_transform_async("map", "nowhere", 1 * S)
        buf.close()
        assert future.cancelled()


def test_wait_for_transform_full_async_resolves_with_the_full_lookup():
    with open_store_and_buffer() as (store, buf):
        store.set_transform("map", "odom", 1 * S, (1.0, 0.0, 0.0), (0, 0, 0, 1))
        store.set_transform("map", "odom", 3 * S, (3.0, 0.0, 0.0), (0, 0, 0, 1))
        future = buf.wait_for_transform_full_async("odom", 1 * S, "base", 3 * S, "map")
        time.sleep(0.05)
        assert not future.done()  # base does not exist yet
        store.set_transform("odom", "base", 3 * S, (0.0, 2.0, 0.0), (0, 0, 0, 1))
        assert wait_done(future)
        msg = future.result()
        want = buf.lookup_transform_full("odom", 1 * S, "base", 3 * S, "map")
        assert (msg.header.frame_id, msg.child_frame_id) == ("odom", "base")
        assert msg.transform.translation.x == want.transform.translation.x == 2.0
        assert msg.transform.translation.y == 2.0
        done = buf.wait_for_transform_full_async("odom", 1 * S, "base", 3 * S, "map")
        assert done.done() and done.result().transform.translation.x == 2.0


def test_lookup_transform_full_async_returns_the_transform_stamped():
    with open_store_and_buffer() as (store, buf):
        store.set_transform("map", "odom", 1 * S, (1.0, 0.0, 0.0), (0, 0, 0, 1))
        store.set_transform("map", "odom", 3 * S, (3.0, 0.0, 0.0), (0, 0, 0, 1))
        msg = asyncio.run(buf.lookup_transform_full_async("odom", 3 * S, "odom", 1 * S, "map"))
        assert msg.transform.translation.x == pytest.approx(-2.0, abs=1e-12)


def test_a_future_waiting_for_a_transform_set_on_the_buffer_is_done_when_set_transform_returns():
    from geometry_msgs.msg import TransformStamped

    with open_store_and_buffer() as (_store, buf):
        future = buf.wait_for_transform_async("map", "tool", 1 * S)
        m = TransformStamped()
        m.header.frame_id, m.child_frame_id = "map", "tool"
        m.header.stamp.sec = 1
        m.transform.translation.x, m.transform.rotation.w = 0.5, 1.0
        buf.set_transform(m, "node")
        assert future.done()  # no wait: resolved in set_transform, as tf2_ros's callbacks do
        assert future.result().transform.translation.x == 0.5
