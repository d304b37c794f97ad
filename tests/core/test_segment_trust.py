"""A segment no one else can forge, block or lock up (docs/format.md, "Trust model").

Another local account is made with ``setpriv --reuid`` (no passwd entry needed) and runs only
coreutils and util-linux (``cp``, ``mkfifo``, ``ln``, ``flock``, ``sleep``): what an
unprivileged user of the host can do to /dev/shm, which is world-writable. Readers must refuse
what that account made, naming its owner, mode or type, without ever blocking; the writer must
never adopt, replace or block on a file of another account, and its one-writer lock must be out
of a read-only user's reach.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import signal
import struct
import subprocess
import sys
import textwrap
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from shmtf.reader.health import snapshot
from shmtf.writer import TransformStore
from support.store import unique_name

import shmtf
from shmtf import _core, segment
from shmtf.errors import (
    SegmentAccessError,
    SegmentUntrustedError,
    TransformException,
    WriterRunningError,
)

OTHER = 4242  # an account with no passwd entry: setpriv needs none
S = 1_000_000_000
CAPS = {"max_frames": 8, "ring_capacity": 4, "name_capacity": 32, "heartbeat_hz": 0}
SHM = "/dev/shm"
_HEARTBEAT_OFFSET = 80  # docs/format.md, header: heartbeat_ns
_STATE_OFFSET = 68

pytestmark = pytest.mark.skipif(
    os.geteuid() != 0 or shutil.which("setpriv") is None,
    reason="making another account's files needs root and setpriv",
)


def as_other(*cmd: str, check: bool = True) -> subprocess.CompletedProcess[str]:
    """Run a coreutils/util-linux command as uid/gid 4242, with no supplementary groups."""
    return subprocess.run(
        ["setpriv", f"--reuid={OTHER}", f"--regid={OTHER}", "--clear-groups", *cmd],
        capture_output=True,
        text=True,
        timeout=30,
        check=check,
    )


def run_python(code: str, timeout: float = 20.0) -> subprocess.CompletedProcess[str]:
    """Run ``code`` in a fresh interpreter (a hang shows as a timeout, not a stuck test run)."""
    return subprocess.run(
        [sys.executable, "-c", textwrap.dedent(code)],
        capture_output=True,
        text=True,
        timeout=timeout,
        check=False,
    )


def _remove(path: str) -> None:
    with contextlib.suppress(FileNotFoundError, IsADirectoryError):
        os.unlink(path)
    with contextlib.suppress(FileNotFoundError, NotADirectoryError, OSError):
        os.rmdir(path)


@pytest.fixture
def name() -> Iterator[str]:
    """A unique segment name; everything at or beside it in /dev/shm is removed afterwards."""
    n = unique_name()
    yield n
    for entry in os.listdir(SHM):
        if entry.startswith(n) or entry == f".{n}.lock":
            _remove(os.path.join(SHM, entry))


def valid_segment_bytes(x: float) -> bytes:
    """A complete segment whose writer stored map -> base_link at x, made alive for ever."""
    tmp = unique_name()
    store = TransformStore.create(tmp, **CAPS)
    try:
        store.set_transform("map", "base_link", S, (x, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0))
        with open(os.path.join(SHM, tmp), "rb") as f:
            data = bytearray(f.read())
    finally:
        store.close()
        store.unlink()
    struct.pack_into("<Q", data, _HEARTBEAT_OFFSET, 2**63)  # a heartbeat that never ages
    struct.pack_into("<I", data, _STATE_OFFSET, _core.STATE_OPEN)
    return bytes(data)


def forge(name: str, x: float = 666.0) -> str:
    """Another account's copy of a valid segment at ``name``; returns its path."""
    src = os.path.join(SHM, name + ".source")  # (pytest's tmp_path is not theirs to read)
    with open(src, "wb") as f:
        f.write(valid_segment_bytes(x))
    os.chmod(src, 0o644)
    path = os.path.join(SHM, name)
    try:
        as_other("cp", src, path)
    finally:
        os.unlink(src)
    assert os.stat(path).st_uid == OTHER
    return path


# ------------------------------------------------------------------------------ readers


def test_another_accounts_copy_of_a_valid_segment_is_refused_naming_its_owner(name, tmp_path):
    forge(name)
    with pytest.raises(SegmentUntrustedError, match=rf"owned by uid {OTHER}\b") as err:
        shmtf.Buffer(name=name, timeout=0.0)
    assert isinstance(err.value, TransformException)
    assert "SHMTF_WRITER_USER" in str(err.value)  # and says how to trust another account
    with pytest.raises(SegmentUntrustedError, match=rf"uid {OTHER}\b"):
        snapshot(name)  # shmtf-dump and writer_status read through the same check


