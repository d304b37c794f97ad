"""What the process benchmarks (fanout, ingest, latency) share: metadata, results, machine load.

Results go to ``bench/results/<name>.json`` and ``<name>.md``. Every result records the load
average before and after the run, and every measurement window records how much CPU the rest
of the machine (processes that are not the benchmark's) used meanwhile, from ``/proc/stat``,
because the machine is shared and a busy neighbour changes the figures, and how much CPU time
the hypervisor stole from this virtual machine (``steal``).
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import json
import os
import platform
import subprocess
import sys
import time
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

from shmtf.tools import procs

from shmtf.segment import unlink_segment

HERE = Path(__file__).resolve().parent
RESULTS = HERE / "results"
REPO = HERE.parent


def metadata(argv: Sequence[str]) -> dict[str, Any]:
    """Date, machine, versions and the load average before the run."""
    try:
        commit = subprocess.run(
            ["git", "-C", str(REPO), "rev-parse", "--short", "HEAD"],
            capture_output=True,
            text=True,
            check=False,
        ).stdout.strip()
        dirty = bool(
            subprocess.run(
                [
                    "git",
                    "-C",
                    str(REPO),
                    "status",
                    "--porcelain",
                    "--",
                    "shmtf",
                    "writer",
                    "reader",
                    "tools",
                    "bench",
                ],
                capture_output=True,
                text=True,
                check=False,
            ).stdout.strip()
        )
    except OSError:
        commit, dirty = "unknown", False
    model = "unknown CPU"
    with contextlib.suppress(OSError), open("/proc/cpuinfo") as f:
        for line in f:
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    return {
        "date": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "command": " ".join(["python", *argv]),
        "machine": f"{platform.machine()}, {os.cpu_count()} CPUs, {model}",
        "python": platform.python_version(),
        "commit": commit + ("+dirty" if dirty else ""),
        "loadavg_before": list(os.getloadavg()),
    }


def finish(meta: dict[str, Any]) -> None:
    """Record the load average after the run and the run's wall time."""
    meta["loadavg_after"] = list(os.getloadavg())


def load_line(meta: dict[str, Any]) -> str:
    """One sentence with the load averages, for the Markdown."""
    b, a = meta["loadavg_before"], meta.get("loadavg_after", meta["loadavg_before"])
    return (
        f"Load average (1, 5, 15 min) before: {b[0]:.2f}, {b[1]:.2f}, {b[2]:.2f}; after: "
        f"{a[0]:.2f}, {a[1]:.2f}, {a[2]:.2f} (the run's own processes count in 'after')."
    )


def write(name: str, data: dict[str, Any], markdown: str) -> tuple[Path, Path]:
    """Write ``results/<name>.json`` and ``results/<name>.md``; return their paths."""
    RESULTS.mkdir(exist_ok=True)
    js, md = RESULTS / f"{name}.json", RESULTS / f"{name}.md"
    js.write_text(json.dumps(data, indent=2) + "\n")
    md.write_text(markdown.rstrip() + "\n")
    return js, md


def publish(name: str, data: dict[str, Any], markdown: str) -> None:
    """:func:`write` the results, then print the Markdown and where both went."""
    js, md = write(name, data, markdown)
    print(markdown)
    print(f"wrote {js} and {md}")


def spin_until_stopped(node: Any) -> int:
    """Spin a role process's rclpy node until Ctrl-C or shutdown, then tear it down; 0."""
    import rclpy
    from rclpy.executors import ExternalShutdownException

    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


def md_table(headers: Sequence[str], rows: Sequence[Sequence[object]]) -> str:
    """A Markdown table; numbers right-aligned."""
    out = [
        "| " + " | ".join(headers) + " |",
        "|" + "|".join("---:" if i else "---" for i in range(len(headers))) + "|",
    ]
    out += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
    return "\n".join(out)


