"""Readers that wait sleep on the segment's notify word and wake when the writer stores.

The writer bumps ``H_NOTIFY`` and FUTEX_WAKEs after every store that changed the segment; a
reader's ``wait_notify`` is a FUTEX_WAIT through its read-only mapping, in another process.
Speed is measured in bench/notify.py; here: that the wake happens, across processes and through
PROT_READ, that waits with a timeout return the data stored meanwhile, and that a waiting
reader burns next to no CPU.
"""

from __future__ import annotations

import os
import select
import time

import pytest
from shmtf.writer import TransformStore
from support import cdr
from support.store import S, unique_name

import shmtf
from shmtf.segment import open_segment

CAPS = {"max_frames": 8, "ring_capacity": 16, "name_capacity": 16, "heartbeat_hz": 0}
IDENTITY = (0.0, 0.0, 0.0, 1.0)
LONG_S = 30.0  # timeouts long enough that only a wake (not the timeout) can end a wait


def _wakes() -> int:
    """How often this process's threads have blocked so far (each wake from a wait is one).

    A count, not a time: polling every millisecond blocks ~1000 times a second, a futex wait
    capped at 50 ms ~20 times, whatever the machine's speed.
    """
    total = 0
    for tid in os.listdir("/proc/self/task"):
        try:
            with open(f"/proc/self/task/{tid}/status") as f:
                total += sum(
                    int(line.split()[1])
                    for line in f
                    if line.startswith("voluntary_ctxt_switches:")
                )
        except OSError:  # a thread that ended meanwhile
            pass
    return total


@pytest.fixture
def store():
    st = TransformStore.create(unique_name(), **CAPS)
    try:
        yield st
    finally:
        st.close()
        st.unlink()


def _child_wait(name: str, report: int, go: int) -> None:
    """A forked reader: map read-only, tell the parent the word, wait on it, report the result."""
    code = 0
    try:
        mapping = open_segment(name)
        assert not mapping.writable
        reader = shmtf._core.Reader(mapping.map)
        last = reader.notify_word()
        os.write(report, f"{last}\n".encode())
        os.read(go, 1)
        t0 = time.monotonic()
        word = reader.wait_notify(last, int(LONG_S * 1e9))
        os.write(report, f"{word} {time.monotonic() - t0:.3f}\n".encode())
    except BaseException as exc:  # reported, so the parent's assertion says what went wrong
        os.write(report, f"error {type(exc).__name__}: {exc}\n".encode())
        code = 1
    os._exit(code)


def _line(fd: int) -> str:
    data = b""
    while not data.endswith(b"\n"):
        ready, _, _ = select.select([fd], [], [], LONG_S)
        assert ready, "the reader process did not report"
        data += os.read(fd, 256)
    return data.decode().strip()


def test_a_store_wakes_a_reader_sleeping_on_the_notify_word_in_another_process(store):
    rep_r, rep_w = os.pipe()
    go_r, go_w = os.pipe()
    pid = os.fork()
    if pid == 0:
        _child_wait(store.name, rep_w, go_r)
    try:
        last = int(_line(rep_r))
        os.write(go_w, b"g")
        time.sleep(0.2)  # the reader is asleep in FUTEX_WAIT by now (and would stay 30 s)
        assert store.set_transform("map", "base", S, (1.0, 0.0, 0.0), IDENTITY)
        word, waited = _line(rep_r).split()
        assert int(word) != last
        assert float(waited) < LONG_S / 2, "woken by the timeout, not by the store"
    finally:
        os.waitpid(pid, 0)
        for fd in (rep_r, rep_w, go_r, go_w):
            os.close(fd)


def test_every_kind_of_change_moves_the_notify_word(store):
    with shmtf.Buffer(name=store.name, timeout=1.0) as buf:
        reader = buf._reader
        words = [reader.notify_word()]
        store.set_transform("map", "base", S, (1.0, 0.0, 0.0), IDENTITY)
        words.append(reader.notify_word())
        store.ingest_cdr(
            cdr.tfmessage([cdr.transform("map", "odom", 2 * S, (1.0, 0.0, 0.0))]), static=False
        )
        words.append(reader.notify_word())
        store.clear()
        words.append(reader.notify_word())
        # a refused transform changes no data: the word stays
        store.set_transform("map", "map", 3 * S, (1.0, 0.0, 0.0), IDENTITY)
        words.append(reader.notify_word())
    assert words[0] < words[1] < words[2] < words[3] == words[4]


def test_a_lookup_with_a_timeout_returns_what_another_process_stores_while_it_waits(store):
    with shmtf.Buffer(name=store.name, timeout=1.0) as buf:
        pid = os.fork()
        if pid == 0:  # the writer's side, after the reader started waiting
            time.sleep(0.3)
            store.set_transform("map", "late", S, (4.0, 0.0, 0.0), IDENTITY)
            os._exit(0)
        try:
            t = buf.lookup("map", "late", S, timeout=LONG_S)
            assert t.translation[0] == 4.0
            assert buf.can_transform("map", "late", S, timeout=LONG_S)
        finally:
            os.waitpid(pid, 0)


def test_a_reader_waiting_for_a_transform_that_never_comes_uses_next_to_no_cpu(store):
    store.set_transform("map", "base", S, (1.0, 0.0, 0.0), IDENTITY)
    with shmtf.Buffer(name=store.name, timeout=1.0) as buf:
        cpu0, wakes0 = time.thread_time(), _wakes()
        with pytest.raises(shmtf.LookupException):
            buf.lookup("map", "missing", 0, timeout=1.0)
        assert not buf.can_transform("map", "missing", 0, timeout=1.0)
        used, wakes = time.thread_time() - cpu0, _wakes() - wakes0
    # polling every millisecond woke ~2000 times here and cost tens of ms of CPU; a futex wait
    # wakes once per 50 ms (its cap), ~40 times
    assert wakes < 200, f"{wakes} wake-ups over 2 s of waiting"
    assert used < 0.05, f"{used * 1e3:.1f} ms of CPU over 2 s of waiting"


def test_a_future_waiting_for_a_transform_that_never_comes_uses_next_to_no_cpu(store):
    """The Buffer's waiter thread sleeps on the notify word too, not on a millisecond timer."""
    pytest.importorskip("rclpy")
    store.set_transform("map", "base", S, (1.0, 0.0, 0.0), IDENTITY)
    with shmtf.Buffer(name=store.name, timeout=1.0) as buf:
        future = buf.wait_for_transform_async("map", "missing", S)
        time.sleep(0.1)  # the waiter thread is up and has checked once
        cpu0, wakes0 = time.process_time(), _wakes()  # every thread: the waiter's too
        time.sleep(1.0)
        used, wakes = time.process_time() - cpu0, _wakes() - wakes0
        assert not future.done()
        store.set_transform("map", "missing", S, (2.0, 0.0, 0.0), IDENTITY)
        deadline = time.monotonic() + LONG_S
        while not future.done() and time.monotonic() < deadline:
            time.sleep(0.005)
        assert future.done() and future.result().transform.translation.x == 2.0
    # a check every millisecond woke ~1000 times and cost tens of ms; one per wake-up (at most
    # every 50 ms) ~20 times
    assert wakes < 100, f"{wakes} wake-ups over 1 s with a future pending"
    assert used < 0.05, f"{used * 1e3:.1f} ms of CPU over 1 s with a future pending"