def test_a_root_owned_segment_made_world_writable_is_refused_naming_its_mode(name):
    path = os.path.join(SHM, name)
    with open(path, "wb") as f:
        f.write(valid_segment_bytes(666.0))
    os.chmod(path, 0o666)
    with pytest.raises(SegmentUntrustedError, match=r"mode 0666 lets others write it"):
        shmtf.Buffer(name=name, timeout=0.0)
    os.chmod(path, 0o664)
    with pytest.raises(SegmentUntrustedError, match=r"mode 0664 lets its group write it"):
        shmtf.Buffer(name=name, timeout=0.0)
    os.chmod(path, 0o644)  # the writer's own mode: read, and answered
    with shmtf.Buffer(name=name, timeout=0.0) as buf:
        assert buf.lookup("map", "base_link", S).translation[0] == 666.0


def test_shmtf_writer_user_names_the_account_readers_trust_by_uid_or_name(
    name, tmp_path, monkeypatch
):
    forge(name, x=7.0)
    monkeypatch.setenv("SHMTF_WRITER_USER", str(OTHER))
    with shmtf.Buffer(name=name, timeout=0.0) as buf:
        assert buf.lookup("map", "base_link", S).translation[0] == 7.0
    monkeypatch.setenv("SHMTF_WRITER_USER", "no_such_user_here")
    with pytest.raises(SegmentUntrustedError, match=r"neither a uid nor a user"):
        shmtf.Buffer(name=name, timeout=0.0)


def test_a_fifo_at_the_name_is_refused_at_once_instead_of_blocking_the_buffer(name):
    as_other("mkfifo", "-m", "0644", os.path.join(SHM, name))
    t0 = time.monotonic()
    out = run_python(
        f"""
        import shmtf
        try:
            shmtf.Buffer(name={name!r}, timeout=2)
        except shmtf.TransformException as exc:
            print(type(exc).__name__, exc)
        """
    )
    assert out.returncode == 0, out.stderr
    assert out.stdout.startswith("SegmentUntrustedError"), out.stdout
    assert "a FIFO, not a regular file" in out.stdout
    assert time.monotonic() - t0 < 15


@pytest.mark.parametrize("kind", ["directory", "symbolic link"])
def test_a_directory_or_symlink_at_the_name_is_a_segment_error_not_a_raw_os_error(
    name, tmp_path, kind
):
    path = os.path.join(SHM, name)
    if kind == "directory":
        as_other("mkdir", path)
    else:
        target = tmp_path / "target"
        target.write_bytes(valid_segment_bytes(666.0))
        target.chmod(0o644)
        as_other("ln", "-s", str(target), path)
    with pytest.raises(TransformException, match=rf"it is a {kind}") as err:
        shmtf.Buffer(name=name, timeout=0.0)
    assert isinstance(err.value, SegmentUntrustedError)


def test_re_attaching_after_a_replacement_runs_the_same_check(name, tmp_path):
    store = TransformStore.create(name, **CAPS)
    try:
        store.set_transform("map", "base_link", S, (1.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0))
        with shmtf.Buffer(name=name, timeout=1.0) as buf:
            assert buf.lookup("map", "base_link", S).translation[0] == 1.0
            forged = forge(name + ".forged")
            os.rename(forged, os.path.join(SHM, name))  # the name now points at the forgery
            store.core_writer.set_state(_core.STATE_SUPERSEDED)  # and readers re-open it
            with pytest.raises(TransformException, match=rf"owned by uid {OTHER}\b"):
                buf.lookup("map", "base_link", S)
    finally:
        store.close()


# ------------------------------------------------------------------------------ the writer


def test_the_writer_leaves_another_accounts_segment_alone_and_says_whose_it_is(name, tmp_path):
    path = forge(name)
    before = os.stat(path)
    with pytest.raises(SegmentUntrustedError, match=rf"owned by uid {OTHER}\b.*not replacing"):
        TransformStore.create(name, **CAPS)
    after = os.stat(path)
    assert (after.st_ino, after.st_uid, after.st_size) == (
        before.st_ino,
        before.st_uid,
        before.st_size,
    )
    assert [e for e in os.listdir(SHM) if e.startswith(name + ".creating-")] == []


def test_the_writer_refuses_a_lock_file_of_another_account_naming_its_owner(name):
    as_other("cp", "/dev/null", os.path.join(SHM, f".{name}.lock"))
    with pytest.raises(SegmentUntrustedError, match=rf"uid {OTHER}\b.*writer lock"):
        TransformStore.create(name, **CAPS)
    assert not os.path.exists(os.path.join(SHM, name))


