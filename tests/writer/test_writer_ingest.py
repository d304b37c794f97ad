"""The writer's ingest thread in this process: a publisher and a StoreListener(thread=True).

Both nodes live in one rclpy context of their own on an unused domain, and no executor spins
either: whatever reaches the store was taken by the listener's ingest thread. The end-to-end
behaviour (a flood from another process, the executor asleep, SIGTERM) is in
test_writer_e2e.py.
"""

from __future__ import annotations

import contextlib
import logging
import os
import time
import uuid
from collections.abc import Iterator

import pytest
from shmtf.reader import snapshot
from shmtf.writer import TransformStore
from support.writer import S, needs_ros, wait_until

pytestmark = [pytest.mark.slow, pytest.mark.ros, needs_ros]


@pytest.fixture
def store() -> Iterator[TransformStore]:
    st = TransformStore.create(
        f"/shmtf_wingest_{os.getpid()}_{uuid.uuid4().hex[:10]}", max_frames=64, heartbeat_hz=0
    )
    try:
        yield st
    finally:
        st.close()
        st.unlink()


def _tf(child: str, stamp_ns: int) -> object:
    from geometry_msgs.msg import TransformStamped
    from tf2_msgs.msg import TFMessage

    m = TransformStamped()
    m.header.frame_id, m.child_frame_id = "map", child
    m.header.stamp.sec, m.header.stamp.nanosec = divmod(stamp_ns, S)
    m.transform.rotation.w = 1.0
    return TFMessage(transforms=[m])


@contextlib.contextmanager
def _held(lock: object) -> Iterator[None]:
    """Hold a Python lock, or run a thread that holds the C writer's lock (joined at the end)."""
    import threading

    if isinstance(lock, threading.Thread):
        lock.start()
        time.sleep(0.05)
        try:
            yield
        finally:
            lock.join()
    else:
        with lock:  # type: ignore[attr-defined]
            yield


def _heartbeat(store: TransformStore) -> int:
    """The header's heartbeat, read through a mapping of our own (no lock of the store's)."""
    return int(snapshot(store.name).header["heartbeat_mono_ns"])


