"""Creating, opening and mapping the POSIX shared-memory segment.

The binary layout inside is the C core's business (docs/format.md); this module
only deals with names, file descriptors, locks and mappings:

* every file at a segment's name is opened through the C core's trust check
  (``_core.trust_open``: no blocking, no following links, then ``fstat``): readers accept
  only a regular file of the writer's account that nobody else can write, the writer only
  files of its own account (docs/format.md, "Trust model");
* the one-writer rule is a write lock on the name's lock file (``.<name>.lock`` in
  /dev/shm, mode 0600: only the writer's account can open it, so no reader can take or hold
  it), an open-file-description lock, which dies with its process, is not inherited by a
  forked child (the child closes its copy), and is not dropped by closing another descriptor;
* the writer creates a fresh segment for every incarnation, reserves its memory
  (``posix_fallocate``: a /dev/shm too small fails at once, not with SIGBUS later), and
  renames it over a predecessor of its own account;
* readers map the segment ``PROT_READ``, so a buggy node cannot damage what
  other nodes read.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import logging
import mmap
import os
import secrets
import socket
import stat
import struct
import time
from dataclasses import dataclass

from shmtf import _core
from shmtf.errors import (
    SegmentAccessError,
    SegmentCorruptError,
    SegmentNotFoundError,
    SegmentStartingError,
    SegmentUntrustedError,
    WriterRunningError,
)
from shmtf.naming import normalize_segment_name
from shmtf.visibility import not_found_message

__all__ = [
    "Capacities",
    "Mapping",
    "create_segment",
    "name_identity",
    "open_segment",
    "segment_exists",
    "unlink_segment",
]

log = logging.getLogger("shmtf.writer")

HEADER_MAGIC: bytes = _core.MAGIC
_SHM_DIR: str = _core.SHM_DIR
_CREATING = ".creating-"  # a new incarnation's name until it is complete and renamed into place
_SEGMENT_MODE = 0o644  # readable by every account, writable by the writer's only
_LOCK_MODE = 0o600  # the lock file: the writer's account alone may open it
_STATE_END = _core.HEADER_OFFSETS["state"] + 4  # a header that far holds the state word


@dataclass(frozen=True)
class Capacities:
    """Sizes fixed when a segment is created.

    The defaults suit a robot the size of Autoware: 512 frames, 1024 samples
    per dynamic frame (10 s at 100 Hz, tf2's default cache time), frame names
    of up to 128 bytes. They make a segment of 37.9 MB, which the writer reserves in
    /dev/shm when it creates it.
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
    """An open segment: its name, descriptor and memory map (and a writer's lock).

    ``ino`` and ``dev`` identify the file mapped, so that a name now pointing at another file
    can be told (:meth:`name_taken`).
    """

    name: str
    fd: int
    map: mmap.mmap
    writable: bool
    ino: int = 0
    dev: int = 0
    lock: _WriterLock | None = None

    def name_taken(self) -> str | None:
        """None while the segment's name still points at this mapping's file; else what it
        points at now (a sentence)."""
        try:
            st = os.lstat(_shm_path(self.name))
        except FileNotFoundError:
            return f"segment name {self.name!r} was removed: new readers cannot find this writer"
        except OSError as exc:
            return f"segment name {self.name!r} cannot be looked at: {exc.strerror}"
        if (st.st_ino, st.st_dev) == (self.ino, self.dev):
            return None
        return (
            f"segment name {self.name!r} now points at another file (inode {st.st_ino}, owned "
            f"by {_core.describe_uid(st.st_uid)}): new readers attach to that, not to this writer"
        )

    def close(self) -> None:
        """Unmap and close the descriptor (and release a writer's lock)."""
        with contextlib.suppress(BufferError, ValueError):
            self.map.close()
        with contextlib.suppress(OSError):
            os.close(self.fd)
        if self.lock is not None:
            self.lock.release(remove=True)  # a clean close leaves no lock file behind
            self.lock = None


def _shm_path(name: str) -> str:
    return os.path.join(_SHM_DIR, name.lstrip("/"))


def _lock_name(full: str) -> str:
    """The name's lock file: hidden, so that no listing of ``<name>*`` takes it for a segment."""
    return f"/.{full.lstrip('/')}.lock"


def _open_checked(
    name: str, *, writable: bool = False, owners: int = _core.TRUST_WRITER_ACCOUNT
) -> tuple[int, int, int, int]:
    """``(fd, size, ino, dev)`` of the file at ``name`` that passed the trust check.

    Raises:
        FileNotFoundError: nothing has that name.
        SegmentUntrustedError: a file that is not to be trusted (its owner, mode or type).
        SegmentAccessError: it cannot be opened (permission, say).
    """
    try:
        fd, size, ino, dev, _uid = _core.trust_open(name, writable=writable, owners=owners)
    except (FileNotFoundError, SegmentUntrustedError):
        raise
    except OSError as exc:
        raise SegmentAccessError(str(exc.strerror or exc)) from None
    return int(fd), int(size), int(ino), int(dev)


def _map(fd: int, size: int, full: str, *, writable: bool) -> mmap.mmap:
    """Map ``size`` bytes of the segment; an address-space failure says how much was asked."""
    prot = mmap.PROT_READ | (mmap.PROT_WRITE if writable else 0)
    try:
        return mmap.mmap(fd, size, flags=mmap.MAP_SHARED, prot=prot)
    except OSError as exc:
        hint = " (is the address space limited, `ulimit -v`?)" if exc.errno == errno.ENOMEM else ""
        raise SegmentAccessError(
            f"cannot map segment {full!r} ({size} bytes, {size / 1e6:.1f} MB of address space): "
            f"{exc.strerror}{hint}"
        ) from None


def segment_exists(name: str | None = None) -> bool:
    """Whether something has that segment name (it may be stale, or not a segment at all)."""
    return os.path.lexists(_shm_path(normalize_segment_name(name)))


def name_identity(name: str | None = None) -> tuple[int, int] | None:
    """``(inode, device)`` of the file the segment name points at now, or None if none.

    A reader compares it with its :class:`Mapping`'s ``ino`` and ``dev`` to learn whether
    the name was given to another file since it attached (it does not follow a link).
    """
    try:
        st = os.lstat(_shm_path(normalize_segment_name(name)))
    except FileNotFoundError:
        return None
    return st.st_ino, st.st_dev


def unlink_segment(name: str | None = None) -> bool:
    """Remove the name of a segment; mappings that exist stay valid. Returns whether it existed.

    Only a file of this process's account is removed (root too leaves other accounts' files
    alone: SegmentUntrustedError says whose it is). The name's lock file goes with it when no
    writer holds it.
    """
    full = normalize_segment_name(name)
    path = _shm_path(full)
    try:
        st = os.lstat(path)
    except FileNotFoundError:
        return False
    if st.st_uid != os.geteuid():
        raise SegmentUntrustedError(
            f"not removing {path}: it is owned by {_core.describe_uid(st.st_uid)}, "
            f"not by this process's uid {os.geteuid()}"
        )
    try:
        os.unlink(path)
    except FileNotFoundError:
        return False
    _remove_unheld_lock(full)
    return True


def open_segment(name: str | None = None) -> Mapping:
    """Map an existing segment read-only.

    Raises:
        SegmentNotFoundError: it does not exist (SegmentStartingError: not yet complete).
        SegmentUntrustedError: the file is not the writer's (owner, mode or type).
        SegmentAccessError: it cannot be opened or mapped here.
        SegmentCorruptError: it is not an shmtf segment.
    """
    full = normalize_segment_name(name)
    try:
        fd, size, ino, dev = _open_checked(full)
    except FileNotFoundError:
        raise SegmentNotFoundError(not_found_message(full)) from None
    try:
        if size == 0:
            raise SegmentStartingError(f"segment {full!r} is being created by its writer (size 0)")
        mem = _map(fd, size, full, writable=False)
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
    return Mapping(full, fd, mem, writable=False, ino=ino, dev=dev)


# ------------------------------------------------------------------------------ the writer's lock

# struct flock for F_OFD_SETLK (Linux, x86-64 and aarch64 alike): l_type, l_whence, then
# l_start, l_len (off_t), l_pid (0 for open-file-description locks), padded to 32 bytes.
_FLOCK = "hhqqi4x"
_OFD_GETLK: int = getattr(fcntl, "F_OFD_GETLK", 36)
_OFD_SETLK: int = getattr(fcntl, "F_OFD_SETLK", 37)
_held_locks: set[_WriterLock] = set()  # this process's writer locks, closed in a forked child


def _drop_locks_in_child() -> None:
    """A forked child must not keep its parent's writer lock alive (nor hold it after it)."""
    for lock in list(_held_locks):
        with contextlib.suppress(OSError):
            os.close(lock.fd)
        lock.fd = -1  # (its number may be reused in the child: never close it again)
    _held_locks.clear()


os.register_at_fork(after_in_child=_drop_locks_in_child)


_LIVE = 0  # the lock file's byte 0: the one-writer lock, held for the writer's whole life
_NAMED = 1  # its byte 1: locked once the holder has written who it is into the file


def _ofd_lock(fd: int, kind: int, byte: int) -> bool:
    """Take (F_WRLCK) or drop (F_UNLCK) the OFD lock of one byte without waiting; whether it
    did."""
    try:
        fcntl.fcntl(fd, _OFD_SETLK, struct.pack(_FLOCK, kind, os.SEEK_SET, byte, 1, 0))
    except OSError as exc:
        if exc.errno in (errno.EAGAIN, errno.EACCES):
            return False
        raise
    return True


def _ofd_locked_by_other(fd: int, byte: int) -> bool:
    """Whether another open file description holds a lock on that byte."""
    got = fcntl.fcntl(fd, _OFD_GETLK, struct.pack(_FLOCK, fcntl.F_WRLCK, os.SEEK_SET, byte, 1, 0))
    return int(struct.unpack(_FLOCK, got)[0]) != fcntl.F_UNLCK


def _read_holder(fd: int) -> str:
    """The holder's lock file text, once it has written it (its byte-1 lock says so)."""
    for _ in range(200):
        with contextlib.suppress(OSError):
            if _ofd_locked_by_other(fd, _NAMED):
                break
        time.sleep(0.001)
    return os.pread(fd, 4096, 0).decode("utf-8", "replace")


def _pid_namespace() -> str:
    try:
        return os.readlink("/proc/self/ns/pid")
    except OSError:
        return "?"


def _boot_id() -> str:
    try:
        with open("/proc/sys/kernel/random/boot_id", encoding="ascii") as f:
            return f.read().strip()
    except OSError:
        return "?"


def _identity() -> str:
    """What the lock file says of its holder: enough to find it from any namespace."""
    fields = {
        "pid": str(os.getpid()),
        "pidns": _pid_namespace(),
        "uid": str(os.geteuid()),
        "host": socket.gethostname(),
        "boot": _boot_id(),
    }
    return "".join(f"{k}={v}\n" for k, v in fields.items())


def _describe_holder(text: str) -> str:
    """The lock holder, from its lock file's text, as seen from this process's namespaces."""
    got = dict(line.split("=", 1) for line in text.splitlines() if "=" in line)
    pid = got.get("pid", "unknown")
    where, here = "", _pid_namespace()
    if got.get("pidns", here) != here:
        where = f" of pid namespace {got.get('pidns')} (another container; this is {here})"
    who = _core.describe_uid(int(got["uid"])) if got.get("uid", "").isdigit() else "uid unknown"
    host = f", host {got['host']}" if "host" in got else ""
    return f"pid {pid}{where}, {who}{host}"


def writer_pid_here(name: str | None = None, proc: str = "/proc") -> int | None:
    """The running writer's pid as this process's pid namespace numbers it.

    The writer's lock file names it by its pid and pid namespace (:func:`_identity`). In this
    process's namespace that pid is the answer; from an ancestor namespace (a host looking at a
    writer in a container) the writer is the process under ``proc`` in that namespace whose
    innermost ``NSpid`` is that pid. Returns 0 when no writer holds the lock (or there is no lock
    file), or when its process is not visible here (a container looking at the host's writer);
    None when the lock file cannot be read (another account's), so nothing is known.
    """
    got = _held_lock_identity(_shm_path(_lock_name(normalize_segment_name(name))))
    if got is None or not got:
        return None if got is None else 0
    if not got.get("pid", "").isdigit():
        return None
    pid, pidns = int(got["pid"]), got.get("pidns", "")
    if pidns == _pid_namespace():
        return pid
    return _pid_in_ancestor_namespace(pid, pidns, proc)


def _held_lock_identity(path: str) -> dict[str, str] | None:
    """The lock file's fields while a writer holds it; {} when none does; None when unreadable."""
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK | os.O_CLOEXEC)
    except FileNotFoundError:
        return {}
    except OSError:
        return None
    try:
        if not stat.S_ISREG(os.fstat(fd).st_mode):
            return None
        if not _ofd_locked_by_other(fd, _LIVE):
            return {}
        return dict(line.split("=", 1) for line in _read_holder(fd).splitlines() if "=" in line)
    except OSError:
        return None
    finally:
        os.close(fd)


