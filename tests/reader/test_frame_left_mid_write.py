"""A frame left mid-write (issue #16): its seq stays odd, as when a writer dies inside an insert.

A lookup through it waits the frame out, but without holding the GIL (other threads keep
running Python), for at most SHMTF_CONTENDED_NS, or the caller's timeout when there is one;
then it raises SegmentContendedError (a TransformException), and can_transform answers False
with the reason, as tf2's canTransform does for what it cannot answer. The segment is a real
one in /dev/shm, its frame's seq forced odd through a writable mapping of its own.
"""

from __future__ import annotations

import threading
import time

import pytest
from support.store import S, odd_frame, open_store_and_buffer

import shmtf

IDENTITY = (0.0, 0.0, 0.0, 1.0)


@pytest.fixture
def stuck():
    """A Buffer on a segment map -> odom -> base whose frame odom is left mid-write."""
    with open_store_and_buffer() as (store, buf):
        store.set_transform("map", "odom", 1 * S, (1.0, 0.0, 0.0), IDENTITY)
        store.set_transform("odom", "base", 1 * S, (0.0, 1.0, 0.0), IDENTITY)
        assert buf.lookup("map", "base").translation.tolist() == [1.0, 1.0, 0.0]
        with odd_frame(store.name, "odom"):
            yield buf


def test_a_lookup_waiting_out_a_frame_left_mid_write_lets_other_threads_run(stuck):
    gaps: list[float] = []
    stop = threading.Event()

    def spin() -> None:
        last = time.perf_counter()
        while not stop.is_set():
            now = time.perf_counter()
            gaps.append(now - last)
            last = now

    other = threading.Thread(target=spin)
    other.start()
    t0 = time.monotonic()
    try:
        with pytest.raises(shmtf.SegmentContendedError):
            stuck.lookup("map", "base")
    finally:
        stop.set()
        other.join()
    waited = time.monotonic() - t0
    assert 0.3 < waited < 3.0  # SHMTF_CONTENDED_NS (0.5 s), on a loaded host a little more
    assert len(gaps) > 1000 and max(gaps) < 0.1, (
        f"longest stall of the other thread {max(gaps):.3f} s"
    )


def test_can_transform_through_a_frame_left_mid_write_is_false_with_the_reason(stuck):
    assert stuck.can_transform("map", "base", 0) is False
    ok, why = stuck.can_transform("map", "base", 0, return_debug_tuple=True)
    assert ok is False and "odom" in why


def test_a_lookup_with_a_timeout_gives_up_on_a_frame_left_mid_write_within_it(stuck):
    t0 = time.monotonic()
    with pytest.raises(shmtf.TransformException):
        stuck.lookup("map", "base", 0, timeout=0.15)
    assert time.monotonic() - t0 < 0.4  # the timeout, not SHMTF_CONTENDED_NS (0.5 s)