@pytest.mark.parametrize(
    ("raw", "path"),
    [(True, "c"), (True, "c-wait"), (True, "python"), (False, "python")],
    ids=["c", "c-wait", "raw", "typed"],
)
def test_the_ingest_thread_feeds_the_store_without_an_executor_and_a_stall_stops_the_heartbeat(
    ros_context, store, raw, path, caplog, monkeypatch, procs
):
    import threading

    import rclpy

    from shmtf.ingest.rclloop import CTakeLoop, unavailable

    if path.startswith("c") and unavailable() is not None:
        pytest.skip(f"the C take loop is unavailable: {unavailable()}")
    if path == "python":
        monkeypatch.setenv("SHMTF_TAKE_LOOP", "python")
    if path == "c-wait":  # the C loop's own thread waits on the subscriptions
        monkeypatch.setenv("SHMTF_TAKE_LOOP", "wait")
    from tf2_msgs.msg import TFMessage

    from shmtf.ingest.listener import StoreListener, tf_qos, tf_static_qos

    node = rclpy.create_node("shmtf_test_ingest", context=ros_context)
    pub_node = rclpy.create_node("shmtf_test_ingest_pub", context=ros_context)
    listener = None
    try:
        pub = pub_node.create_publisher(TFMessage, "/tf", tf_qos())
        static_pub = pub_node.create_publisher(TFMessage, "/tf_static", tf_static_qos())
        listener = StoreListener(node, store, raw=raw, thread=True)
        assert listener.ingest is not None and listener.ingest.alive
        assert isinstance(listener.ingest, CTakeLoop) == path.startswith("c")
        if isinstance(listener.ingest, CTakeLoop):  # rmw_fastrtps has new-message callbacks
            assert listener.ingest.mode == ("wait" if path == "c-wait" else "events")
        # on system time the C loop writes the heartbeat itself; the Python paths need the timer
        assert listener.c_beats == path.startswith("c")
        assert list(node.subscriptions) == []  # nothing for an executor to wake for
        wait_until(lambda: pub.get_subscription_count() >= 1, 15.0, "/tf matched")
        wait_until(lambda: static_pub.get_subscription_count() >= 1, 15.0, "/tf_static matched")

        pub.publish(_tf("odom", 1 * S))
        static_pub.publish(_tf("lidar", 0))
        wait_until(lambda: store.counters()["stored"] == 2, 10.0, "two transforms stored")
        kinds = {f.name: f.kind for f in snapshot(store.name).frames}
        assert kinds["odom"] == "dynamic" and kinds["lidar"] == "static"
        assert listener.ingest_problem() is None

        # A stuck ingest thread: hold the store's lock (the C writer's, for the C loop), so that
        # it blocks on the next message. It comes from another process: Fast DDS delivers within
        # a process on the publishing thread (where rclpy's publish holds the GIL), so a stuck
        # store would stall the test itself.
        other = procs.role("pub", "shmtf_test_ingest_stuck_pub")
        assert other.call("wait_subs", topic="/tf", count=1)["count"] >= 1
        holder = threading.Thread(target=store.core_writer._hold, args=(1.5,))
        lock = store._lock if path == "python" else holder
        with caplog.at_level(logging.ERROR, logger="shmtf.ingest.listener"), _held(lock):
            beat = _heartbeat(store)  # the C loop beats itself, but not past the held lock
            other.call("tf", transforms=[["map", "odom", 2 * S, [0.0, 0.0, 0.0], [0, 0, 0, 1]]])
            time.sleep(0.8)  # past the loop's 0.5 s
            problem = listener.ingest_problem()
            assert problem is not None and "has not come round" in problem, problem
            listener.tick()  # the executor's heartbeat timer, by hand
            assert _heartbeat(store) == beat  # withheld: readers will call the writer stale
        assert "heartbeat withheld" in caplog.text
        wait_until(lambda: listener.ingest_problem() is None, 5.0, "the thread coming round")
        listener.tick()
        wait_until(lambda: _heartbeat(store) > beat, 2.0, "the heartbeat again")
        assert store.counters()["stored"] == 3  # the message it was stuck on, stored

        # A thread that has stopped: no more heartbeats either.
        assert listener.ingest.close() is True  # stopped and joined
        assert not listener.ingest.alive
        assert listener.ingest_problem() == (
            "the C /tf take loop is not running"
            if path.startswith("c")
            else "the /tf ingest thread is not running"
        )
        beat = _heartbeat(store)
        time.sleep(0.01)
        listener.tick()
        assert _heartbeat(store) == beat
    finally:
        if listener is not None:
            listener.close()
            assert listener.ingest is not None and not listener.ingest.alive
        pub_node.destroy_node()
        node.destroy_node()


def test_the_c_loop_beats_on_system_time_only_while_the_python_timer_checks_in(
    ros_context, store, monkeypatch
):
    """The C loop writes the heartbeat itself, so the executor need not wake at its rate; but a
    Python side that stops checking in (a hung executor) stops the beat, as it did before."""
    import rclpy

    from shmtf import _core
    from shmtf.ingest import listener as listener_module
    from shmtf.ingest.rclloop import CTakeLoop, unavailable

    if unavailable() is not None:
        pytest.skip(f"the C take loop is unavailable: {unavailable()}")
    monkeypatch.setattr(listener_module, "_WATCHDOG_S", 0.5)
    node = rclpy.create_node("shmtf_test_c_beat", context=ros_context)
    listener = None
    try:
        listener = listener_module.StoreListener(node, store, raw=True, thread=True)
        assert isinstance(listener.ingest, CTakeLoop) and listener.c_beats
        # beating with nobody ticking: the constructor's tick checked in
        first = _heartbeat(store)
        wait_until(lambda: _heartbeat(store) > first, 1.0, "a beat from the C loop")
        header = snapshot(store.name).header
        assert int(header["clock_kind"]) == _core.CLOCK_SYSTEM
        assert abs(int(header["writer_time_ns"]) - time.time_ns()) < 2 * S
        # no check-in for longer than the watchdog: the beat stops, and says so
        time.sleep(0.7)
        frozen = _heartbeat(store)
        time.sleep(0.3)
        assert _heartbeat(store) == frozen
        assert listener.ingest.stats()["beats_withheld"] > 0
        listener.tick()  # the timer, by hand: beating again
        wait_until(lambda: _heartbeat(store) > frozen, 1.0, "the beat after a check-in")
    finally:
        if listener is not None:
            listener.close()
        node.destroy_node()
