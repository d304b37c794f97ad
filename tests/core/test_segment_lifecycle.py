"""The segment's life (docs/format.md §2): one writer, crashes, restarts, names, mappings.

Writers run in their own processes (support/lifecycle.py's WriterProc) so that a SIGKILL is a
real crash: the kernel drops the writer's flock and leaves the segment as it was.
"""

from __future__ import annotations

import contextlib
import json
import os
import sys
import threading
import time
import uuid
from pathlib import Path

import posix_ipc
import pytest
from shmtf.reader import WriterStatus, snapshot
from shmtf.writer import TransformStore
from support.children import run_child
from support.lifecycle import WriterProc, run_create
from support.store import S, unique_name

import shmtf
from shmtf import _core
from shmtf.naming import default_segment_name
from shmtf.segment import open_segment

CAPS = {"max_frames": 8, "ring_capacity": 8, "name_capacity": 16}


def run_json(args: list[str], env: dict[str, str] | None = None) -> dict:
    """Run a Python child to the end and parse the JSON it prints."""
    return json.loads(run_child([sys.executable, *args], env=env, check=True).stdout)


def unlink(name: str) -> None:
    with contextlib.suppress(posix_ipc.ExistentialError):
        posix_ipc.unlink_shared_memory("/" + name.lstrip("/"))


@pytest.fixture
def name():
    seg = unique_name()
    yield seg
    unlink(seg)


def shm_maps(name: str) -> list[str]:
    """This process's mappings of /dev/shm/<name> (including deleted incarnations)."""
    path = f"/dev/shm/{name}"
    with open("/proc/self/maps") as f:
        return [
            line.rstrip("\n")
            for line in f
            if line.rstrip("\n").split(" ", 5)[-1].strip().startswith(path)
        ]


# ------------------------------------------------------------------------------ one writer


def test_second_create_on_a_live_segment_raises_writer_running_naming_its_pid(name):
    first = TransformStore.create(name, **CAPS)
    try:
        incarnation = first.header()["incarnation"]
        with pytest.raises(shmtf.WriterRunningError, match=rf"pid {os.getpid()}\b"):
            TransformStore.create(name, **CAPS)
        # the first writer keeps working, on the same segment
        assert first.set_transform("map", "base", S, (1.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0))
        assert first.header()["incarnation"] == incarnation
        with shmtf.Buffer(name=name, timeout=1.0) as buf:
            assert buf.lookup("map", "base", S).translation[0] == 1.0
    finally:
        first.close()


def test_create_from_another_process_names_the_live_writers_pid(name, writers):
    writers.append(w := WriterProc(name))
    w.write(S, 1.0)
    with pytest.raises(shmtf.WriterRunningError, match=rf"pid {w.pid}\b"):
        TransformStore.create(name, **CAPS)
    other = run_create(name)  # a third process fails the same way
    assert other["ok"] is False and other["error"] == "WriterRunningError"
    assert f"pid {w.pid}" in other["message"] and name in other["message"]
    w.write(2 * S, 2.0)  # and the writer is undisturbed
    with shmtf.Buffer(name=name, timeout=1.0) as buf:
        assert buf.lookup("map", "base", 2 * S).translation[0] == 2.0
        assert buf._att.reader.incarnation == w.incarnation


def test_another_process_cannot_create_while_this_process_writes(name):
    store = TransformStore.create(name, **CAPS)
    try:
        out = run_create(name)
        assert out["ok"] is False and out["error"] == "WriterRunningError"
        assert f"pid {os.getpid()}" in out["message"]
        assert store.set_transform("map", "base", S, (1.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0))
    finally:
        store.close()


# ------------------------------------------------------------------------------ crash and restart


