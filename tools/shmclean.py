"""Leave nothing in /dev/shm: Fast DDS's shared-memory files that no live process uses.

Fast DDS's shared-memory transport (on by default, and the one rmw_fastrtps picks with
``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``) keeps files in /dev/shm: a segment per participant
(``fastrtps_<16 hex>`` with its ``_el`` lock file), and port queues (``fastrtps_port<N>``, their
``_el``/``_sl`` lock files and ``sem.fastrtps_port<N>_mutex``). A process that exits cleanly
removes most of its own; one that is killed leaves them all, and even clean exits leave port
files behind. ``FASTDDS_BUILTIN_TRANSPORTS=UDPv4`` would avoid them, but rmw_fastrtps (Jazzy)
overrides the transports in LOCALHOST mode, so the variable has no effect there (checked with
Fast DDS 2.14: the participants still map /dev/shm/fastrtps_* files).

So the tests, the demo and the benchmarks clean up after their children instead:
:func:`remove_unused` deletes every Fast DDS file that no live process has open or mapped
(``/proc/<pid>/fd`` and ``/proc/<pid>/maps``) and whose lock file, if any, nobody holds: the
rule of ``fastdds shm clean``, plus the port files that tool leaves (those without a lock
file). A file in use by anyone, including other users' nodes, is never touched. Files younger
than ``min_age_s`` are left alone, as one may be a file another process is just creating.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import time

__all__ = ["SHM_DIR", "fastdds_files", "in_use", "remove_unused"]

SHM_DIR = "/dev/shm"
_PREFIXES = ("fastrtps_", "sem.fastrtps_")


def fastdds_files(shm_dir: str = SHM_DIR) -> set[str]:
    """Names of Fast DDS's files in ``shm_dir``."""
    try:
        return {f for f in os.listdir(shm_dir) if f.startswith(_PREFIXES)}
    except OSError:
        return set()


def in_use(shm_dir: str = SHM_DIR) -> set[str]:
    """Names of files in ``shm_dir`` that some live process has open or mapped."""
    used: set[str] = set()
    prefix = shm_dir.rstrip("/") + "/"
    for pid in os.listdir("/proc"):
        if not pid.isdigit():
            continue
        with contextlib.suppress(OSError), open(f"/proc/{pid}/maps") as f:
            for line in f:
                at = line.find(prefix)
                if at >= 0:
                    used.add(line[at + len(prefix) :].rstrip("\n").split(" (deleted)")[0])
        with contextlib.suppress(OSError):
            for fd in os.listdir(f"/proc/{pid}/fd"):
                with contextlib.suppress(OSError):
                    target = os.readlink(f"/proc/{pid}/fd/{fd}")
                    if target.startswith(prefix):
                        used.add(target[len(prefix) :])
    return used


def _locked(path: str) -> bool:
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        return True
    finally:
        os.close(fd)
    return False


def _group(name: str) -> str:
    """The resource a file belongs to: ``fastrtps_x_el`` and ``sem.fastrtps_x_mutex`` -> x."""
    base = name.removeprefix("sem.").removeprefix("fastrtps_")
    for suffix in ("_el", "_sl", "_mutex"):
        base = base.removesuffix(suffix)
    return base


def remove_unused(shm_dir: str = SHM_DIR, min_age_s: float = 1.0) -> list[str]:
    """Delete Fast DDS's files that nobody uses (see the module docstring); return their names.

    A resource (a segment or a port, with its lock and mutex files) goes as a whole, and only
    when none of its files is open, mapped or locked by anyone.
    """
    files = fastdds_files(shm_dir)
    if not files:
        return []
    used = in_use(shm_dir)
    groups: dict[str, list[str]] = {}
    for name in files:
        groups.setdefault(_group(name), []).append(name)
    now = time.time()
    removed: list[str] = []
    for members in groups.values():
        paths = [os.path.join(shm_dir, m) for m in members]
        if any(m in used for m in members):
            continue
        try:
            if any(now - os.stat(p).st_ctime < min_age_s for p in paths):
                continue
        except OSError:
            continue
        if any(_locked(p) for p in paths if p.endswith(("_el", "_sl"))):
            continue
        for m, p in zip(members, paths, strict=True):
            with contextlib.suppress(FileNotFoundError):
                os.unlink(p)
                removed.append(m)
    return sorted(removed)
