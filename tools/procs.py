"""Child processes for the demo and the benchmarks: ROS environment, process groups, ``/proc``.

Every child is started in a session (and process group) of its own, so that a Ctrl-C in the
terminal reaches only the parent, and the parent can stop a child and everything it started with
one ``killpg``. :func:`stop_all` stops children politely (SIGINT), then firmly (SIGTERM,
SIGKILL) and reports any process that is still there.
"""

from __future__ import annotations

import contextlib
import json
import os
import queue
import random
import secrets
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from typing import IO, TYPE_CHECKING, Any

if TYPE_CHECKING:
    from collections.abc import Callable, Iterable, Sequence

__all__ = [
    "CLK_TCK",
    "Child",
    "ProcSample",
    "leftover_pids",
    "random_domain",
    "ros_env",
    "sample",
    "stop_all",
    "unique_segment",
    "wait_for_segment",
    "writer_command",
]

CLK_TCK = os.sysconf("SC_CLK_TCK")
"""Clock ticks per second of ``utime``/``stime`` in ``/proc/<pid>/stat`` (100 on Linux)."""


def random_domain() -> int:
    """A ROS_DOMAIN_ID in 150..232: high enough to meet nobody, low enough for Fast DDS's ports."""
    return random.randint(150, 232)


def unique_segment(tag: str) -> str:
    """A segment name nobody else uses: ``/shmtf_<tag>_<pid>_<random>``."""
    return f"/shmtf_{tag}_{os.getpid()}_{secrets.token_hex(3)}"


