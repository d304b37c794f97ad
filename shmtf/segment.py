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

HEADER_MAGIC = b"SHMTFSEG"
_PID_OFFSET = 64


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
        if mem[:8] != HEADER_MAGIC:
            blank = not any(mem[:4096])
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
        head = os.pread(fd, 72, 0)
        if head[:8] == HEADER_MAGIC:
            return int.from_bytes(head[_PID_OFFSET : _PID_OFFSET + 4], "little")
    return 0


def create_segment(name: str | None, caps: Capacities) -> tuple[Mapping, _core.Writer]:
    """Create a new incarnation of the segment and return it formatted, locked and open.

    If a segment of that name exists and its writer is alive (it holds the
    lock), raise WriterRunningError naming that writer's pid and touch nothing.
    Otherwise the old segment is unlinked, the new one created and formatted,
    and only then is the old one marked superseded, so that a reader that
    re-opens the name on seeing that mark always finds a complete segment.
    """
    full = normalize_segment_name(name)
    size = caps.segment_size()
    for _attempt in range(50):
        old_fd = -1
        with contextlib.suppress(posix_ipc.ExistentialError):
            old_fd = _open_fd(full, 0)
        if old_fd >= 0:
            try:
                fcntl.flock(old_fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                pid = _holder_pid(old_fd)
                os.close(old_fd)
                raise WriterRunningError(
                    f"another shmtf writer (pid {pid or 'unknown'}) owns segment {full!r}; "
                    "one writer per segment: stop it first, or pick another segment name"
                ) from None
            unlink_segment(full)
        try:
            fd = _open_fd(full, posix_ipc.O_CREX, size=size)
        except posix_ipc.ExistentialError:
            if old_fd >= 0:
                os.close(old_fd)
            time.sleep(0.01)  # another writer won the race to create; look again
            continue
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            mem = mmap.mmap(fd, size, flags=mmap.MAP_SHARED, prot=mmap.PROT_READ | mmap.PROT_WRITE)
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
        except BaseException:  # leave no half-made segment (and no lock) behind
            unlink_segment(full)
            os.close(fd)
            if old_fd >= 0:
                os.close(old_fd)
            raise
        if old_fd >= 0:
            _mark_superseded(old_fd)
            os.close(old_fd)
        return Mapping(full, fd, mem, writable=True), writer
    raise WriterRunningError(f"could not create segment {full!r}: another writer keeps creating it")


def _mark_superseded(fd: int) -> None:
    with contextlib.suppress(OSError, ValueError):
        if os.fstat(fd).st_size >= 72 and os.pread(fd, 8, 0) == HEADER_MAGIC:
            mem = mmap.mmap(fd, 4096, flags=mmap.MAP_SHARED, prot=mmap.PROT_READ | mmap.PROT_WRITE)
            _core.set_state(mem, _core.STATE_SUPERSEDED)
            mem.close()