def wait_for_quiet(max_load: float, max_wait_s: float) -> float:
    """Wait (up to ``max_wait_s``) until the 1-minute load average is below ``max_load``."""
    deadline = time.monotonic() + max_wait_s
    while os.getloadavg()[0] > max_load and time.monotonic() < deadline:
        print(
            f"waiting for the machine to quieten: 1-min load {os.getloadavg()[0]:.2f} > {max_load}",
            flush=True,
        )
        time.sleep(15)
    return os.getloadavg()[0]


# --------------------------------------------------------------------------- CPU accounting


def machine_ticks() -> tuple[int, int]:
    """``(busy, steal)`` CPU ticks of the whole machine so far, from ``/proc/stat``.

    busy: user, nice, system, irq, softirq (what this machine's processes and kernel ran);
    steal: time the hypervisor gave our virtual CPUs to someone else.
    """
    with open("/proc/stat") as f:
        fields = [int(x) for x in f.readline().split()[1:]]
    # user nice system idle iowait irq softirq steal guest guest_nice; guest is inside user
    user, nice, system, _idle, _iowait, irq, softirq, steal = fields[:8]
    return user + nice + system + irq + softirq, steal


def self_ticks() -> int:
    """CPU ticks of this process (the harness) so far."""
    t = os.times()
    return round((t.user + t.system) * procs.CLK_TCK)


class Window:
    """CPU, memory and threads of some processes over a measurement window.

    ``start()`` and ``stop()`` sample ``/proc`` for each pid; ``stop()`` also computes how much
    of the machine the other processes (not in ``pids``, not this harness) used meanwhile, and
    how much the hypervisor stole (``steal_pct``), both in % of one core.
    """

    def __init__(self, pids: dict[str, int]) -> None:
        self.pids = pids
        self.before: dict[str, procs.ProcSample] = {}
        self.after: dict[str, procs.ProcSample] = {}
        self.seconds = 0.0
        self.others_pct = 0.0
        self.steal_pct = 0.0

    def start(self) -> None:
        self._t0 = time.monotonic()
        (self._busy0, self._steal0), self._self0 = machine_ticks(), self_ticks()
        self.before = {k: procs.sample(p) for k, p in self.pids.items()}

    def stop(self) -> None:
        self.after = {k: procs.sample(p) for k, p in self.pids.items()}
        (busy, steal), me = machine_ticks(), self_ticks()
        self.seconds = time.monotonic() - self._t0
        ours = sum(self.after[k].cpu_ticks - self.before[k].cpu_ticks for k in self.pids)
        others = (busy - self._busy0) - ours - (me - self._self0)
        self.others_pct = max(0.0, 100.0 * others / procs.CLK_TCK / self.seconds)
        self.steal_pct = 100.0 * (steal - self._steal0) / procs.CLK_TCK / self.seconds

    def cpu_pct(self, key: str) -> float:
        """Percent of one core used by ``key`` over the window."""
        ticks = self.after[key].cpu_ticks - self.before[key].cpu_ticks
        return 100.0 * ticks / procs.CLK_TCK / self.seconds


@contextlib.contextmanager
def cleanup(children: list[procs.Child], segments: list[str]) -> Iterator[None]:
    """Stop every child and unlink every segment on the way out, whatever happened."""
    try:
        yield
    finally:
        left = procs.stop_all(children)
        for seg in segments:
            unlink_segment(seg)
        if left:
            print(f"WARNING: processes left running: {left}", file=sys.stderr, flush=True)


def child(
    name: str, cmd: Sequence[str], env: dict[str, str], *, verbose: bool = False
) -> procs.Child:
    """A :class:`procs.Child` whose stray output is echoed with ``verbose``."""
    echo = (lambda n, line: print(f"  [{n}] {line}", flush=True)) if verbose else None
    return procs.Child(name, list(cmd), env, echo)


def py(*args: str) -> list[str]:
    """A command line running this venv's python."""
    return [sys.executable, *args]
