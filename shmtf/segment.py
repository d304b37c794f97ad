"""Creating, opening and mapping the POSIX shared-memory segment.

The binary layout inside is the C core's business (docs/format.md); this module
only deals with names, file descriptors, locks and mappings:

* the writer creates a fresh segment for every incarnation and holds an
  exclusive ``flock`` on it for as long as it runs, which is how a second
  writer learns that the first is alive (a lock dies with its process, so a
  crashed writer never blocks its successor);
* readers map the segment ``PROT_READ``, so a buggy node cannot damage what
  other nodes read.
"""

from __future__ import annotations

import contextlib
import fcntl
import mmap
import os
import secrets
import time
from dataclasses import dataclass

import posix_ipc

from shmtf import _core
from shmtf.errors import (
    SegmentCorruptError,
    SegmentNotFoundError,
    SegmentStartingError,
    WriterRunningError,
)
from shmtf.naming import normalize_segment_name

__all__ = [
    "Capacities",
    "Mapping",
    "create_segment",
    "open_segment",
    "segment_exists",
    "unlink_segment",
]

HEADER_MAGIC: bytes = _core.MAGIC
_PID_OFFSET = _core.HEADER_OFFSETS["writer_pid"]
_STATE_END = _core.HEADER_OFFSETS["state"] + 4  # a header that far holds the state word


@dataclass(frozen=True)
class Capacities:
    """Sizes fixed when a segment is created.

    The defaults suit a robot the size of Autoware: 512 frames, 1024 samples
    per dynamic frame (10 s at 100 Hz, tf2's default cache time), frame names
    of up to 128 bytes. They make a segment of 37.9 MB of address space; pages
    are only backed by memory once written.
    """

    max_frames: int = 512
    ring_capacity: int = 1024
    name_capacity: int = 128
    cache_time_ns: int = 10_000_000_000

    def __post_init__(self) -> None:
        """Refuse what the format cannot hold, and a cache time a ROS Duration cannot carry."""
        checks = (
            ("max_frames", self.max_frames, 1, _core.MAX_FRAMES_LIMIT),
            ("ring_capacity", self.ring_capacity, 2, _core.RING_CAPACITY_LIMIT),
            ("name_capacity", self.name_capacity, 8, _core.NAME_CAPACITY_LIMIT),
            ("cache_time_ns", self.cache_time_ns, 1, _core.CACHE_TIME_MAX),
        )
        for what, value, lo, hi in checks:
            if isinstance(value, bool) or not isinstance(value, int):
                raise TypeError(f"{what} must be an int, not {type(value).__name__}")
            if not lo <= value <= hi:
                raise ValueError(f"{what} must be from {lo} to {hi}, not {value}")
        if self.name_capacity % 8:
            raise ValueError(f"name_capacity must be a multiple of 8, not {self.name_capacity}")

    def segment_size(self) -> int:
        """Bytes the segment needs for these capacities."""
        return int(_core.segment_size(self.max_frames, self.name_capacity, self.ring_capacity))


@dataclass
class Mapping:
    """An open segment: its name, descriptor and memory map."""

    name: str
    fd: int
    map: mmap.mmap
    writable: bool

    def close(self) -> None:
        """Unmap and close the descriptor (also drops a writer's lock)."""
        with contextlib.suppress(BufferError, ValueError):
            self.map.close()
        with contextlib.suppress(OSError):
            os.close(self.fd)


def _open_fd(name: str, flags: int, size: int = 0, read_only: bool = False) -> int:
    shm = posix_ipc.SharedMemory(name, flags=flags, mode=0o644, size=size, read_only=read_only)
    return int(shm.fd)  # the descriptor outlives the SharedMemory object: it is ours now


def segment_exists(name: str | None = None) -> bool:
    """Whether a segment of that name exists (it may be stale)."""
    try:
        fd = _open_fd(normalize_segment_name(name), 0, read_only=True)
    except posix_ipc.ExistentialError:
        return False
    os.close(fd)
    return True