def _pid_in_ancestor_namespace(pid: int, pidns: str, proc: str) -> int:
    """The pid here of the process that is ``pid`` in pid namespace ``pidns``, or 0."""
    try:
        entries = [e for e in os.listdir(proc) if e.isdigit()]
    except OSError:
        return 0
    for entry in entries:
        try:
            if os.readlink(os.path.join(proc, entry, "ns", "pid")) != pidns:
                continue
            with open(os.path.join(proc, entry, "status"), encoding="ascii", errors="replace") as f:
                for line in f:
                    if line.startswith("NSpid:") and line.split()[-1] == str(pid):
                        return int(entry)
        except (OSError, ValueError):
            continue
    return 0


@dataclass(eq=False)
class _WriterLock:
    """The write lock on a segment name's lock file, held for a writer's whole life."""

    name: str
    fd: int

    def release(self, *, remove: bool = False) -> None:
        """Let go of the lock; ``remove``: unlink the lock file first (a clean exit)."""
        if self.fd < 0:
            return
        if remove:
            with contextlib.suppress(OSError):
                st, mine = os.lstat(_shm_path(self.name)), os.fstat(self.fd)
                if (st.st_ino, st.st_dev) == (mine.st_ino, mine.st_dev):
                    os.unlink(_shm_path(self.name))  # under the lock: see _take_writer_lock
        _held_locks.discard(self)
        with contextlib.suppress(OSError):
            os.close(self.fd)
        self.fd = -1