def test_a_fifo_planted_as_a_temporary_file_neither_blocks_the_writer_nor_is_removed(name):
    fifo = os.path.join(SHM, f"{name}.creating-1-deadbeef")
    as_other("mkfifo", "-m", "0644", fifo)
    out = run_python(
        f"""
        from shmtf.writer import TransformStore
        store = TransformStore.create({name!r}, max_frames=8, ring_capacity=4, name_capacity=32,
                                      heartbeat_hz=0)
        store.close()
        print("created")
        """
    )
    assert out.returncode == 0 and "created" in out.stdout, out.stderr
    assert "leaving a half-made segment alone" in out.stderr and f"uid {OTHER}" in out.stderr
    assert os.path.exists(fifo)


def _writer_that_dies(name: str) -> None:
    """A writer in a forked child that dies holding its segment (as a crash would)."""
    pid = os.fork()
    if pid == 0:
        code = 0
        try:
            TransformStore.create(name, **CAPS)
        except BaseException:
            code = 1
        os._exit(code)
    assert os.waitpid(pid, 0)[1] == 0


def test_a_read_only_user_cannot_hold_the_one_writer_lock(name):
    _writer_that_dies(name)  # its segment stays, mode 0644, and its lock file
    path = os.path.join(SHM, name)
    holders = [
        subprocess.Popen(
            ["setpriv", f"--reuid={OTHER}", f"--regid={OTHER}", "--clear-groups", "flock", *how]
        )
        for how in (["-x", path, "sleep", "30"], ["-s", path, "sleep", "30"])
    ]
    try:
        time.sleep(0.5)
        assert all(h.poll() is None for h in holders)  # they hold the segment's flock
        lock = as_other("flock", "-n", os.path.join(SHM, f".{name}.lock"), "true", check=False)
        assert lock.returncode != 0  # the lock file is out of their reach
        second = TransformStore.create(name, **CAPS)  # and the next writer starts
        second.close()
    finally:
        for h in holders:
            h.kill()
            h.wait()


def test_a_forked_child_of_the_writer_does_not_keep_its_successor_out(name):
    r, w = os.pipe()
    pid = os.fork()
    if pid == 0:  # the writer: forks a long-lived child, then dies
        code = 0
        try:
            TransformStore.create(name, **CAPS)
            if os.fork() == 0:  # the long-lived child: says it runs (past fork), then lives on
                os.write(w, f"{os.getpid()}\n".encode())
                time.sleep(30)
                os._exit(0)
        except BaseException:
            code = 1
        os._exit(code)
    os.close(w)
    grandchild = int(os.read(r, 64) or b"0")
    os.close(r)
    os.waitpid(pid, 0)
    try:
        assert grandchild > 0
        successor = TransformStore.create(name, **CAPS)
        successor.close()
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.kill(grandchild, signal.SIGKILL)


def test_a_second_writer_names_the_first_and_no_lock_file_outlives_a_clean_close(name):
    first = TransformStore.create(name, **CAPS)
    try:
        with pytest.raises(WriterRunningError, match=rf"pid {os.getpid()}, uid 0 \(root\)"):
            TransformStore.create(name, **CAPS)
    finally:
        first.close()
    assert not os.path.exists(os.path.join(SHM, f".{name}.lock"))  # a clean close removes it
    _writer_that_dies(name)
    lock = os.stat(os.path.join(SHM, f".{name}.lock"))  # a dead writer's stays, the writer's
    assert (lock.st_uid, lock.st_mode & 0o777) == (0, 0o600)
    assert segment.unlink_segment(name)  # tools and tests remove it with the segment
    assert not os.path.exists(os.path.join(SHM, f".{name}.lock"))


def test_the_writer_says_so_when_its_name_is_taken_from_it(name, caplog):
    store = TransformStore.create(name, **CAPS)
    try:
        os.unlink(os.path.join(SHM, name))
        with caplog.at_level("ERROR", logger="shmtf.writer"):
            store._name_checked = 0.0
            store.heartbeat()
        assert f"segment name {'/' + name!r} was removed" in caplog.text
        caplog.clear()
        with open(os.path.join(SHM, name), "wb") as f:  # another file takes the name
            f.write(b"x")
        with caplog.at_level("ERROR", logger="shmtf.writer"):
            store._name_checked = 0.0
            store.heartbeat()
        assert "now points at another file" in caplog.text
    finally:
        store.close()


# ------------------------------------------------------------------------------ space