def unlink_segment(name: str | None = None) -> bool:
    """Remove the name of a segment; mappings that exist stay valid. Returns whether it existed."""
    try:
        posix_ipc.unlink_shared_memory(normalize_segment_name(name))
    except posix_ipc.ExistentialError:
        return False
    return True


def open_segment(name: str | None = None) -> Mapping:
    """Map an existing segment read-only. Raises SegmentNotFoundError if it does not exist."""
    full = normalize_segment_name(name)
    try:
        fd = _open_fd(full, 0, read_only=True)
    except posix_ipc.ExistentialError:
        raise SegmentNotFoundError(
            f"no shmtf segment {full!r}: the shmtf writer is not running "
            f"(start it with `shmtf-writer`, or `systemctl start shmtf-writer`)"
        ) from None
    try:
        size = os.fstat(fd).st_size
        if size == 0:
            raise SegmentStartingError(f"segment {full!r} is being created by its writer (size 0)")
        mem = mmap.mmap(fd, size, flags=mmap.MAP_SHARED, prot=mmap.PROT_READ)
        if mem[: len(HEADER_MAGIC)] != HEADER_MAGIC:
            blank = not any(mem[: _core.HEADER_SIZE])
            mem.close()
            if blank:  # sized but not yet formatted: the writer writes the magic last
                raise SegmentStartingError(f"segment {full!r} is being created by its writer")
            raise SegmentCorruptError(
                f"{full!r} is not an shmtf segment (no SHMTFSEG magic): "
                "another program owns that name"
            )
    except BaseException:
        os.close(fd)
        raise
    return Mapping(full, fd, mem, writable=False)


def _holder_pid(fd: int) -> int:
    with contextlib.suppress(OSError, ValueError):
        head = os.pread(fd, _PID_OFFSET + 4, 0)
        if head[: len(HEADER_MAGIC)] == HEADER_MAGIC:
            return int.from_bytes(head[_PID_OFFSET : _PID_OFFSET + 4], "little")
    return 0


_SHM_DIR = "/dev/shm"  # where Linux (glibc) keeps POSIX shared-memory objects
_CREATING = ".creating-"  # a new incarnation's name until it is complete, locked and linked
_ABANDONED_AFTER_S = 5.0


def _shm_path(name: str) -> str:
    return os.path.join(_SHM_DIR, name.lstrip("/"))


def _running_error(full: str, fd: int) -> WriterRunningError:
    pid = _holder_pid(fd)
    return WriterRunningError(
        f"another shmtf writer (pid {pid or 'unknown'}) owns segment {full!r}; "
        "one writer per segment: stop it first, or pick another segment name"
    )


def _remove_abandoned(full: str) -> None:
    """Unlink half-made incarnations of ``full`` whose creator died (their lock is free).

    Only names older than a few seconds: a creator locks its file right after creating it, and
    a file seen in between must not be taken for an abandoned one.
    """
    prefix = full.lstrip("/") + _CREATING
    with contextlib.suppress(OSError):
        for entry in os.listdir(_SHM_DIR):
            if not entry.startswith(prefix):
                continue
            try:
                fd = os.open(os.path.join(_SHM_DIR, entry), os.O_RDONLY | os.O_NOFOLLOW)
            except OSError:
                continue
            try:
                if time.time() - os.fstat(fd).st_ctime < _ABANDONED_AFTER_S:
                    continue
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                continue  # its creator is still making it
            finally:
                os.close(fd)  # (drops the lock we may have taken)
            with contextlib.suppress(OSError):
                os.unlink(os.path.join(_SHM_DIR, entry))