def ros_env(
    domain: int, segment: str | None = None, base: dict[str, str] | None = None
) -> dict[str, str]:
    """The environment for a child: this one's, on ``domain``, discovery kept on this host.

    Args:
        domain: ``ROS_DOMAIN_ID``.
        segment: exported as ``SHMTF_SEGMENT`` when given.
        base: environment to start from (default ``os.environ``).
    """
    env = dict(os.environ if base is None else base)
    env["ROS_DOMAIN_ID"] = str(domain)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env.setdefault("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
    env["PYTHONUNBUFFERED"] = "1"
    if segment is not None:
        env["SHMTF_SEGMENT"] = segment
    return env


def writer_command(segment: str, **params: object) -> list[str]:
    """The command line of a real ``shmtf-writer`` on ``segment``, with ROS parameters.

    Booleans are written ``true``/``false``, as ROS parameters want them.
    """
    cmd = [sys.executable, "-m", "shmtf.writer.main", "--ros-args", "-p", f"segment:={segment}"]
    for key, value in params.items():
        text = str(value).lower() if isinstance(value, bool) else str(value)
        cmd += ["-p", f"{key}:={text}"]
    return cmd


def wait_for_segment(writer: Child, segment: str, timeout_s: float) -> None:
    """Wait until ``writer`` has created ``segment``.

    Raises:
        RuntimeError: the writer exited first (the message ends with its last output), or
            ``timeout_s`` passed.
    """
    from shmtf.segment import segment_exists

    deadline = time.monotonic() + timeout_s
    while not segment_exists(segment):
        if not writer.alive():
            raise RuntimeError(writer.why("exited before creating the segment"))
        if time.monotonic() > deadline:
            raise RuntimeError(f"{writer.name} did not create {segment} in {timeout_s:.0f} s")
        time.sleep(0.05)


@dataclass
class Child:
    """A child process in its own session, its output read line by line on threads.

    Lines of stdout that are JSON objects with an ``event`` key go to :attr:`events`; other lines,
    and stderr, go to ``echo`` (if given) and are kept in :attr:`lines` (the last 200).
    """

    name: str
    cmd: Sequence[str]
    env: dict[str, str]
    echo: Callable[[str, str], None] | None = None
    proc: subprocess.Popen[str] | None = None
    events: queue.Queue[dict[str, Any]] = field(default_factory=queue.Queue)
    lines: list[str] = field(default_factory=list)
    started_at: float = 0.0

    def start(self) -> Child:
        """Spawn the process; return ``self``."""
        self.started_at = time.monotonic()
        self.proc = subprocess.Popen(
            list(self.cmd), env=self.env, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
            stderr=subprocess.PIPE, text=True, start_new_session=True,
        )
        assert self.proc.stdout is not None
        assert self.proc.stderr is not None
        for stream, parse in ((self.proc.stdout, True), (self.proc.stderr, False)):
            threading.Thread(target=self._read, args=(stream, parse), daemon=True,
                             name=f"{self.name}-reader").start()
        return self

    def _read(self, stream: IO[str], parse: bool) -> None:
        for raw in stream:
            line = raw.rstrip("\n")
            if parse and line.startswith("{"):
                with contextlib.suppress(json.JSONDecodeError):
                    event = json.loads(line)
                    if isinstance(event, dict) and "event" in event:
                        event["at_s"] = time.monotonic() - self.started_at
                        self.events.put(event)
                        continue
            self.lines.append(line)
            del self.lines[:-200]
            if self.echo is not None:
                self.echo(self.name, line)

    @property
    def pid(self) -> int:
        """The child's pid (also its process group and session id)."""
        assert self.proc is not None
        return self.proc.pid

    def alive(self) -> bool:
        """Whether the child has not exited yet."""
        return self.proc is not None and self.proc.poll() is None

    def wait_event(self, name: str, timeout_s: float) -> dict[str, Any]:
        """The child's next event called ``name``; earlier events of other names are dropped.

        Raises:
            RuntimeError: the child exited first, or ``timeout_s`` passed; the message ends
                with the child's last lines of output.
        """
        deadline = time.monotonic() + timeout_s
        while True:
            left = deadline - time.monotonic()
            try:
                event = self.events.get(timeout=max(0.0, min(left, 0.2)))
            except queue.Empty:
                if not self.alive() and self.events.empty():
                    code = self.proc.returncode if self.proc else "?"
                    raise RuntimeError(self.why(f"exited ({code}) before {name!r}")) from None
                if left <= 0:
                    raise RuntimeError(self.why(f"no {name!r} within {timeout_s:.0f} s")) from None
                continue
            if event["event"] == name:
                return event

    def why(self, what: str) -> str:
        """``what`` happened to this child, followed by its last lines of output."""
        tail = "\n".join(f"    {line}" for line in self.lines[-15:])
        return f"{self.name} {what}" + (f"; its last output:\n{tail}" if tail else "")

    def signal(self, sig: int) -> None:
        """Send ``sig`` to the child's whole process group (nothing if it is gone)."""
        if self.proc is not None:
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.killpg(self.pid, sig)


def _group_pids(pgid: int) -> list[int]:
    """Pids of live processes (zombies excepted) in process group ``pgid``."""
    out = []
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/stat") as f:
                stat = f.read()
        except OSError:
            continue
        fields = stat[stat.rindex(")") + 2:].split()
        if fields[0] != "Z" and int(fields[2]) == pgid:
            out.append(int(entry))
    return out


def leftover_pids(children: Iterable[Child]) -> list[int]:
    """Pids still alive in the process groups of ``children``."""
    return sorted(p for c in children if c.proc is not None for p in _group_pids(c.pid))


def stop_all(children: Sequence[Child], grace_s: float = 5.0) -> list[int]:
    """Stop every child and everything in its process group; return pids that would not go.

    SIGINT first (a ROS node shuts down cleanly), SIGTERM after ``grace_s``, SIGKILL after
    another two seconds. Children are reaped, so none is left a zombie, and then the Fast DDS
    files in /dev/shm that no live process uses any more are removed
    (:func:`shmtf.tools.shmclean.remove_unused`), so that a killed child leaves nothing there.
    """
    started = [c for c in children if c.proc is not None]
    for sig, wait_s in ((signal.SIGINT, grace_s), (signal.SIGTERM, 2.0), (signal.SIGKILL, 2.0)):
        live = [c for c in started if _group_pids(c.pid)]
        if not live:
            break
        for c in live:
            c.signal(sig)
        deadline = time.monotonic() + wait_s
        while time.monotonic() < deadline and any(_group_pids(c.pid) for c in live):
            for c in live:
                assert c.proc is not None
                c.proc.poll()
            time.sleep(0.02)
    for c in started:
        assert c.proc is not None
        with contextlib.suppress(subprocess.TimeoutExpired):
            c.proc.wait(timeout=1.0)
    left = leftover_pids(started)
    if started:
        from shmtf.tools.shmclean import remove_unused

        remove_unused(min_age_s=0.5)
    return left


# --------------------------------------------------------------------------- /proc accounting


@dataclass(frozen=True)
class ProcSample:
    """What ``/proc`` says of one process at one moment.

    ``cpu_ticks`` is ``utime + stime`` of the whole process (every thread, dead ones included) in
    :data:`CLK_TCK` ticks. ``rss_kb`` is VmRSS, of which ``shmem_kb`` (RssShmem) are shared
    memory pages, the shmtf segment's among them, counted again in every process that maps
    them; ``pss_kb`` is the proportional set size (shared pages divided among their users), so
    summing it over processes counts each page once.
    """

    pid: int
    cpu_ticks: int
    rss_kb: int
    shmem_kb: int
    pss_kb: int
    threads: int


def sample(pid: int) -> ProcSample:
    """Read ``/proc/<pid>/{stat,status,smaps_rollup}``.

    Raises:
        OSError: the process is gone.
    """
    with open(f"/proc/{pid}/stat") as f:
        stat = f.read()
    fields = stat[stat.rindex(")") + 2:].split()
    ticks = int(fields[11]) + int(fields[12])  # fields 14 and 15 of proc(5): utime, stime
    status: dict[str, str] = {}
    with open(f"/proc/{pid}/status") as f:
        for line in f:
            key, _, value = line.partition(":")
            status[key] = value.strip()
    pss = 0
    with contextlib.suppress(OSError), open(f"/proc/{pid}/smaps_rollup") as f:
        for line in f:
            if line.startswith("Pss:"):
                pss = int(line.split()[1])
    return ProcSample(pid, ticks, int(status.get("VmRSS", "0 kB").split()[0]),
                      int(status.get("RssShmem", "0 kB").split()[0]), pss, int(status["Threads"]))
