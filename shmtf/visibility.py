"""What this process can see of a writer: its segment, its pid, and whether it runs in a container.

A container is a set of Linux namespaces. A reader in one finds the writer's segment only when
the container shares the host's ``/dev/shm`` (``docker run --ipc=host`` or ``-v /dev/shm:/dev/shm``;
Docker's default is a private tmpfs), and the pid the writer wrote into the header is a pid in
the writer's own pid namespace, which may mean nothing (or another process) in the reader's.

This module owns the texts that say so, and the few facts behind them:

* :func:`not_found_message` is ``SegmentNotFoundError``'s text and :func:`not_running_note` what
  a ``Buffer`` adds to tf2's message about a frame it has not seen: the writer is not running,
  or, in a container that sees no shmtf segment, its segment is not visible here and how to
  share it; other segments that are visible are listed (a ``ROS_DOMAIN_ID`` that differs);
* :func:`container_evidence` is why this process seems to run in a container (namespaces other
  than the host's, the marker files of Docker and Podman, ``$container``);
* :func:`describe_writer_pid` is the writer's pid for a person, true in this process's pid
  namespace (:func:`shmtf.segment.writer_pid_here` finds it from the writer's lock file).

Nothing here writes, waits or follows a symlink out of ``/dev/shm``: a FIFO or a device named
like a segment is skipped, not opened for reading.
"""

from __future__ import annotations

import functools
import os
import stat
import threading
import time
from collections.abc import Mapping, Sequence

from shmtf import _core

__all__ = [
    "FALLBACK_PREFIX",
    "SHARE_HINT",
    "container_evidence",
    "describe_writer_pid",
    "not_found_message",
    "not_running_note",
    "visible_segments",
]

#: How a Buffer's fallback names its private segment (``reader/fallback.py``); such segments are
#: no writer's and are left out of the listing.
FALLBACK_PREFIX = "/shmtf_fallback_"

#: How to start the writer on this host.
START_HINT = "start it with `shmtf-writer`, or `systemctl start shmtf-writer`"

#: How a container shares the host's segments (docs/containers.md has a compose file).
SHARE_HINT = (
    "a container sees the host's shmtf segments only if it shares the host's /dev/shm: "
    "run it with `--ipc=host` or `-v /dev/shm:/dev/shm` (compose: `ipc: host`; "
    "docs/containers.md)"
)

#: The inode numbers of the host's (the initial) namespaces: fixed by the kernel
#: (PROC_IPC_INIT_INO, PROC_USER_INIT_INO, PROC_PID_INIT_INO in include/linux/proc_ns.h).
_INITIAL_NAMESPACES = {
    "pid": (0xEFFFFFFC, "its own pid namespace"),
    "ipc": (0xEFFFFFFF, "its own IPC namespace"),
    "user": (0xEFFFFFFD, "a user namespace"),
}
_MARKERS = (
    (".dockerenv", "Docker's /.dockerenv"),
    ("run/.containerenv", "Podman's /run/.containerenv"),
)
_CGROUP_WORDS = ("docker", "kubepods", "libpod", "containerd", "lxc")

_LISTED = 6  # segment names a message lists at most
_SCANNED = 4096  # /dev/shm entries looked at at most
_LISTING_TTL_S = 1.0  # a retrying lookup or attach does not rescan /dev/shm every time


# ---------------------------------------------------------------- containers


def _namespace_inode(root: str, kind: str) -> int | None:
    try:
        link = os.readlink(os.path.join(root, "proc/self/ns", kind))  # "pid:[4026531836]"
        return int(link[link.index("[") + 1 : link.index("]")])
    except (OSError, ValueError):
        return None


def _cgroup_word(root: str) -> str | None:
    try:
        with open(os.path.join(root, "proc/self/cgroup"), encoding="utf-8", errors="replace") as f:
            text = f.read(65536)
    except OSError:
        return None
    return next((w for w in _CGROUP_WORDS if w in text), None)


def container_evidence(
    root: str = "/", environ: Mapping[str, str] | None = None
) -> tuple[str, ...]:
    """Why this process seems to run in a container; empty when nothing says so.

    ``root`` and ``environ`` are where to look (the real ``/`` and ``os.environ`` by default; the
    default answer is computed once per process, since it does not change).
    """
    if root == "/" and environ is None:
        return _own_evidence()
    return _evidence(root, os.environ if environ is None else environ)


@functools.lru_cache(maxsize=1)
def _own_evidence() -> tuple[str, ...]:
    return _evidence("/", os.environ)


def _evidence(root: str, environ: Mapping[str, str]) -> tuple[str, ...]:
    found: list[str] = []
    for kind, (initial, text) in _INITIAL_NAMESPACES.items():
        inode = _namespace_inode(root, kind)
        if inode is not None and inode != initial:
            found.append(text)
    found += [text for path, text in _MARKERS if os.path.lexists(os.path.join(root, path))]
    if environ.get("container"):
        found.append(f"$container={environ['container'][:40]}")
    word = _cgroup_word(root)
    if word is not None:
        found.append(f"a {word} cgroup")
    return tuple(found)