def create_segment(name: str | None, caps: Capacities) -> tuple[Mapping, _core.Writer]:
    """Create a new incarnation of the segment and return it formatted, locked and open.

    If a segment of that name exists and its writer is alive (it holds the
    lock), raise WriterRunningError naming that writer's pid and touch nothing.

    The new incarnation is made under a private name (``<name>.creating-<pid>-<random>``),
    locked *before* it is sized, formatted, and only then linked to the segment's name with
    ``link(2)``, which fails if the name exists (or renamed over a dead predecessor). So the
    name only ever points at a complete, locked segment: two writers started at once cannot
    both take it, the loser always finds the winner's lock (and its pid in the header), and
    nothing is ever unlinked or replaced by a process that does not hold its lock. A dead
    predecessor is replaced only while holding its locks, after checking the name still
    points at it (``_link_into_place``); the
    predecessor is then marked superseded so that its readers re-open the name.
    """
    full = normalize_segment_name(name)
    size = caps.segment_size()
    _remove_abandoned(full)
    tmp = f"{full}{_CREATING}{os.getpid()}-{secrets.token_hex(4)}"
    fd = _open_fd(tmp, posix_ipc.O_CREX, size=0)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)  # nobody else knows this name yet
        os.ftruncate(fd, size)
        mem = mmap.mmap(fd, size, flags=mmap.MAP_SHARED, prot=mmap.PROT_READ | mmap.PROT_WRITE)
        try:
            _core.format(
                mem,
                max_frames=caps.max_frames,
                ring_capacity=caps.ring_capacity,
                name_capacity=caps.name_capacity,
                cache_time_ns=caps.cache_time_ns,
                incarnation=secrets.randbits(64) or 1,
                pid=os.getpid(),
                created_ns=time.time_ns(),
            )
            writer = _core.Writer(mem)
            _link_into_place(full, tmp, fd)
        except BaseException:
            with contextlib.suppress(BufferError):
                mem.close()
            raise
    except BaseException:  # leave no half-made segment behind; the name is never touched here
        with contextlib.suppress(OSError):
            os.unlink(_shm_path(tmp))
        os.close(fd)
        raise
    with contextlib.suppress(FileNotFoundError):  # (gone already when it replaced a dead one)
        os.unlink(_shm_path(tmp))
    return Mapping(full, fd, mem, writable=True), writer


def _link_into_place(full: str, tmp: str, fd: int) -> None:
    """Give the locked, formatted segment ``tmp`` (open as ``fd``) the name ``full``.

    Two locks on an existing segment: its writer's ``flock`` (held for the writer's life: the
    liveness lock) and a POSIX record lock on its first byte (the right to replace it, held
    only by a new writer while it checks the liveness lock and, if the old writer is dead,
    renames itself over it). So a contender that fails the liveness lock knows it was the old
    writer's, never another contender's, and the name is replaced (an atomic ``rename``) only
    by the one contender that holds both locks of the segment the name still points at.
    """
    target, source = _shm_path(full), _shm_path(tmp)
    for _attempt in range(2000):
        try:
            os.link(source, target)  # fails if the name exists
            return
        except FileExistsError:
            pass
        try:
            old_fd = _open_fd(full, 0)
        except posix_ipc.ExistentialError:
            continue  # gone meanwhile: link again
        try:
            try:
                fcntl.lockf(old_fd, fcntl.LOCK_EX | fcntl.LOCK_NB, 1, 0)
            except OSError:  # another new writer is checking or replacing it: look again
                time.sleep(0.001)
                continue
            try:
                fcntl.flock(old_fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                raise _running_error(full, old_fd) from None
            # Its writer is dead and we hold both locks: replace it if the name still points
            # at it (rename: readers never find the name missing).
            try:
                same = os.stat(target).st_ino == os.fstat(old_fd).st_ino
            except FileNotFoundError:
                same = False
            if not same:
                continue
            os.rename(source, target)
            _mark_superseded(old_fd)
            return
        finally:
            os.close(old_fd)  # drops both locks
    raise WriterRunningError(f"could not create segment {full!r}: another writer keeps creating it")


def _mark_superseded(fd: int) -> None:
    with contextlib.suppress(OSError, ValueError):
        if (
            os.fstat(fd).st_size >= _STATE_END
            and os.pread(fd, len(HEADER_MAGIC), 0) == HEADER_MAGIC
        ):
            mem = mmap.mmap(
                fd, _core.HEADER_SIZE, flags=mmap.MAP_SHARED, prot=mmap.PROT_READ | mmap.PROT_WRITE
            )
            _core.set_state(mem, _core.STATE_SUPERSEDED)
            mem.close()