def test_after_the_writer_is_killed_a_new_writer_takes_over_and_buffers_follow(name, writers):
    writers.append(first := WriterProc(name))
    first.write(S, 1.0)
    buf = shmtf.Buffer(name=name, timeout=1.0)
    other = shmtf.Buffer(name=name, timeout=1.0)
    try:
        assert buf.lookup("map", "base", S).translation[0] == 1.0
        old = open_segment(name)  # a raw view of the first incarnation, to watch its state
        old_reader = _core.Reader(old.map)

        first.kill()
        # a crashed writer leaves its last data readable, and its lock is gone
        assert buf.lookup("map", "base", S).translation[0] == 1.0
        assert old_reader.state() == _core.STATE_OPEN

        writers.append(second := WriterProc(name))
        assert second.incarnation != first.incarnation
        assert old_reader.state() == _core.STATE_SUPERSEDED
        second.write(5 * S, 5.0)

        # both Buffers re-attach by themselves, on their next lookup
        t = buf.lookup("map", "base", 0)
        assert (t.translation[0], t.stamp_ns) == (5.0, 5 * S)
        assert other.lookup("map", "base", 5 * S).translation[0] == 5.0
        with pytest.raises(shmtf.ExtrapolationException):
            buf.lookup("map", "base", S)  # the first incarnation's data is gone with it
        assert buf._att.reader.incarnation == second.incarnation
        head = snapshot(name).header
        assert (head["incarnation"], head["writer_pid"]) == (second.incarnation, second.pid)
        old_reader.release()
        old.close()
        # the first incarnation is unmapped: one mapping left, of the live object
        maps = shm_maps(name)
        assert len(maps) == 1 and "(deleted)" not in maps[0], maps
    finally:
        buf.close()
        other.close()


def test_a_writer_that_closes_cleanly_leaves_its_last_data_readable(name, writers):
    writers.append(w := WriterProc(name))
    w.write(S, 1.0)
    w.close()
    assert snapshot(name).status is WriterStatus.CLOSED
    with shmtf.Buffer(name=name, timeout=0.5) as buf:
        assert buf.lookup("map", "base", S).translation[0] == 1.0
    out = run_create(name)  # and it does not block a successor
    assert out["ok"] is True


def test_killed_writer_is_reported_stale_once_its_heartbeat_stops(name, writers):
    writers.append(w := WriterProc(name))
    assert snapshot(name).status is WriterStatus.ALIVE
    w.kill()
    time.sleep(1.3)
    assert snapshot(name).status is WriterStatus.STALE


# ------------------------------------------------------------------------------ mappings


def test_buffers_map_the_segment_read_only_and_share_one_mapping(name, writers):
    writers.append(w := WriterProc(name))
    w.write(S, 1.0)
    assert shm_maps(name) == []
    buffers = [shmtf.Buffer(name=name, timeout=1.0) for _ in range(3)]
    try:
        assert buffers[0]._att is buffers[1]._att is buffers[2]._att
        maps = shm_maps(name)
        assert len(maps) == 1, maps
        assert maps[0].split()[1] == "r--s", maps[0]
        with pytest.raises(TypeError):
            buffers[0]._att._mapping.map[0:1] = b"X"
        assert all(b.lookup("map", "base", S).translation[0] == 1.0 for b in buffers)
        buffers[0].close()
        buffers[1].close()
        assert len(shm_maps(name)) == 1  # still used by the third
    finally:
        for b in buffers:
            b.close()
    assert shm_maps(name) == []  # the last Buffer unmaps it