def test_a_dev_shm_too_small_fails_at_creation_naming_the_size_needed_and_the_room_left():
    if shutil.which("unshare") is None:
        pytest.skip("needs unshare")
    code = textwrap.dedent(
        """
        from shmtf.writer import TransformStore
        try:
            TransformStore.create("shmtf_small_shm", heartbeat_hz=0)  # 37.9 MB by default
        except Exception as exc:
            print(type(exc).__name__, exc)
        else:
            print("created")
        """
    )
    out = subprocess.run(
        [
            "unshare",
            "--mount",
            "--propagation",
            "private",
            "sh",
            "-c",
            f'mount -t tmpfs -o size=4m tmpfs /dev/shm && exec "{sys.executable}" -c "$0"',
            code,
        ],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert out.returncode == 0, out.stderr
    assert out.stdout.startswith("SegmentAccessError"), out.stdout + out.stderr
    assert "needs 37" in out.stdout and "MB is left" in out.stdout


def test_an_address_space_limit_is_a_segment_error_naming_the_size(name):
    store = TransformStore.create(name, heartbeat_hz=0)  # 37.9 MB of address space
    try:
        out = run_python(
            f"""
            import resource, shmtf
            from shmtf.writer import TransformStore
            with open("/proc/self/status") as f:
                vm = next(int(line.split()[1]) for line in f if line.startswith("VmSize"))
            limit = (vm + 16 * 1024) * 1024  # 16 MB more than it has now
            resource.setrlimit(resource.RLIMIT_AS, (limit, limit))
            for what in ("reader", "writer"):
                try:
                    if what == "reader":
                        shmtf.Buffer(name={name!r}, timeout=0)
                    else:
                        TransformStore.create({name!r} + "_w", heartbeat_hz=0)
                except shmtf.TransformException as exc:
                    print(what, type(exc).__name__, exc)
                except Exception as exc:
                    print(what, "NOT A SEGMENT ERROR", type(exc).__name__, exc)
            """
        )
        lines = out.stdout.splitlines()
        assert len(lines) == 2, out.stdout + out.stderr
        for line in lines:
            assert "SegmentAccessError" in line and "37.9 MB of address space" in line, line
            assert "ulimit -v" in line
    finally:
        store.close()
        store.unlink()
        for leftover in (name + "_w", f".{name}_w.lock"):
            _remove(os.path.join(SHM, leftover))


def test_the_writer_reserves_the_whole_segment_at_creation(name):
    store = TransformStore.create(name, **CAPS)
    try:
        st = os.stat(os.path.join(SHM, name))
        assert st.st_blocks * 512 >= st.st_size  # not sparse: no SIGBUS at the first write
    finally:
        store.close()


def test_segment_errors_are_exported_from_shmtf_errors():
    assert issubclass(SegmentAccessError, TransformException)
    assert issubclass(SegmentUntrustedError, shmtf.SegmentCorruptError)


def test_a_second_writer_names_a_writer_in_another_pid_namespace_by_that_namespace(name):
    if shutil.which("unshare") is None:
        pytest.skip("needs unshare")
    code = textwrap.dedent(
        f"""
        import os, sys, time
        from shmtf.writer import TransformStore
        store = TransformStore.create({name!r}, max_frames=8, ring_capacity=4, name_capacity=32,
                                      heartbeat_hz=0)
        print(os.getpid(), os.readlink("/proc/self/ns/pid"), flush=True)
        sys.stdin.read()
        """
    )
    holder = subprocess.Popen(
        ["unshare", "--pid", "--fork", "--mount", "--mount-proc", sys.executable, "-c", code],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert holder.stdout is not None
        pid, pidns = holder.stdout.readline().split()
        assert pid == "1" and pidns != os.readlink("/proc/self/ns/pid")
        with pytest.raises(WriterRunningError) as err:
            TransformStore.create(name, **CAPS)
        assert f"pid 1 of pid namespace {pidns} (another container" in str(err.value)
        assert "uid 0 (root)" in str(err.value)
    finally:
        holder.kill()
        holder.wait()


def test_orphaned_lock_files_are_removed_and_held_or_paired_ones_are_kept():
    from shmtf.segment import Capacities, create_segment, remove_orphaned_locks

    live, gone = unique_name(), unique_name()
    mapping, _writer = create_segment(live, Capacities(max_frames=4, ring_capacity=4))
    try:
        orphan = Path("/dev/shm", f".{gone}.lock")
        orphan.write_bytes(b"")
        orphan.chmod(0o600)
        os.unlink(f"/dev/shm/{live}")  # its name removed while its writer holds the lock
        removed = remove_orphaned_locks()
        assert f".{gone}.lock" in removed and not orphan.exists()
        assert Path("/dev/shm", f".{live}.lock").exists()  # held: kept
    finally:
        mapping.close()
    assert not Path("/dev/shm", f".{live}.lock").exists()
