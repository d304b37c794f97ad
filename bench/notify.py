"""Store-to-wake: how soon a waiting reader sees a store, futex wait vs polling every ms.

Run from the repository root::

    .venv/bin/python bench/notify.py            # ~1 min: results/notify.{json,md}
    .venv/bin/python bench/notify.py --quick    # ~20 s: results/notify-quick.*

A writer (``TransformStore``) stores one transform ``map -> base`` at random intervals (1 to
3 ms), stamping each with ``CLOCK_MONOTONIC`` just before the store call; a reader of the same
segment (a read-only mapping) loops "wait for the segment to change, take the time, look the
newest transform up". Store-to-wake is the reader's wake time minus the stamp of the newest
transform it then finds. Four readers, each with the writer in a run of its own, in turns
(so that none competes with another for this machine's two cores), all in one invocation:

- ``lookup``: what a node does, ``Buffer.lookup(map, base, t, timeout=1 s)`` for the stamp
  ``t`` the writer stores next (the writer stores stamps 1 ms apart and puts its
  ``CLOCK_MONOTONIC`` just before the store call in the translation's x): store-to-answer,
  the whole waiting path of a lookup (a call that finds its stamp already stored did not wait
  and is left out, counted as ``late``);
- ``futex``: ``_core.Reader.wait_notify`` (FUTEX_WAIT on the header's notify word, what Buffer
  waits do);
- ``poll``: polling the word every millisecond (what they did before);
- ``cfloor``: no shmtf and no Python, the machine's floor for waking another process (the
  targets are judged against it): ``bench/futex_floor.c``, built here with the system's C
  compiler, a writer that puts the stamp in a plain shared page and FUTEX_WAKEs a word there
  and a forked reader that FUTEX_WAITs on it. What the floor takes is the kernel's and the
  hypervisor's wake-up of an idle process;
- ``floor``: the same pair driven from Python through ctypes, as the shmtf pairs are: what
  Python's own wake-up adds, apart from shmtf.

Then the writer stops for ``--idle`` seconds and the reader's CPU time while waiting for a
change that does not come is measured (futex and poll).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import multiprocessing as mp
import os
import random
import sys
import time
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
if str(HERE) not in sys.path:
    sys.path.insert(0, str(HERE))

import _harness as h  # noqa: E402

IDENTITY = (0.0, 0.0, 0.0, 1.0)
FUTEX_WAIT, FUTEX_WAKE = 0, 1
SYS_FUTEX = {"x86_64": 202, "aarch64": 98}.get(os.uname().machine, 202)


def _futex() -> Any:
    """libc's syscall(), for FUTEX_WAIT/FUTEX_WAKE on a shared (non-private) word."""
    import ctypes

    libc = ctypes.CDLL(None, use_errno=True)
    libc.syscall.restype = ctypes.c_long
    return libc.syscall


class _Page:
    """The floor's shared page: a u32 futex word at 0 and a u64 stamp at 8."""

    def __init__(self, name: str, create: bool) -> None:
        import ctypes
        import mmap

        import posix_ipc

        flags = posix_ipc.O_CREX if create else 0
        self.shm = posix_ipc.SharedMemory(name, flags, size=4096 if create else 0)
        self.map = mmap.mmap(self.shm.fd, 4096)
        self.shm.close_fd()
        self.word = ctypes.c_uint32.from_buffer(self.map, 0)
        self.stamp = ctypes.c_uint64.from_buffer(self.map, 8)
        self.addr = ctypes.addressof(self.word)


def _floor_writer(name: str, n: int, ready: Any, go: Any, done: Any) -> None:
    import ctypes

    page = _Page(name, create=True)
    syscall = _futex()
    ready.set()
    go.wait()
    rng = random.Random(1)
    for _ in range(n):
        time.sleep(rng.uniform(0.001, 0.003))
        page.stamp.value = time.monotonic_ns()
        page.word.value = (page.word.value + 1) & 0xFFFFFFFF  # x86-64 and aarch64: in order enough
        syscall(SYS_FUTEX, ctypes.c_void_p(page.addr), FUTEX_WAKE, 2**31 - 1, None, None, 0)
    done.set()
    time.sleep(3600)


