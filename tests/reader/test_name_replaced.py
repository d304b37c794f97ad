"""A segment name removed and created again under a Buffer: the Buffer follows the new writer.

A writer's restart marks its old segment superseded, which readers notice. When the name is
removed instead (``rm /dev/shm/...``) and a second writer then creates it again, nothing marks
the old file: a Buffer attached before would read the first writer's last data, STALE, for
ever. A Buffer that finds its writer not alive compares the name's file with the one it maps,
and re-attaches when they differ (issue #16). Real writer processes, real shared memory.
"""

from __future__ import annotations

import time

import pytest
from shmtf.reader import WriterStatus
from shmtf.reader.health import STALE_AFTER_S
from shmtf.writer import TransformStore
from support.store import DEFAULT_STORE, S, unique_name

import shmtf

IDENTITY = (0.0, 0.0, 0.0, 1.0)


@pytest.fixture
def stores():
    """Make writers' stores (a dead writer: ``heartbeat_hz=0``); all closed and unlinked after."""
    made: list[TransformStore] = []

    def make(name: str, heartbeat_hz: float = 20.0) -> TransformStore:
        made.append(s := TransformStore.create(name, heartbeat_hz=heartbeat_hz, **DEFAULT_STORE))
        return s

    yield make
    for s in made:
        s.unlink()
        s.close()


def _crash(store: TransformStore) -> None:
    """What a killed writer leaves: its segment as it was, its one-writer lock released (the
    kernel drops a dead process's locks). A live writer keeps the lock, and a second writer on
    its name is refused, even after ``rm`` of the segment's name."""
    store._mapping.lock.release()


def _stale_by_now(since: float) -> None:
    """Sleep until a heartbeat last written at ``since`` (monotonic) is stale, and a bit."""
    time.sleep(max(0.0, since + STALE_AFTER_S * 1.5 - time.monotonic()))


def test_a_buffer_follows_a_new_writer_after_the_name_was_removed_under_a_dead_one(stores):
    name = unique_name()
    first = stores(name, heartbeat_hz=0)  # beats once, at creation: stale a second later
    born = time.monotonic()
    first.set_transform("map", "base", S, (1.0, 0.0, 0.0), IDENTITY)
    with shmtf.Buffer(name=name, timeout=1.0) as buf:
        assert buf.lookup("map", "base", 0).translation[0] == 1.0
        _crash(first)
        first.unlink()  # rm, under the dead writer
        second = stores(name)  # creates the name afresh, beside the old file
        second.set_transform("map", "base", 5 * S, (5.0, 0.0, 0.0), IDENTITY)
        _stale_by_now(born)

        assert buf.writer_status() is WriterStatus.ALIVE  # the second writer's
        t = buf.lookup("map", "base", 0)
        assert (t.translation[0], t.stamp_ns) == (5.0, 5 * S)
        assert buf._att.reader.incarnation == second.header()["incarnation"]


def test_a_waiting_lookup_is_answered_by_the_writer_that_replaced_the_name(stores):
    name = unique_name()
    first = stores(name, heartbeat_hz=0)
    first.set_transform("map", "base", S, (1.0, 0.0, 0.0), IDENTITY)
    with shmtf.Buffer(name=name, timeout=1.0) as buf:
        _crash(first)
        first.unlink()
        second = stores(name)
        second.set_transform("map", "base", 7 * S, (7.0, 0.0, 0.0), IDENTITY)
        t = buf.lookup("map", "base", 7 * S, timeout=3 * STALE_AFTER_S)
        assert t.translation[0] == 7.0


def test_a_removed_name_not_created_again_leaves_the_last_data_readable(stores):
    name = unique_name()
    store = stores(name, heartbeat_hz=0)
    born = time.monotonic()
    store.set_transform("map", "base", S, (2.0, 0.0, 0.0), IDENTITY)
    with shmtf.Buffer(name=name, timeout=1.0) as buf:
        store.unlink()
        _stale_by_now(born)
        assert buf.writer_status() is WriterStatus.STALE
        assert buf.lookup("map", "base", 0).translation[0] == 2.0


def test_a_live_writer_whose_name_was_removed_keeps_its_readers_and_a_second_writer_out(stores):
    name = unique_name()
    first = stores(name)  # alive: its heartbeat stays fresh
    with shmtf.Buffer(name=name, timeout=1.0) as buf:
        first.unlink()
        with pytest.raises(shmtf.WriterRunningError, match="owns segment"):
            stores(name)  # the name's lock is still the first writer's: no two writers
        first.set_transform("map", "base", 3 * S, (3.0, 0.0, 0.0), IDENTITY)
        _stale_by_now(time.monotonic())
        assert buf.writer_status() is WriterStatus.ALIVE
        assert buf.lookup("map", "base", 0).translation[0] == 3.0  # its own writer's


def test_plain_lookups_alone_follow_a_new_writer_after_the_name_was_removed_under_a_dead_one(
    stores,
):
    """No writer_status(), no timeout: the C fast path itself leaves a call to Python once the
    writer's heartbeat is stale (it looks once every 64 calls), and Python finds the name's new
    file."""
    name = unique_name()
    first = stores(name, heartbeat_hz=0)
    born = time.monotonic()
    first.set_transform("map", "base", S, (1.0, 0.0, 0.0), IDENTITY)
    with shmtf.Buffer(name=name, timeout=1.0) as buf:
        assert buf.lookup("map", "base", 0).translation[0] == 1.0
        _crash(first)
        first.unlink()
        second = stores(name)
        second.set_transform("map", "base", 5 * S, (5.0, 0.0, 0.0), IDENTITY)
        _stale_by_now(born)
        seen = [buf.lookup("map", "base", 0).translation[0] for _ in range(65)]
        assert seen[-1] == 5.0, seen
