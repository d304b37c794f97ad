"""Diagnostics: what the writer's /diagnostics costs, at 1000 msg/s x 5 and on its own.

Run from the repository root::

    .venv/bin/python bench/diagnostics.py            # ~1.5 min
    .venv/bin/python bench/diagnostics.py --quick    # ~40 s

Two parts, side by side in one run:

1. **End to end over DDS**: two real ``shmtf-writer`` processes on segments of their own, one
   with ``diagnostics_hz:=1`` (the default) and one with ``diagnostics_hz:=0``, both taking the
   same ``/tf`` flood (simrobot, ``--rate`` msg/s x ``--per-msg`` transforms, one publisher)
   at the same time. Their CPU over the same window, from ``/proc/<pid>/stat``; the
   difference is what the diagnostics cost, plus the noise of two processes on a shared
   machine (``--rounds`` windows, the order of the writers' start swapped each round).
   The writers' main threads, where the executor (and so the diagnostics) runs, are measured
   on their own too, from ``/proc/<pid>/task/<pid>/stat``: DDS's receive threads, which carry
   the flood and most of the noise, are not in that figure.
2. **In process**, the cost of one publication measured exactly: a ``DiagnosticsPublisher`` on
   a segment with as many frames as the flood makes and on one that is full (512 frames), its
   ``publish()`` (read the segment lock-free, compute the five statuses, build and publish
   the ``DiagnosticArray``) called ``--calls`` times, timed with the thread's CPU clock. At
   ``diagnostics_hz`` publications a second that is the share of a core it costs, however
   loaded the machine is.

The target (issue #16): at most 0.2 % of a core at 1000 msg/s x 5. Writes
``bench/results/diagnostics.{json,md}`` (``--quick``: ``diagnostics-quick.*``).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
if str(HERE) not in sys.path:
    sys.path.insert(0, str(HERE))

import _harness as h  # noqa: E402
from shmtf.tools import procs  # noqa: E402

S = 1_000_000_000
READY_TIMEOUT_S = 60.0
TARGET_PCT = 0.2


# --------------------------------------------------------------------------- end to end


def main_thread_ticks(pid: int) -> int:
    """CPU ticks (user + system) of a process's main thread, where its executor runs."""
    with open(f"/proc/{pid}/task/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return int(fields[11]) + int(fields[12])  # utime, stime (fields 14 and 15 of stat(5))


def end_to_end(
    rate: float, per_msg: int, window_s: float, rounds: int, verbose: bool
) -> list[dict[str, Any]]:
    """Two writers (diagnostics on, off) under one flood; one row per round."""
    rows = []
    for r in range(rounds):
        domain = procs.random_domain()
        env = procs.ros_env(domain)
        order = [("on", 1.0), ("off", 0.0)] if r % 2 == 0 else [("off", 0.0), ("on", 1.0)]
        segments = {k: procs.unique_segment(f"diag_{k}") for k, _ in order}
        children: list[procs.Child] = []
        with h.cleanup(children, list(segments.values())):
            writers = {}
            for key, hz in order:
                w = h.child(
                    f"writer-{key}",
                    procs.writer_command(segments[key], diagnostics_hz=hz),
                    env,
                    verbose=verbose,
                )
                children.append(w.start())
                procs.wait_for_segment(w, segments[key], READY_TIMEOUT_S)
                writers[key] = w
            pub = h.child(
                "publisher",
                h.py(
                    "-m",
                    "shmtf.tools.simrobot",
                    "--rate",
                    str(rate),
                    "--per-msg",
                    str(per_msg),
                    "--no-robot",
                    "--name",
                    "diag_flood",
                    "--json",
                    "--tick",
                    "0.5",
                ),
                env,
                verbose=verbose,
            )
            children.append(pub.start())
            pub.wait_event("ready", READY_TIMEOUT_S)
            from shmtf.reader import snapshot

            deadline = time.monotonic() + READY_TIMEOUT_S
            while time.monotonic() < deadline and not all(
                int(snapshot(s).header["stored"]) > 0 for s in segments.values()
            ):
                time.sleep(0.1)
            time.sleep(2.0)
            stored0 = {k: int(snapshot(s).header["stored"]) for k, s in segments.items()}
            win = h.Window({**{f"writer-{k}": w.pid for k, w in writers.items()}, "pub": pub.pid})
            main0 = {k: main_thread_ticks(w.pid) for k, w in writers.items()}
            win.start()
            time.sleep(window_s)
            win.stop()
            main1 = {k: main_thread_ticks(w.pid) for k, w in writers.items()}
            stored1 = {k: int(snapshot(s).header["stored"]) for k, s in segments.items()}
        row = {
            "round": r,
            "started_first": order[0][0],
            "window_s": win.seconds,
            "cpu_on_pct": win.cpu_pct("writer-on"),
            "cpu_off_pct": win.cpu_pct("writer-off"),
            "stored_on_per_s": (stored1["on"] - stored0["on"]) / win.seconds,
            "stored_off_per_s": (stored1["off"] - stored0["off"]) / win.seconds,
            "publisher_cpu_pct": win.cpu_pct("pub"),
            "others_pct": win.others_pct,
            "steal_pct": win.steal_pct,
        }
        for key in ("on", "off"):
            ticks = main1[key] - main0[key]
            row[f"executor_{key}_pct"] = 100.0 * ticks / procs.CLK_TCK / win.seconds
        row["difference_pct"] = row["cpu_on_pct"] - row["cpu_off_pct"]
        row["executor_difference_pct"] = row["executor_on_pct"] - row["executor_off_pct"]
        print(
            f"round {r}: writer with diagnostics {row['cpu_on_pct']:.2f} %, without "
            f"{row['cpu_off_pct']:.2f} % (difference {row['difference_pct']:+.2f} points; "
            f"executor thread {row['executor_on_pct']:.2f} / {row['executor_off_pct']:.2f} %), "
            f"stored {row['stored_on_per_s'] / 1e3:.1f} / {row['stored_off_per_s'] / 1e3:.1f} "
            f"k/s, others {win.others_pct:.0f} %, steal {win.steal_pct:.0f} %",
            flush=True,
        )
        rows.append(row)
    return rows


# --------------------------------------------------------------------------- in process


def per_publication(frames: int, calls: int) -> dict[str, Any]:
    """CPU time of one ``DiagnosticsPublisher.publish()`` on a segment with ``frames`` frames."""
    import rclpy
    from rclpy.context import Context
    from shmtf.writer import TransformStore
    from shmtf.writer.diagnostics import DiagnosticsPublisher
    from shmtf.writer.view import SegmentView

    from shmtf.ingest.listener import StoreListener

    ctx = Context()
    rclpy.init(context=ctx, domain_id=procs.random_domain())
    segment = procs.unique_segment("diag_inproc")
    store = TransformStore.create(segment, heartbeat_hz=0)
    node = rclpy.create_node("shmtf_writer", context=ctx)
    listener = view = diag = None
    try:
        now = time.time_ns()
        for i in range(frames - 1):  # the root is a frame too
            parent = "map" if i == 0 else f"f{i - 1}"
            for k in range(10):
                store.set_transform(parent, f"f{i}", now + k * S // 100, (1.0, 0, 0), (0, 0, 0, 1))
        listener = StoreListener(node, store, thread=True)
        view = SegmentView(store)
        diag = DiagnosticsPublisher(node, view, listener, 1.0, False)
        for _ in range(10):
            diag.publish()  # warm up
        times = []
        for _ in range(calls):
            t0 = time.thread_time_ns()
            diag.publish()
            times.append(time.thread_time_ns() - t0)
        median_us = statistics.median(times) / 1e3
        return {
            "frames": int(store.header()["frame_count"]),
            "calls": calls,
            "median_us": median_us,
            "mean_us": statistics.fmean(times) / 1e3,
            "pct_of_core_at_1hz": median_us / 1e6 * 100.0,
        }
    finally:
        if diag is not None:
            diag.close()
        if view is not None:
            view.close()
        if listener is not None:
            listener.close()
        node.destroy_node()
        store.close()
        store.unlink()
        rclpy.try_shutdown(context=ctx)


# --------------------------------------------------------------------------- report


def markdown(
    meta: dict[str, Any], dds: list[dict[str, Any]], inproc: list[dict[str, Any]], args: Any
) -> str:
    diffs = [r["difference_pct"] for r in dds]
    exec_diffs = [r["executor_difference_pct"] for r in dds]
    lines = [
        "# The writer's /diagnostics: what it costs",
        "",
        f"{meta['date']}, {meta['machine']}, Python {meta['python']}, commit {meta['commit']}.",
        h.load_line(meta),
        "",
        f"## End to end: two writers under one flood of {args.rate:g} msg/s x {args.per_msg}",
        "",
        "Both writers take the same /tf at the same time; one publishes /diagnostics at 1 Hz,"
        " the other none. CPU in % of one core over each window.",
        "",
        h.md_table(
            [
                "round",
                "started first",
                "diagnostics 1 Hz",
                "diagnostics off",
                "difference",
                "executor thread on / off",
                "stored on / off (k/s)",
                "others",
                "steal",
            ],
            [
                [
                    r["round"],
                    r["started_first"],
                    f"{r['cpu_on_pct']:.2f} %",
                    f"{r['cpu_off_pct']:.2f} %",
                    f"{r['difference_pct']:+.2f}",
                    f"{r['executor_on_pct']:.2f} / {r['executor_off_pct']:.2f} %",
                    f"{r['stored_on_per_s'] / 1e3:.1f} / {r['stored_off_per_s'] / 1e3:.1f}",
                    f"{r['others_pct']:.0f} %",
                    f"{r['steal_pct']:.0f} %",
                ]
                for r in dds
            ],
        ),
        "",
        f"Mean difference, whole writer: {statistics.fmean(diffs):+.2f} points of a core; its "
        f"executor thread (where the diagnostics run; /tf is taken on Fast DDS's threads): "
        f"{statistics.fmean(exec_diffs):+.2f} points (target: at most {TARGET_PCT} %). Two "
        "processes on a shared 2-vCPU machine differ by a few tenths of a point for no reason "
        "of their own (ticks are 10 ms), so the exact cost of a publication is the next table's.",
        "",
        "## In process: one publication, timed on the thread's CPU clock",
        "",
        h.md_table(
            ["frames in the segment", "calls", "median", "mean", "% of a core at 1 Hz"],
            [
                [
                    r["frames"],
                    r["calls"],
                    f"{r['median_us']:.0f} µs",
                    f"{r['mean_us']:.0f} µs",
                    f"{r['pct_of_core_at_1hz']:.3f} %",
                ]
                for r in inproc
            ],
        ),
        "",
        f"Target: at most {TARGET_PCT} % of a core at 1000 msg/s x 5 (issue #16). The cost does "
        "not depend on the message rate: it reads the segment once per period.",
    ]
    return "\n".join(lines)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="shorter windows, one round")
    ap.add_argument("--rate", type=float, default=1000.0)
    ap.add_argument("--per-msg", type=int, default=5)
    ap.add_argument("--window", type=float, default=20.0, help="seconds per window")
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--calls", type=int, default=300)
    ap.add_argument("--verbose", action="store_true")
    args = ap.parse_args()
    if args.quick:
        args.window, args.rounds, args.calls = 8.0, 1, 100
    meta = h.metadata(sys.argv)
    dds = end_to_end(args.rate, args.per_msg, args.window, args.rounds, args.verbose)
    inproc = [per_publication(n, args.calls) for n in (args.per_msg + 1, 512)]
    for r in inproc:
        print(
            f"in process, {r['frames']} frames: {r['median_us']:.0f} µs a publication, "
            f"{r['pct_of_core_at_1hz']:.3f} % of a core at 1 Hz",
            flush=True,
        )
    h.finish(meta)
    data = {"meta": meta, "end_to_end": dds, "in_process": inproc, "target_pct": TARGET_PCT}
    h.publish(
        "diagnostics-quick" if args.quick else "diagnostics",
        data,
        markdown(meta, dds, inproc, args),
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