def _take_writer_lock(full: str) -> _WriterLock:
    """Hold the one-writer lock of segment ``full``, or raise naming who has it.

    The lock file is created ``O_EXCL`` with mode 0600 or opened through the trust check (it
    must be this account's and private). After locking, the name must still point at the file
    locked: a lock file is only ever removed by a process holding its lock, so a file locked
    after it lost its name is let go and the name looked up again.

    Raises:
        WriterRunningError: a live writer holds it (the message names it, across namespaces).
        SegmentUntrustedError: the lock file is another account's, or open to others.
    """
    lock_name = _lock_name(full)
    path = _shm_path(lock_name)
    for _attempt in range(1000):
        try:
            fd = _open_checked(lock_name, writable=True, owners=_core.TRUST_OWN_PRIVATE)[0]
        except FileNotFoundError:
            flags = os.O_RDWR | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW | os.O_CLOEXEC
            try:
                fd = os.open(path, flags | os.O_NONBLOCK, _LOCK_MODE)
            except FileExistsError:
                continue
            os.fchmod(fd, _LOCK_MODE)
        except SegmentUntrustedError as exc:
            raise SegmentUntrustedError(f"{exc}; it is segment {full!r}'s writer lock") from None
        except SegmentAccessError as exc:
            raise SegmentUntrustedError(f"{exc}; it is segment {full!r}'s writer lock") from None
        try:
            if not _ofd_lock(fd, fcntl.F_WRLCK, _LIVE):
                holder = _read_holder(fd)
                raise WriterRunningError(
                    f"another shmtf writer ({_describe_holder(holder)}) owns segment {full!r}; "
                    "one writer per segment: stop it first, or pick another segment name"
                )
            try:
                st, mine = os.lstat(path), os.fstat(fd)
                same = (st.st_ino, st.st_dev) == (mine.st_ino, mine.st_dev)
            except FileNotFoundError:
                same = False
            if not same:
                os.close(fd)
                continue
            os.ftruncate(fd, 0)
            os.pwrite(fd, _identity().encode(), 0)
            _ofd_lock(fd, fcntl.F_WRLCK, _NAMED)
        except BaseException:
            with contextlib.suppress(OSError):
                os.close(fd)
            raise
        lock = _WriterLock(lock_name, fd)
        _held_locks.add(lock)
        return lock
    raise WriterRunningError(f"could not lock segment {full!r}: its lock file keeps changing")