def _floor_reader(name: str, n: int, done: Any, out: Any, started: Any) -> None:
    import ctypes

    page = _Page(name, create=False)
    syscall = _futex()

    class Timespec(ctypes.Structure):
        _fields_ = [("tv_sec", ctypes.c_long), ("tv_nsec", ctypes.c_long)]

    timeout = Timespec(1, 0)
    lat: list[int] = []
    last = page.word.value
    started.set()
    while len(lat) < n:
        syscall(
            SYS_FUTEX, ctypes.c_void_p(page.addr), FUTEX_WAIT, last, ctypes.byref(timeout), None, 0
        )
        word = page.word.value
        if word == last:
            if done.is_set():
                break  # the writer has stopped: the stores this reader missed are not coming
            continue
        woke = time.monotonic_ns()
        last = word
        lat.append(woke - page.stamp.value)
    out.put({"mode": "floor", "latencies_ns": lat, "idle_cpu_pct": float("nan")})


def _writer(name: str, n: int, ready: Any, go: Any, done: Any) -> None:
    from shmtf.writer import TransformStore

    store = TransformStore.create(
        name, max_frames=4, ring_capacity=64, name_capacity=16, heartbeat_hz=20
    )
    store.set_transform("map", "base", 1, (0.0, 0.0, 0.0), IDENTITY)
    ready.set()
    go.wait()
    rng = random.Random(1)
    for _ in range(n):
        time.sleep(rng.uniform(0.001, 0.003))
        store.set_transform("map", "base", time.monotonic_ns(), (0.0, 0.0, 0.0), IDENTITY)
    done.set()
    go.clear()
    time.sleep(3600)  # hold the segment until terminated


STEP_NS = 1_000_000  # the lookup writer's stamps: one step per store


def _lookup_writer(name: str, n: int, ready: Any, go: Any, done: Any) -> None:
    from shmtf.writer import TransformStore

    store = TransformStore.create(
        name, max_frames=4, ring_capacity=64, name_capacity=16, heartbeat_hz=20
    )
    store.set_transform("map", "base", STEP_NS, (0.0, 0.0, 0.0), IDENTITY)
    ready.set()
    go.wait()
    rng = random.Random(1)
    for i in range(n):
        time.sleep(rng.uniform(0.001, 0.003))
        stamp = (i + 2) * STEP_NS
        store.set_transform("map", "base", stamp, (float(time.monotonic_ns()), 0.0, 0.0), IDENTITY)
    done.set()
    time.sleep(3600)


def _lookup_reader(name: str, n: int, idle_s: float, done: Any, out: Any, started: Any) -> None:
    """Buffer.lookup of the next stamp with a timeout, as a node waits for a transform."""
    import shmtf

    buf = shmtf.Buffer(name=name, timeout=5.0, require_writer=True)
    lat: list[int] = []
    late = 0
    stamp = 2 * STEP_NS
    started.set()
    while len(lat) + late < n:
        called = time.monotonic_ns()
        try:
            t = buf.lookup("map", "base", stamp, 1.0)
        except shmtf.TransformException:
            if done.is_set():
                break  # the writer has stopped
            raise
        answered = time.monotonic_ns()
        stored = int(t.translation[0])
        if stored < called:
            late += 1  # stored before the call: nothing to wait for
        else:
            lat.append(answered - stored)
        stamp += STEP_NS
    cpu0, t0 = time.process_time(), time.monotonic()
    with contextlib.suppress(shmtf.TransformException):  # a transform that does not come
        buf.lookup("map", "base", stamp + 10**12, idle_s)
    idle_cpu = (time.process_time() - cpu0) / (time.monotonic() - t0) * 100
    out.put({"mode": "lookup", "latencies_ns": lat, "idle_cpu_pct": idle_cpu, "late": late})
    buf.close()


