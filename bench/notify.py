"""Store-to-wake: how soon a waiting reader sees a store, futex wait vs polling every ms.

Run from the repository root::

    .venv/bin/python bench/notify.py            # ~1 min: results/notify.{json,md}
    .venv/bin/python bench/notify.py --quick    # ~20 s: results/notify-quick.*

Three processes, side by side in one run: a writer (``TransformStore``) that stores one
transform ``map -> base`` at random intervals (1 to 3 ms), stamping each with
``CLOCK_MONOTONIC`` just before the store call; and two readers of the same segment (read-only
mappings), each looping "wait for the segment to change, take the time, look the newest
transform up": one waits with ``_core.Reader.wait_notify`` (FUTEX_WAIT on the header's notify
word, what Buffer waits now do), the other polls the word every millisecond (what they did
before). Store-to-wake is the reader's wake time minus the stamp of the newest transform it
then finds. Then the writer stops for ``--idle`` seconds and each reader's CPU time while
waiting for a change that does not come is measured.
"""

from __future__ import annotations

import argparse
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


def _writer(name: str, n: int, ready: Any, go: Any, done: Any) -> None:
    from shmtf.writer import TransformStore

    store = TransformStore.create(name, max_frames=4, ring_capacity=64, name_capacity=16,
                                  heartbeat_hz=20)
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


def _reader(name: str, mode: str, n: int, idle_s: float, out: Any, started: Any) -> None:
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


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--stores", type=int, default=None, help="default 10000 (quick 2000)")
    parser.add_argument("--idle", type=float, default=None, help="seconds (default 10, quick 4)")
    args = parser.parse_args()
    n = args.stores or (2000 if args.quick else 10000)
    idle = args.idle or (4.0 if args.quick else 10.0)
    meta = h.metadata(sys.argv)
    name = f"/shmtf_notify_{os.getpid()}"
    ctx = mp.get_context("spawn")
    ready, go, done = ctx.Event(), ctx.Event(), ctx.Event()
    out = ctx.Queue()
    w = ctx.Process(target=_writer, args=(name, n, ready, go, done), daemon=True)
    w.start()
    try:
        ready.wait(60)
        started = [ctx.Event(), ctx.Event()]
        readers = [ctx.Process(target=_reader, args=(name, mode, n - 50, idle, out, ev),
                               daemon=True) for mode, ev in zip(("futex", "poll"), started,
                                                                strict=True)]
        for r in readers:
            r.start()
        for ev in started:
            ev.wait(60)
        go.set()
        res = [out.get(timeout=600) for _ in readers]
        for r in readers:
            r.join(10)
    finally:
        w.terminate()
        w.join(5)
        from shmtf.segment import unlink_segment

        unlink_segment(name)
    h.finish(meta)
    by = {r["mode"]: r for r in res}
    rows, summary = [], {}
    for mode in ("futex", "poll"):
        lat = by[mode]["latencies_ns"]
        summary[mode] = {q: _pct(lat, q) for q in (50, 90, 99, 99.9)}
        summary[mode]["max"] = max(lat) / 1e3
        summary[mode]["idle_cpu_pct"] = by[mode]["idle_cpu_pct"]
        rows.append([
            {"futex": "FUTEX_WAIT on the notify word", "poll": "poll every 1 ms"}[mode],
            len(lat), *(f"{summary[mode][q]:.1f}" for q in (50, 90, 99, 99.9)),
            f"{summary[mode]['max']:.0f}", f"{by[mode]['idle_cpu_pct']:.3f}",
        ])
    ratio = summary["poll"][99] / max(summary["futex"][99], 1e-9)
    md = "\n\n".join([
        f"# Store-to-wake{' (quick)' if args.quick else ''}",
        f"{meta['date']}, {meta['machine']}, commit {meta['commit']}. " + h.load_line(meta),
        h.md_table(["reader waits by", "wakes", "p50 µs", "p90 µs", "p99 µs", "p99.9 µs",
                    "max µs", "idle CPU %"], rows),
        f"p99 store-to-wake: futex {summary['futex'][99]:.1f} µs (target ≤ 50 µs: "
        f"{'met' if summary['futex'][99] <= 50 else 'MISSED'}), polling "
        f"{summary['poll'][99]:.1f} µs, {ratio:.0f}x. A reader waiting for data that does not "
        f"come: {summary['futex']['idle_cpu_pct']:.3f} % of a core with the futex (a wake-up "
        f"per 50 ms), {summary['poll']['idle_cpu_pct']:.2f} % polling.",
        "The writer stamps each transform with CLOCK_MONOTONIC just before its store call; the "
        "reader takes CLOCK_MONOTONIC as soon as its wait returns and then looks the newest "
        "transform up, so the figure is store call + wake + return to Python. Both readers "
        "see the same stores. The machine is shared (load above).",
    ])
    h.publish("notify-quick" if args.quick else "notify",
              {"meta": meta, "summary": summary,
               "stores": n, "idle_s": idle}, md)
    print(json.dumps(summary))
    return 0


if __name__ == "__main__":
    sys.exit(main())