def _remove_unheld_lock(full: str) -> None:
    """Unlink the name's lock file if it is this account's and no writer holds it."""
    lock_name = _lock_name(full)
    try:
        fd = _open_checked(lock_name, writable=True, owners=_core.TRUST_OWN_PRIVATE)[0]
    except (OSError, SegmentUntrustedError, SegmentAccessError):
        return
    try:
        if _ofd_lock(fd, fcntl.F_WRLCK, _LIVE):
            _WriterLock(lock_name, fd).release(remove=True)
            return
    except OSError:
        pass
    os.close(fd)


def remove_orphaned_locks() -> list[str]:
    """Remove the lock files whose segment's name is gone and that no writer holds.

    A writer's clean close removes its lock file, and :func:`unlink_segment` removes an unheld
    one with its segment; a writer killed after its segment's name was removed by other means
    leaves its lock file behind. Only this account's files are touched. Returns the lock files'
    names removed (tests and tools call this to leave nothing behind).
    """
    removed: list[str] = []
    try:
        entries = os.listdir(_SHM_DIR)
    except OSError:
        return removed
    for entry in entries:
        if not (entry.startswith(".") and entry.endswith(".lock")):
            continue
        full = "/" + entry[1 : -len(".lock")]
        if os.path.lexists(_shm_path(full)):
            continue  # its segment is there: unlink_segment decides about both
        _remove_unheld_lock(full)
        if not os.path.lexists(_shm_path(entry)):
            removed.append(entry)
    return removed