def _reader(name: str, mode: str, n: int, idle_s: float, done: Any, out: Any, started: Any) -> None:
    from shmtf import _core
    from shmtf.segment import open_segment

    mapping = open_segment(name)
    reader = _core.Reader(mapping.map)
    lat: list[int] = []
    last = reader.notify_word()
    started.set()
    while len(lat) < n:
        if mode == "futex":
            word = reader.wait_notify(last, 1_000_000_000)
        else:
            time.sleep(0.001)
            word = reader.notify_word()
        if word == last:
            if done.is_set():
                break  # the writer has stopped: a poller that missed stores waits no longer
            continue
        woke = time.monotonic_ns()
        last = word
        lat.append(woke - int(reader.lookup("map", "base", 0).stamp_ns))
    # idle: nothing is stored any more; wait as a Buffer lookup with a timeout would
    done_wait = time.monotonic() + 5.0
    while time.monotonic() < done_wait and reader.wait_notify(last, 200_000_000) != last:
        last = reader.notify_word()  # let the writer's last stores go by
    cpu0, t0 = time.process_time(), time.monotonic()
    while time.monotonic() - t0 < idle_s:
        if mode == "futex":
            last = reader.wait_notify(last, 50_000_000)  # the Buffer's cap: 50 ms per wait
        else:
            time.sleep(0.001)
            last = reader.notify_word()
    idle_cpu = (time.process_time() - cpu0) / idle_s * 100
    out.put({"mode": mode, "latencies_ns": lat, "idle_cpu_pct": idle_cpu})
    reader.release()
    mapping.close()


def _pct(values: list[int], q: float) -> float:
    s = sorted(values)
    return s[min(len(s) - 1, int(q / 100 * len(s)))] / 1e3


def _run_c_floor(n: int) -> dict[str, Any]:
    """``bench/futex_floor.c``, built in a scratch directory and run: its reader's results."""
    import subprocess
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        exe = os.path.join(tmp, "futex_floor")
        cc = os.environ.get("CC", "cc")
        subprocess.run([cc, "-O2", "-std=c11", "-o", exe, str(HERE / "futex_floor.c")], check=True)
        done = subprocess.run(
            [exe, str(n)], capture_output=True, text=True, check=True, timeout=600
        )
    lat = [int(line) for line in done.stdout.split()]
    return {"mode": "cfloor", "latencies_ns": lat, "idle_cpu_pct": float("nan")}


def _run_pair(ctx: Any, mode: str, n: int, idle: float) -> dict[str, Any]:
    """One writer and one reader of ``mode``; the reader's results."""
    if mode == "cfloor":
        return _run_c_floor(n)
    name = f"/shmtf_notify_{os.getpid()}_{mode}"
    ready, go, done = ctx.Event(), ctx.Event(), ctx.Event()
    out = ctx.Queue()
    writer = {"floor": _floor_writer, "lookup": _lookup_writer}.get(mode, _writer)
    w = ctx.Process(target=writer, args=(name, n, ready, go, done), daemon=True)
    w.start()
    try:
        ready.wait(60)
        started = ctx.Event()
        target: Any
        if mode == "floor":
            target, args = _floor_reader, (name, n - 50, done, out, started)
        elif mode == "lookup":
            target, args = _lookup_reader, (name, n - 50, idle, done, out, started)
        else:
            target, args = _reader, (name, mode, n - 50, idle, done, out, started)
        r = ctx.Process(target=target, args=args, daemon=True)
        r.start()
        started.wait(60)
        go.set()
        res: dict[str, Any] = out.get(timeout=600)
        r.join(10)
    finally:
        w.terminate()
        w.join(5)
        if mode == "floor":
            import posix_ipc

            posix_ipc.unlink_shared_memory(name)
        else:
            from shmtf.segment import unlink_segment

            unlink_segment(name)
    return res


