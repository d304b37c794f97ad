"""shmtf.visibility: the segments a process sees, its container evidence, the writer's pid here.

The namespaces themselves are exercised in tests/writer/test_containers.py; these pin the rules
on directories and files made for the purpose.
"""

from __future__ import annotations

import os
import threading
from pathlib import Path

import pytest
from support.paths import GOLDEN
from support.store import unique_name

from shmtf import visibility
from shmtf.segment import unlink_segment
from shmtf.visibility import (
    FALLBACK_PREFIX,
    container_evidence,
    describe_writer_pid,
    visible_segments,
)


def _within(seconds: float, fn):
    """Run ``fn`` on a thread; fail (not hang) if it has not returned within ``seconds``."""
    out: list = []
    thread = threading.Thread(target=lambda: out.append(fn()), daemon=True)
    thread.start()
    thread.join(seconds)
    assert not thread.is_alive(), f"{fn} blocked"
    return out[0]


def test_only_regular_files_with_the_magic_are_listed_and_a_fifo_does_not_block(tmp_path):
    golden = (GOLDEN / "tree.bin").read_bytes()
    (tmp_path / "robot").write_bytes(golden)
    (tmp_path / "other_robot").write_bytes(golden)
    (tmp_path / "robot.creating-12-ab").write_bytes(golden)  # a writer's half-made incarnation
    (tmp_path / (FALLBACK_PREFIX.lstrip("/") + "12_ab")).write_bytes(golden)  # a Buffer's own
    (tmp_path / "fastrtps_port7411").write_bytes(b"\0" * 64)  # Fast DDS, not ours
    (tmp_path / "short").write_bytes(b"SHM")
    os.mkfifo(tmp_path / "a_fifo")  # opening it for reading without O_NONBLOCK would block
    (tmp_path / "link").symlink_to(tmp_path / "robot")
    (tmp_path / "a_dir").mkdir()
    names = _within(5.0, lambda: visible_segments(str(tmp_path)))
    assert names == ["/other_robot", "/robot"]


def test_a_missing_directory_lists_nothing():
    assert visible_segments("/nonexistent/shm") == []


def _fake_root(tmp_path: Path, pid_ns: int, ipc_ns: int, user_ns: int) -> Path:
    ns = tmp_path / "proc" / "self" / "ns"
    ns.mkdir(parents=True)
    for kind, inode in (("pid", pid_ns), ("ipc", ipc_ns), ("user", user_ns)):
        (ns / kind).symlink_to(f"{kind}:[{inode}]")  # what readlink shows for a namespace
    (tmp_path / "proc" / "self" / "cgroup").write_text("0::/user.slice\n")
    return tmp_path


HOST = (4026531836, 4026531839, 4026531837)  # the kernel's initial pid, IPC, user namespaces


def test_the_hosts_namespaces_and_no_marker_are_no_evidence_of_a_container(tmp_path):
    assert container_evidence(str(_fake_root(tmp_path, *HOST)), {}) == ()


def test_namespaces_markers_environment_and_cgroups_are_evidence(tmp_path):
    root = _fake_root(tmp_path, 4026532177, HOST[1], 4026532180)
    (root / ".dockerenv").touch()
    (root / "proc" / "self" / "cgroup").write_text("0::/kubepods/burstable/pod1/abc\n")
    assert container_evidence(str(root), {"container": "podman"}) == (
        "its own pid namespace",
        "a user namespace",
        "Docker's /.dockerenv",
        "$container=podman",
        "a kubepods cgroup",
    )


def test_the_writers_pid_is_read_from_its_lock_file_while_it_holds_the_lock():
    from shmtf.segment import Capacities, create_segment, writer_pid_here

    name = unique_name()
    assert writer_pid_here(name) == 0  # no lock file: no writer
    mapping, _writer = create_segment(name, Capacities(max_frames=4, ring_capacity=4))
    try:
        assert writer_pid_here(name) == os.getpid()
    finally:
        mapping.close()
        unlink_segment(name)
    assert writer_pid_here(name) == 0


def test_a_writer_in_a_pid_namespace_not_visible_here_is_not_found_in_proc(tmp_path):
    from shmtf.segment import _pid_in_ancestor_namespace

    assert _pid_in_ancestor_namespace(1, "pid:[1]", str(tmp_path)) == 0


@pytest.mark.parametrize(
    ("holder", "alive", "text"),
    [
        (None, True, "pid 77"),  # the lock file unreadable: the header's pid, as before
        (77, True, "pid 77"),  # the same pid namespace
        (
            81234,
            True,
            "pid 81234 (77 in its own pid namespace)",
        ),  # a contained writer, seen from outside
        (0, True, "in another pid namespace (pid 77 there)"),  # a writer outside, seen from inside
        (0, False, "pid 77 (in its own pid namespace; not seen here)"),  # gone
    ],
)
def test_the_writers_pid_is_described_as_it_holds_here(holder, alive, text):
    assert describe_writer_pid(77, holder, alive) == text


def test_the_not_found_message_keeps_saying_the_writer_is_not_running(monkeypatch):
    """Outside a container, with nothing else visible: the message of before."""
    monkeypatch.setattr(visibility, "_recent_segments", list)
    monkeypatch.setattr(visibility, "container_evidence", tuple)
    assert visibility.not_found_message("/x") == (
        "no shmtf segment '/x': the shmtf writer is not running "
        "(start it with `shmtf-writer`, or `systemctl start shmtf-writer`)"
    )
    assert visibility.not_running_note("/x") == (
        "(the shmtf writer is not running: no segment '/x' yet; "
        "start it with `shmtf-writer`, or `systemctl start shmtf-writer`)"
    )


def test_a_snapshot_finds_the_lock_the_writer_holds_on_its_segment():
    """The dump finds a writer of this process through the lock file shmtf.segment writes: it is
    named by this process's pid (were the lock file's identity misread, the dump would place a
    writer of this very namespace in another one)."""
    from shmtf.reader import snapshot

    from shmtf.ingest.store import TransformStore

    store = TransformStore.create(unique_name(), max_frames=4, ring_capacity=4, name_capacity=16)
    try:
        snap = snapshot(store.name)
        assert snap.writer_pid_here == os.getpid() == snap.header["writer_pid"]
        assert snap.writer_pid_text == f"pid {os.getpid()}"
        store.close()
        assert snapshot(store.name).writer_pid_here == 0  # closed: its lock is gone with it
    finally:
        store.close()
        store.unlink()