# ------------------------------------------------------------------------------ creating


def _remove_abandoned(full: str) -> None:
    """Unlink half-made incarnations of ``full`` (``<name>.creating-*``) of this account.

    Called holding the name's writer lock, so their creator is dead. Nothing is opened: a
    FIFO planted there cannot block the writer, and another account's file is left alone, and
    logged with its owner.
    """
    prefix = full.lstrip("/") + _CREATING
    with contextlib.suppress(OSError):
        for entry in os.listdir(_SHM_DIR):
            if not entry.startswith(prefix):
                continue
            path = os.path.join(_SHM_DIR, entry)
            try:
                st = os.lstat(path)
            except OSError:
                continue
            refusal = _core.trust_refusal(entry, st.st_mode, st.st_uid, _core.TRUST_OWN_ACCOUNT)
            if refusal is not None:
                log.warning("leaving a half-made segment alone: %s", refusal)
                continue
            with contextlib.suppress(OSError):
                os.unlink(path)


def _reserve(fd: int, size: int, full: str) -> None:
    """Give the segment all its memory now, so that a /dev/shm too small fails here, at once,
    saying how much is needed, instead of killing the writer with SIGBUS when a page is first
    written."""
    try:
        os.posix_fallocate(fd, 0, size)
    except OSError as exc:
        room = "unknown"
        with contextlib.suppress(OSError):
            vfs = os.statvfs(_SHM_DIR)
            room = f"{vfs.f_bavail * vfs.f_frsize / 1e6:.1f} MB"
        if exc.errno in (errno.ENOSPC, errno.EFBIG, errno.ENOMEM):
            raise SegmentAccessError(
                f"no room for segment {full!r} in {_SHM_DIR}: it needs {size} bytes "
                f"({size / 1e6:.1f} MB), {room} is left; make {_SHM_DIR} larger or the "
                "capacities (max_frames, ring_capacity, name_capacity) smaller"
            ) from None
        raise SegmentAccessError(
            f"cannot reserve {size / 1e6:.1f} MB for segment {full!r}: {exc.strerror}"
        ) from None