MODES = ("lookup", "cfloor", "floor", "futex", "poll")
LABELS = {
    "lookup": "shmtf: Buffer.lookup(timeout=) of the next stamp (store to answer)",
    "futex": "shmtf: FUTEX_WAIT on the notify word",
    "poll": "shmtf: poll every 1 ms",
    "cfloor": "floor: bare FUTEX_WAKE -> FUTEX_WAIT between two C processes, no shmtf",
    "floor": "the same bare futex pair driven from Python (ctypes), no shmtf",
}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--stores", type=int, default=None, help="default 10000 (quick 2000)")
    parser.add_argument("--idle", type=float, default=None, help="seconds (default 10, quick 4)")
    parser.add_argument(
        "--modes", default=",".join(MODES), help=f"comma-separated subset of {','.join(MODES)}"
    )
    args = parser.parse_args()
    n = args.stores or (2000 if args.quick else 10000)
    idle = args.idle or (4.0 if args.quick else 10.0)
    modes = [m for m in MODES if m in args.modes.split(",")]
    meta = h.metadata(sys.argv)
    ctx = mp.get_context("spawn")
    by = {mode: _run_pair(ctx, mode, n, idle) for mode in modes}
    h.finish(meta)
    rows, summary = [], {}
    for mode in modes:
        lat = by[mode]["latencies_ns"]
        summary[mode] = {q: _pct(lat, q) for q in (50, 90, 99, 99.9)}
        summary[mode]["max"] = max(lat) / 1e3
        summary[mode]["idle_cpu_pct"] = by[mode]["idle_cpu_pct"]
        rows.append(
            [
                LABELS[mode],
                len(lat),
                *(f"{summary[mode][q]:.1f}" for q in (50, 90, 99, 99.9)),
                f"{summary[mode]['max']:.0f}",
                "-" if mode in ("floor", "cfloor") else f"{by[mode]['idle_cpu_pct']:.3f}",
            ]
        )
    notes = []
    base = "cfloor" if "cfloor" in summary else "floor"  # the floor: two C processes
    if "lookup" in summary and base in summary:
        lk, fl = summary["lookup"], summary[base]
        p99_ratio, p50_over = lk[99] / max(fl[99], 1e-9), lk[50] - fl[50]
        summary["lookup_vs_floor"] = {"p99_ratio": p99_ratio, "p50_over_us": p50_over}
        ok = lambda met: "met" if met else "MISSED"  # noqa: E731
        notes.append(
            f"A lookup waiting for a future stamp, against the {'C ' if base == 'cfloor' else ''}"
            "floor in the same run: p99 "
            f"{lk[99]:.1f} µs = {p99_ratio:.2f}x the floor's {fl[99]:.1f} µs (target ≤ 1.5x: "
            f"{ok(p99_ratio <= 1.5)}); p50 {lk[50]:.1f} µs = floor {fl[50]:.1f} µs "
            f"{p50_over:+.1f} µs (target ≤ +25 µs: {ok(p50_over <= 25)}); waiting for a "
            f"transform that does not come: {lk['idle_cpu_pct']:.3f} % of a core (target ≤ 1 %: "
            f"{ok(lk['idle_cpu_pct'] <= 1.0)}). {by['lookup']['late']} calls found their stamp "
            "already stored (not counted)."
        )
    if "futex" in summary and "poll" in summary and base in summary:
        ratio = summary["poll"][99] / max(summary["futex"][99], 1e-9)
        over = {q: summary["futex"][q] / max(summary[base][q], 1e-9) for q in (50, 99)}
        notes.append(
            f"Bare wait on the notify word: p99 {summary['futex'][99]:.1f} µs, polling "
            f"{summary['poll'][99]:.1f} µs ({ratio:.0f}x); {over[50]:.2f}x the floor at p50, "
            f"{over[99]:.2f}x at p99. A reader waiting for data that does not come: "
            f"{summary['futex']['idle_cpu_pct']:.3f} % of a core with the futex (a wake-up per "
            f"50 ms), {summary['poll']['idle_cpu_pct']:.2f} % polling."
        )
    md = "\n\n".join(
        [
            f"# Store-to-wake{' (quick)' if args.quick else ''}",
            f"{meta['date']}, {meta['machine']}, commit {meta['commit']}. " + h.load_line(meta),
            h.md_table(
                [
                    "reader waits by",
                    "wakes",
                    "p50 µs",
                    "p90 µs",
                    "p99 µs",
                    "p99.9 µs",
                    "max µs",
                    "idle CPU %",
                ],
                rows,
            ),
            *notes,
            "The writer stamps each transform with CLOCK_MONOTONIC just before its store call; the "
            "futex and poll readers take CLOCK_MONOTONIC as soon as their wait returns, the lookup "
            "reader as soon as its lookup returns. Each reader ran with its own writer, one pair "
            "at a time, with the same store schedule; the floor's pair drives the futex from "
            "Python through ctypes, as the shmtf pairs are driven from Python.",
        ]
    )
    full = len(modes) == len(MODES)
    h.publish(
        ("notify-quick" if args.quick else "notify") + ("" if full else "-partial"),
        {"meta": meta, "summary": summary, "stores": n, "idle_s": idle, "modes": modes},
        md,
    )
    print(json.dumps(summary))
    return 0


if __name__ == "__main__":
    sys.exit(main())