# ---------------------------------------------------------------- segments in /dev/shm


def _shm_dir() -> str:
    return str(_core.SHM_DIR)


def _is_segment(path: str) -> bool:
    """Whether ``path`` is a regular file that starts with the segment magic (never blocks)."""
    from shmtf.segment import HEADER_MAGIC

    flags = os.O_RDONLY | os.O_NONBLOCK | os.O_NOFOLLOW | os.O_NOCTTY | os.O_CLOEXEC
    try:
        fd = os.open(path, flags)
    except OSError:
        return False
    try:
        st = os.fstat(fd)
        return stat.S_ISREG(st.st_mode) and os.pread(fd, len(HEADER_MAGIC), 0) == HEADER_MAGIC
    except OSError:
        return False
    finally:
        os.close(fd)


def visible_segments(shm_dir: str | None = None) -> list[str]:
    """Names (``/name``) of the shmtf segments this process sees, sorted; fallbacks left out.

    Half-made incarnations (``<name>.creating-...``) are left out too; only regular files that
    begin with the segment magic count, and at most a few thousand entries are looked at.
    """
    from shmtf.segment import _CREATING

    where = _shm_dir() if shm_dir is None else shm_dir
    names: list[str] = []
    try:
        with os.scandir(where) as entries:
            for count, entry in enumerate(entries):
                if count >= _SCANNED:
                    break
                name = "/" + entry.name
                if _CREATING in name or name.startswith(FALLBACK_PREFIX):
                    continue
                if entry.is_file(follow_symlinks=False) and _is_segment(entry.path):
                    names.append(name)
    except OSError:
        return []
    return sorted(names)


_listing_lock = threading.Lock()
_listing: dict[str, tuple[float, list[str]]] = {}  # "": (when, names) of the last scan


def _recent_segments() -> list[str]:
    """:func:`visible_segments` of ``/dev/shm``, at most a second old."""
    now = time.monotonic()
    with _listing_lock:
        last = _listing.get("")
        if last is not None and now - last[0] < _LISTING_TTL_S:
            return last[1]
    names = visible_segments()
    with _listing_lock:
        _listing[""] = (now, names)
    return names


# ---------------------------------------------------------------- the messages


def _quoted(names: Sequence[str]) -> str:
    shown = ", ".join(repr(n) for n in names[:_LISTED])
    more = len(names) - _LISTED
    return shown + (f" and {more} more" if more > 0 else "")


def _explain(full: str) -> tuple[str, str, str]:
    """(the cause, a detail or "", what to do) for a segment ``full`` this process does not find."""
    others = [n for n in _recent_segments() if n != full]
    if others:
        listed = (
            f"shmtf segments here: {_quoted(others)} "
            "(is ROS_DOMAIN_ID or SHMTF_SEGMENT the writer's?)"
        )
        return "the shmtf writer is not running", "", f"{START_HINT}; {listed}"
    evidence = container_evidence()
    if evidence:
        return (
            "the shmtf writer is not running, or its segment is not visible here",
            f"this process runs in a container ({', '.join(evidence)}) and sees no shmtf "
            "segment in its /dev/shm",
            f"{SHARE_HINT}; or start a writer in this container (`shmtf-writer`)",
        )
    return "the shmtf writer is not running", "", START_HINT


def not_found_message(full: str) -> str:
    """``SegmentNotFoundError``'s text for segment ``full``: why it is missing, what to do."""
    cause, detail, todo = _explain(full)
    return f"no shmtf segment {full!r}: {cause}" + (f": {detail}" if detail else "") + f" ({todo})"


def not_running_note(full: str) -> str:
    """What a Buffer with no segment adds to tf2's message about a frame it has not seen."""
    cause, detail, todo = _explain(full)
    return f"({cause}: no segment {full!r} yet" + (f"; {detail}" if detail else "") + f"; {todo})"


# ---------------------------------------------------------------- the writer's pid


def describe_writer_pid(header_pid: int, holder: int | None, alive: bool) -> str:
    """The writer's pid for a person, true in this process's pid namespace.

    ``header_pid`` is what the writer wrote (its pid in its own pid namespace), ``holder`` what
    :func:`shmtf.segment.writer_pid_here` found, ``alive`` whether its heartbeat is fresh.
    """
    if holder is None or holder == header_pid:
        return f"pid {header_pid}"
    if holder > 0:
        return f"pid {holder} ({header_pid} in its own pid namespace)"
    if alive:
        return f"in another pid namespace (pid {header_pid} there)"
    return f"pid {header_pid} (in its own pid namespace; not seen here)"