def create_segment(name: str | None, caps: Capacities) -> tuple[Mapping, _core.Writer]:
    """Create a new incarnation of the segment and return it formatted, locked and open.

    First the name's writer lock (:func:`_take_writer_lock`): if a live writer holds it, raise
    WriterRunningError naming that writer and touch nothing. Holding it, the new incarnation
    is made under a private name (``<name>.creating-<pid>-<random>``, ``O_EXCL``), its memory
    reserved, formatted, and only then given the segment's name: ``link(2)`` when the name is
    free, else ``rename(2)`` over a predecessor of this account, which is then marked
    superseded so that its readers re-open the name. So the name only ever points at a
    complete segment, readers never find it missing, and a file of another account at the
    name is never replaced (SegmentUntrustedError says whose it is).
    """
    full = normalize_segment_name(name)
    size = caps.segment_size()
    lock = _take_writer_lock(full)
    try:
        _remove_abandoned(full)
        tmp = f"{full}{_CREATING}{os.getpid()}-{secrets.token_hex(4)}"
        flags = os.O_RDWR | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW | os.O_CLOEXEC | os.O_NONBLOCK
        fd = os.open(_shm_path(tmp), flags, _SEGMENT_MODE)
    except BaseException:
        lock.release()
        raise
    try:
        os.fchmod(fd, _SEGMENT_MODE)  # whatever the umask: every account may read it
        _reserve(fd, size, full)
        mem = _map(fd, size, full, writable=True)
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
            _put_in_place(full, tmp)
        except BaseException:
            with contextlib.suppress(BufferError):
                mem.close()
            raise
    except BaseException:  # leave no half-made segment behind; the name is never touched here
        with contextlib.suppress(OSError):
            os.unlink(_shm_path(tmp))
        os.close(fd)
        lock.release()
        raise
    with contextlib.suppress(FileNotFoundError):  # (gone already when it was renamed)
        os.unlink(_shm_path(tmp))
    st = os.fstat(fd)
    return Mapping(full, fd, mem, writable=True, ino=st.st_ino, dev=st.st_dev, lock=lock), writer


def _put_in_place(full: str, tmp: str) -> None:
    """Give the formatted segment ``tmp`` the name ``full`` (holding the name's writer lock).

    A predecessor at the name is replaced only if it is a regular file of this account; it is
    looked at with ``lstat`` and opened through the trust check, never followed or blocked on.
    """
    target, source = _shm_path(full), _shm_path(tmp)
    for _attempt in range(100):
        try:
            os.link(source, target)  # fails if the name exists
            return
        except FileExistsError:
            pass
        try:
            st = os.lstat(target)
        except FileNotFoundError:
            continue
        refusal = _core.trust_refusal(full, st.st_mode, st.st_uid, _core.TRUST_OWN_ACCOUNT)
        if refusal is not None:
            raise SegmentUntrustedError(
                f"{refusal}; not replacing it: remove it as its owner or as root"
            )
        try:
            old_fd = _open_checked(full, writable=True, owners=_core.TRUST_OWN_ACCOUNT)[0]
        except FileNotFoundError:
            continue
        except SegmentUntrustedError as exc:  # (changed between the lstat and the open)
            raise SegmentUntrustedError(f"{exc}; not replacing it") from None
        try:
            if os.fstat(old_fd).st_ino != st.st_ino:
                continue  # replaced meanwhile: look again
            os.rename(source, target)  # atomic: readers never find the name missing
            _mark_superseded(old_fd)
            return
        finally:
            os.close(old_fd)
    raise WriterRunningError(f"could not create segment {full!r}: its name keeps changing")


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