def test_buffers_in_threads_share_the_mapping_and_answer(name, writers):
    writers.append(w := WriterProc(name))
    w.write(S, 1.0)
    results: list[float] = []

    def use() -> None:
        with shmtf.Buffer(name=name, timeout=1.0) as buf:
            results.append(float(buf.lookup("map", "base", S).translation[0]))
            time.sleep(0.1)

    threads = [threading.Thread(target=use) for _ in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert results == [1.0] * 4
    assert shm_maps(name) == []


# ------------------------------------------------------------------------------ names


def test_require_writer_raises_not_found_saying_how_to_start_the_writer(name):
    t0 = time.monotonic()
    with pytest.raises(shmtf.SegmentNotFoundError) as info:
        shmtf.Buffer(name=name, timeout=0.2, require_writer=True)
    waited = time.monotonic() - t0
    assert 0.2 <= waited < 2.0
    message = str(info.value)
    assert name in message
    assert "writer is not running" in message
    assert "shmtf-writer" in message  # how to start it
    with pytest.raises(shmtf.SegmentNotFoundError):
        snapshot(name)


@pytest.mark.parametrize(
    ("env", "expected"),
    [
        ({}, "/shmtf_domain_0"),
        ({"ROS_DOMAIN_ID": "42"}, "/shmtf_domain_42"),
        ({"ROS_DOMAIN_ID": ""}, "/shmtf_domain_0"),
        ({"SHMTF_SEGMENT": "robot_a"}, "/robot_a"),
        ({"SHMTF_SEGMENT": "/robot_b", "ROS_DOMAIN_ID": "7"}, "/robot_b"),
    ],
)
def test_default_segment_name_follows_ros_domain_id_and_shmtf_segment(monkeypatch, env, expected):
    monkeypatch.delenv("ROS_DOMAIN_ID", raising=False)
    monkeypatch.delenv("SHMTF_SEGMENT", raising=False)
    for key, value in env.items():
        monkeypatch.setenv(key, value)
    assert default_segment_name() == expected


def test_invalid_ros_domain_id_is_refused(monkeypatch):
    monkeypatch.delenv("SHMTF_SEGMENT", raising=False)
    monkeypatch.setenv("ROS_DOMAIN_ID", "abc")
    with pytest.raises(ValueError, match="ROS_DOMAIN_ID"):
        default_segment_name()


def _env(**extra: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k not in ("ROS_DOMAIN_ID", "SHMTF_SEGMENT")}
    env.update(extra)
    return env


READ_DEFAULT = """
import json, shmtf
try:
    with shmtf.Buffer(timeout=0.3, require_writer=True) as buf:
        print(json.dumps({"x": float(buf.lookup("map", "base", 10**9).translation[0])}))
except shmtf.SegmentNotFoundError as exc:
    print(json.dumps({"error": str(exc)}))
"""


def read_default(env: dict[str, str]) -> dict:
    return run_json(["-c", READ_DEFAULT], env)


def test_writer_and_readers_without_a_name_meet_on_their_ros_domain(writers):
    domain = str(900_000 + uuid.uuid4().int % 90_000)  # far from any real domain
    seg = f"shmtf_domain_{domain}"
    assert not Path("/dev/shm", seg).exists()
    try:
        writers.append(w := WriterProc(None, env=_env(ROS_DOMAIN_ID=domain)))
        assert w.name == "/" + seg and Path("/dev/shm", seg).exists()
        w.write(S, 3.0)
        assert read_default(_env(ROS_DOMAIN_ID=domain)) == {"x": 3.0}
        other = read_default(_env(ROS_DOMAIN_ID=str(int(domain) + 1)))
        assert f"shmtf_domain_{int(domain) + 1}" in other["error"]
    finally:
        for w in writers:
            w.close()
        unlink(seg)


def test_shmtf_segment_overrides_the_domain_for_writer_and_readers(writers, name):
    writers.append(w := WriterProc(None, env=_env(SHMTF_SEGMENT=name, ROS_DOMAIN_ID="3")))
    assert w.name == "/" + name
    w.write(S, 4.0)
    assert read_default(_env(SHMTF_SEGMENT=name, ROS_DOMAIN_ID="3")) == {"x": 4.0}
    assert read_default(_env(SHMTF_SEGMENT=name)) == {"x": 4.0}


# ------------------------------------------------------------------------------ a writer starting


def _start_writer_later(name: str, delay: float, box: list) -> threading.Thread:
    def start() -> None:
        time.sleep(delay)
        box.append(WriterProc(name))
        box[-1].write(S, 7.0)

    thread = threading.Thread(target=start)
    thread.start()
    return thread


@pytest.mark.parametrize("state", ["empty object", "zeroed object"])
def test_buffer_waits_for_a_writer_that_is_still_creating_the_segment(name, writers, state):
    """docs/format.md §2: a reader that finds the object before it is formatted retries.

    Between ``shm_open(O_CREAT)`` and ``ftruncate`` the object is empty; between ``ftruncate`` and
    the magic it is zeros. Either way ``Buffer(timeout=...)`` must wait for the writer.
    """
    shm = posix_ipc.SharedMemory(
        "/" + name, posix_ipc.O_CREX, size=0 if state == "empty object" else 8192
    )
    shm.close_fd()
    thread = _start_writer_later(name, 0.4, writers)
    try:
        with shmtf.Buffer(name=name, timeout=10.0) as buf:
            deadline = time.monotonic() + 10
            while True:  # the writer may not have written its first transform yet
                try:
                    assert buf.lookup("map", "base", S).translation[0] == 7.0
                    break
                except shmtf.LookupException:
                    assert time.monotonic() < deadline
                    time.sleep(0.01)
    finally:
        thread.join()


# ------------------------------------------------------------------------------ a released reader


@pytest.mark.parametrize(
    "method", ["frames", "frame_names", "header", "all_frames_as_string", "samples", "lookup"]
)
def test_a_released_core_reader_raises_value_error(name, method):
    store = TransformStore.create(name, **CAPS)
    try:
        store.set_transform("map", "base", S, (1.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0))
        mapping = open_segment(name)
        reader = _core.Reader(mapping.map)
        reader.release()
        args = {"samples": ("base",), "lookup": ("map", "base", S)}.get(method, ())
        with pytest.raises(ValueError, match="released"):
            getattr(reader, method)(*args)
        mapping.close()
    finally:
        store.close()
