"""Start-up order does not matter: a Buffer made before the writer answers once it is up.

The writer is a real process (support/lifecycle.py's WriterProc: it stores map -> base at the
stamps and x it is told); the Buffer is in this process, mapping the segment read-only.
"""

from __future__ import annotations

import contextlib
import threading
import time

import numpy as np
import posix_ipc
import pytest
from geometry_msgs.msg import TransformStamped
from support.lifecycle import WriterProc
from support.store import S, unique_name

import shmtf


@pytest.fixture
def name():
    seg = unique_name()
    yield seg
    with contextlib.suppress(posix_ipc.ExistentialError):
        posix_ipc.unlink_shared_memory("/" + seg)


def camera_on_base() -> TransformStamped:
    m = TransformStamped()
    m.header.frame_id, m.child_frame_id = "base", "camera"
    m.transform.translation.z = 0.5
    m.transform.rotation.w = 1.0
    return m


def test_buffer_without_a_writer_neither_raises_nor_waits(name):
    t0 = time.monotonic()
    buf = shmtf.Buffer(name=name)
    try:
        assert time.monotonic() - t0 < 0.5 and not buf.attached
        with pytest.raises(shmtf.LookupException) as info:
            buf.lookup("map", "base", S)
        text = str(info.value)
        assert text.startswith(
            '"map" passed to lookupTransform argument target_frame does not exist. '
        )
        assert "shmtf writer is not running" in text and "shmtf-writer" in text and name in text
        assert buf.can_transform("map", "base", S) is False
    finally:
        buf.close()


def test_a_buffer_made_before_the_writer_starts_answers_once_it_is_up(name, writers):
    buf = shmtf.Buffer(name=name)
    try:
        with pytest.raises(shmtf.LookupException):
            buf.lookup("map", "base", S)
        writers.append(w := WriterProc(name))
        w.write(S, 3.0)
        assert buf.lookup("map", "base", S).translation[0] == 3.0  # attached by itself
        assert buf.attached
        assert buf.lookup_transform("map", "base", S).transform.translation.x == 3.0
        w.write(2 * S, 4.0)
        t, _q = buf.lookup_many("map", "base", np.array([S, 2 * S] * 8))
        assert t[:2, 0].tolist() == [3.0, 4.0]
    finally:
        buf.close()


def test_a_lookup_timeout_covers_a_writer_that_starts_late(name, writers):
    buf = shmtf.Buffer(name=name)

    def start() -> None:
        time.sleep(0.3)
        writers.append(w := WriterProc(name))
        w.write(S, 7.0)

    thread = threading.Thread(target=start)
    try:
        thread.start()
        assert buf.lookup("map", "base", S, timeout=30.0).translation[0] == 7.0
    finally:
        thread.join()
        buf.close()


def test_local_transforms_set_before_the_writer_mix_with_its_frames_once_it_is_up(name, writers):
    buf = shmtf.Buffer(name=name)
    try:
        buf.set_transform_static(camera_on_base(), "node")
        assert buf.lookup("base", "camera", 0).translation[2] == 0.5  # answered alone
        with pytest.raises(shmtf.LookupException, match="shmtf writer is not running"):
            buf.lookup("map", "camera", S)
        writers.append(w := WriterProc(name))
        w.write(S, 2.0)
        assert buf.lookup("map", "camera", S).translation.tolist() == [2.0, 0.0, 0.5]
    finally:
        buf.close()


@pytest.mark.parametrize("end", ["close", "crash"])
def test_a_writer_restart_keeps_the_local_transforms(name, writers, end):
    writers.append(first := WriterProc(name))
    first.write(S, 1.0)
    buf = shmtf.Buffer(name=name, timeout=5.0, require_writer=True)
    plain = shmtf.Buffer(name=name, timeout=5.0, require_writer=True)  # shares the mapping
    try:
        buf.set_transform_static(camera_on_base(), "node")
        assert buf.lookup("map", "camera", S).translation.tolist() == [1.0, 0.0, 0.5]
        assert buf.writer_status() == shmtf.reader.WriterStatus.ALIVE  # the writer's, not ours
        first.close() if end == "close" else first.kill()
        writers.append(second := WriterProc(name))
        assert second.incarnation != first.incarnation
        second.write(S, 5.0)
        assert plain.lookup("map", "base", S).translation[0] == 5.0  # re-attaches the shared reader
        assert buf.lookup("map", "camera", S).translation.tolist() == [5.0, 0.0, 0.5]
        assert buf.lookup_transform("map", "camera", S).transform.translation.x == 5.0
        assert buf.lookup("base", "camera", 0).translation[2] == 0.5
    finally:
        buf.close()
        plain.close()


def test_a_future_awaited_before_the_writer_starts_resolves_once_it_is_up(name, writers):
    buf = shmtf.Buffer(name=name)
    try:
        assert buf.writer_status() is shmtf.reader.WriterStatus.NO_SEGMENT  # a status, no raise
        future = buf.wait_for_transform_async("map", "base", S)
        assert not future.done()
        writers.append(w := WriterProc(name))
        w.write(S, 6.0)
        deadline = time.monotonic() + 10
        while not future.done() and time.monotonic() < deadline:
            time.sleep(0.005)
        assert future.result().transform.translation.x == 6.0
        assert buf.writer_status() == shmtf.reader.WriterStatus.ALIVE
    finally:
        buf.close()
