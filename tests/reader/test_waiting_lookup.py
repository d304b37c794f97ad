"""A lookup that waits is answered by whatever arrives, wherever it lands.

The waiting path retries a lookup when the segment's notify word moves, and after a wait that
ends with no change only when where the Buffer reads from changed or the Buffer holds
transforms of its own (``set_transform`` from another thread moves no shared word). These pin
the second kind: transforms set on the Buffer by another thread while a lookup waits.
"""

from __future__ import annotations

import threading
import time

from geometry_msgs.msg import TransformStamped
from shmtf.writer import TransformStore
from support.store import DEFAULT_STORE, S, unique_name

import shmtf


def msg(parent: str, child: str, stamp: int, x: float) -> TransformStamped:
    m = TransformStamped()
    m.header.frame_id, m.child_frame_id = parent, child
    m.header.stamp.sec, m.header.stamp.nanosec = divmod(stamp, S)
    m.transform.translation.x = x
    m.transform.rotation.w = 1.0
    return m


def _later(fn, delay_s: float = 0.2) -> threading.Thread:
    def run() -> None:
        time.sleep(delay_s)
        fn()

    thread = threading.Thread(target=run)
    thread.start()
    return thread


def _timed_lookup(buf: shmtf.Buffer, stamp: int) -> tuple[float, float]:
    start = time.monotonic()
    t = buf.lookup("map", "camera", stamp, timeout=5.0)
    return float(t.translation[0]), time.monotonic() - start


def test_a_waiting_lookup_sees_a_transform_another_thread_sets_on_the_buffer():
    store = TransformStore.create(unique_name(), **DEFAULT_STORE)
    try:
        with shmtf.Buffer(name=store.name, timeout=1.0) as buf:
            buf.set_transform(msg("map", "camera", 1 * S, 1.0), "node")  # a local store exists
            thread = _later(lambda: buf.set_transform(msg("map", "camera", 2 * S, 2.0), "node"))
            x, took = _timed_lookup(buf, 2 * S)
            thread.join()
        assert x == 2.0 and took < 2.0, took  # within the millisecond polls, not the timeout
    finally:
        store.close()
        store.unlink()


def test_a_waiting_lookup_sees_the_first_transform_set_on_the_buffer_meanwhile():
    store = TransformStore.create(unique_name(), **DEFAULT_STORE)
    try:
        with shmtf.Buffer(name=store.name, timeout=1.0) as buf:  # no local store yet
            thread = _later(lambda: buf.set_transform(msg("map", "camera", 3 * S, 3.0), "node"))
            x, took = _timed_lookup(buf, 3 * S)
            thread.join()
        assert x == 3.0 and took < 2.0, took
    finally:
        store.close()
        store.unlink()


def test_a_waiting_lookup_with_no_writer_yet_sees_a_transform_set_on_the_buffer():
    with shmtf.Buffer(name=unique_name()) as buf:
        thread = _later(lambda: buf.set_transform(msg("map", "camera", 4 * S, 4.0), "node"))
        x, took = _timed_lookup(buf, 4 * S)
        thread.join()
    assert x == 4.0 and took < 2.0, took
