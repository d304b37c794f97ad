"""Ingest: how many transforms a second one writer stores, raw CDR path vs generated messages.

Run from the repository root::

    .venv/bin/python bench/ingest.py           # ~3 min
    .venv/bin/python bench/ingest.py --quick   # ~1 min

Two parts, both measured for the raw path (the C parser: ``TransformStore.ingest_cdr`` of the
serialized ``TFMessage``) and the generated-message path (rclpy deserializes into
``TransformStamped`` objects, then ``TransformStore.set_transforms``):

1. **In process**, the ceiling of each path with no DDS: M messages of N transforms each, all
   pre-serialized by ``shmtf.tools.simrobot`` (distinct stamps, so nothing is refused as a
   duplicate), fed to a fresh store. The generated path is timed twice: ``set_transforms``
   of messages deserialized beforehand, and deserialize (``rclpy.serialization``) plus
   ``set_transforms``, which is what the writer pays per message on that path. The two paths
   are timed in turns, best and median of ``--repeats`` reported.
2. **End to end over DDS**: the real ``shmtf-writer`` (``-p raw:=true`` or ``false``) and
   simrobot publishers flooding ``/tf`` (``--no-robot``: N joint frames per message) at
   several offered loads. Over a window, the transforms stored are read from the segment
   header (``stored``), the publishers' sent counts from their reports, the writer's CPU from
   ``/proc/<pid>/stat``. The same floods are also taken by rclpy's floor: a node with the
   writer's raw subscription that only counts, which shows how much of the writer's cost is
   rclpy's (executor, take) rather than shmtf's. And by the C floor (``--paths rclfloor``,
   ``bench/rcl_floor.c``, compiled here against the venv's rcl): a C subscriber with the writer's
   QoS that takes every message serialized in the rmw's new-message callback, as the writer's C
   loop does, and does nothing else. It is what DDS and rcl cost on this machine before shmtf
   parses or stores anything: the physical floor of any /tf consumer here.

Writes ``bench/results/ingest.{json,md}`` (``--quick``: ``ingest-quick.*``).
"""

from __future__ import annotations

import argparse
import gc
import statistics
import sys
import time
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
if str(HERE) not in sys.path:
    sys.path.insert(0, str(HERE))

import _harness as h  # noqa: E402
from _rclfloor import rcl_floor  # noqa: E402
from shmtf.tools import procs  # noqa: E402
from shmtf.tools import simrobot as sr  # noqa: E402

S = 1_000_000_000
READY_TIMEOUT_S = 60.0
COUNTERS = ("counter", "rclfloor")  # consumers that store nothing: they report what they took


# --------------------------------------------------------------------------- in process


def _messages(n_msgs: int, per_msg: int, t0_ns: int) -> list[bytes]:
    stream = sr.Stream(sr.benchmark_pool(per_msg, robot=False), per_msg, S // 1000)
    return [stream.message(t0_ns + k * 1_000_000) for k in range(n_msgs)]


def in_process(
    per_msg_values: list[int], total: int, generated_total: int, repeats: int
) -> list[dict[str, Any]]:
    """Time ingest_cdr against (deserialize +) set_transforms in this process.

    The raw path gets ``total`` transforms a run, the generated ones ``generated_total`` (the
    first messages of the same list): deserializing costs hundreds of microseconds a message.
    """
    from rclpy.serialization import deserialize_message
    from shmtf.writer import TransformStore
    from tf2_msgs.msg import TFMessage

    out = []
    for per_msg in per_msg_values:
        n_raw = max(1, min(total // per_msg, 20_000))  # building messages takes time too
        n_gen = max(1, min(generated_total // per_msg, n_raw))
        data = _messages(n_raw, per_msg, 1_700_000_000 * S)
        typed = [deserialize_message(d, TFMessage) for d in data[:n_gen]]
        counts = {"raw": n_raw, "generated": n_gen, "deserialize+generated": n_gen}
        times: dict[str, list[float]] = {k: [] for k in counts}
        stored_ok = True
        for rep in range(repeats):
            order = list(times)
            order = order[rep % 3 :] + order[: rep % 3]
            for variant in order:
                store = TransformStore.create(
                    procs.unique_segment("ingest"), max_frames=per_msg + 8, heartbeat_hz=0
                )
                try:
                    gc.disable()
                    t0 = time.perf_counter()
                    if variant == "raw":
                        for d in data:
                            store.ingest_cdr(d, static=False)
                    elif variant == "generated":
                        for m in typed:
                            store.set_transforms(m.transforms)
                    else:
                        for d in data[:n_gen]:
                            store.set_transforms(deserialize_message(d, TFMessage).transforms)
                    times[variant].append(time.perf_counter() - t0)
                    gc.enable()
                    stored_ok &= int(store.header()["stored"]) == counts[variant] * per_msg
                finally:
                    gc.enable()
                    store.close()
                    store.unlink()
        row: dict[str, Any] = {"per_msg": per_msg, "messages": counts, "all_stored": stored_ok}
        for variant, ts in times.items():
            n = counts[variant] * per_msg
            row[variant] = {
                "best_per_s": n / min(ts),
                "median_per_s": n / statistics.median(ts),
                "median_us_per_msg": statistics.median(ts) / counts[variant] * 1e6,
            }
        row["raw_over_generated"] = row["raw"]["median_per_s"] / row["generated"]["median_per_s"]
        row["raw_over_deserialize_generated"] = (
            row["raw"]["median_per_s"] / row["deserialize+generated"]["median_per_s"]
        )
        out.append(row)
        print(
            f"in-process N={per_msg:3d}: raw {row['raw']['median_per_s'] / 1e6:7.2f} M/s, "
            f"set_transforms {row['generated']['median_per_s'] / 1e6:6.3f} M/s, "
            f"deserialize+set_transforms "
            f"{row['deserialize+generated']['median_per_s'] / 1e6:6.3f} M/s",
            flush=True,
        )
    return out


# --------------------------------------------------------------------------- over DDS


def role_counter() -> int:
    """rclpy's floor: a node with a raw /tf subscription (the writer's QoS) that only counts."""
    import json

    import rclpy
    from rclpy.qos import QoSProfile
    from tf2_msgs.msg import TFMessage

    rclpy.init()
    node = rclpy.create_node("ingest_counter")
    count = [0]

    def on_tf(_data: bytes) -> None:
        count[0] += 1

    def tick() -> None:
        print(json.dumps({"event": "tick", "messages": count[0]}), flush=True)

    node.create_subscription(TFMessage, "/tf", on_tf, QoSProfile(depth=100), raw=True)
    node.create_timer(0.5, tick)
    return h.spin_until_stopped(node)


Taken = tuple[float, int, int, int, dict[str, int]]


def _taken(path: str, consumer: procs.Child, segment: str) -> Taken:
    """(when, messages, stored, overwritten, rejected by reason) so far.

    The writer's from its segment header, now; the counter's from its newest report (messages
    only), at the time it made it.
    """
    if path in COUNTERS:
        last = None
        while not consumer.events.empty():
            event = consumer.events.get_nowait()
            if event.get("event") == "tick":
                last = event
        if last is None:
            last = consumer.wait_event("tick", 5.0)
        return last["at_s"] + consumer.started_at, int(last["messages"]), 0, 0, {}
    from shmtf.reader import snapshot

    head = snapshot(segment).header
    return (
        time.monotonic(),
        int(head["messages"]),
        int(head["stored"]),
        int(head["overwritten"]),
        {k: int(v) for k, v in head["rejected"].items()},
    )


def _sent(c: procs.Child) -> tuple[float, int]:
    """(time, transforms sent) from the publisher's newest tick."""
    last = None
    while not c.events.empty():
        e = c.events.get_nowait()
        if e["event"] == "tick":
            last = e
    if last is None:
        last = c.wait_event("tick", 5.0)
    return last["at_s"] + c.started_at, int(last["transforms"])


def end_to_end(
    path: str, rate: float, per_msg: int, publishers: int, window_s: float, verbose: bool
) -> dict[str, Any]:
    """The real writer (``path`` "raw": its default take path, the C loop where it loads;
    "python": the raw path on the Python ingest thread; "generated") under ``publishers`` floods
    of ``rate`` msg/s x ``per_msg``; ``path`` "counter": rclpy's floor, a raw subscription that
    only counts.
    """
    domain = procs.random_domain()
    segment = procs.unique_segment("ingest")
    env = procs.ros_env(domain, segment)
    if path == "python":
        env["SHMTF_TAKE_LOOP"] = "python"
    children: list[procs.Child] = []
    with h.cleanup(children, [segment]):
        if path == "counter":
            writer = h.child(
                "counter",
                h.py(str(Path(__file__).resolve()), "--role", "counter"),
                env,
                verbose=verbose,
            )
            children.append(writer.start())
        elif path == "rclfloor":
            writer = h.child("rclfloor", [str(rcl_floor())], env, verbose=verbose)
            children.append(writer.start())
        else:
            writer = h.child(
                "writer",
                procs.writer_command(
                    segment, raw=path in ("raw", "python"), max_frames=publishers * per_msg + 16
                ),
                env,
                verbose=verbose,
            )
            children.append(writer.start())
            procs.wait_for_segment(writer, segment, READY_TIMEOUT_S)
        pubs = []
        for i in range(publishers):
            pub = h.child(
                f"publisher-{i}",
                h.py(
                    "-m",
                    "shmtf.tools.simrobot",
                    "--rate",
                    str(rate),
                    "--per-msg",
                    str(per_msg),
                    "--no-robot",
                    "--prefix",
                    f"p{i}_",
                    "--name",
                    f"flood_{i}",
                    "--json",
                    "--tick",
                    "0.5",
                ),
                env,
                verbose=verbose,
            )
            pubs.append(pub.start())
        children.extend(pubs)
        for p in pubs:
            p.wait_event("ready", READY_TIMEOUT_S)
        # Discovery done and the flow steady: the consumer has taken messages for a while.
        deadline = time.monotonic() + READY_TIMEOUT_S
        while _taken(path, writer, segment)[1] == 0 and time.monotonic() < deadline:
            time.sleep(0.1)
        time.sleep(2.0)
        win = h.Window({"writer": writer.pid, **{p.name: p.pid for p in pubs}})
        sent0 = [_sent(p) for p in pubs]
        head0 = _taken(path, writer, segment)
        win.start()
        time.sleep(window_s)
        win.stop()
        head1 = _taken(path, writer, segment)
        sent1 = [_sent(p) for p in pubs]
    dt = win.seconds
    offered = sum((b[1] - a[1]) / (b[0] - a[0]) for a, b in zip(sent0, sent1, strict=True))
    span = (head1[0] - head0[0]) or dt
    messages = (head1[1] - head0[1]) / span
    # the counter stores nothing: its "stored" is what it took, in transforms
    stored = (head1[2] - head0[2]) / span if path not in COUNTERS else messages * per_msg
    rejected = {k: v - head0[4].get(k, 0) for k, v in head1[4].items() if v - head0[4].get(k, 0)}
    writer_cpu = win.cpu_pct("writer")
    row = {
        "path": path,
        "rate": rate,
        "per_msg": per_msg,
        "publishers": publishers,
        "window_s": dt,
        "offered_per_s": offered,
        "stored_per_s": stored,
        "messages_per_s": messages,
        "overwritten_per_s": (head1[3] - head0[3]) / span,
        "rejected": rejected,
        "writer_cpu_pct": writer_cpu,
        "stored_per_cpu_s": stored / max(writer_cpu / 100.0, 1e-9),
        "publishers_cpu_pct": sum(win.cpu_pct(p.name) for p in pubs),
        "others_pct": win.others_pct,
        "steal_pct": win.steal_pct,
    }
    print(
        f"DDS {row['path']:9s} {publishers} x {rate:5g} msg/s x {per_msg}: offered "
        f"{offered / 1e3:6.1f} k/s, stored {stored / 1e3:6.1f} k/s, "
        f"writer CPU {writer_cpu:5.1f} %"
        f", publishers {row['publishers_cpu_pct']:5.1f} %, others {win.others_pct:3.0f} %",
        flush=True,
    )
    return row


# --------------------------------------------------------------------------- report


def markdown(
    meta: dict[str, Any], inproc: list[dict[str, Any]], dds: list[dict[str, Any]], quick: bool
) -> str:
    rows1 = [
        [
            r["per_msg"],
            f"{r['messages']['raw']} / {r['messages']['generated']}",
            f"{r['raw']['median_per_s'] / 1e6:.2f}",
            f"{r['generated']['median_per_s'] / 1e6:.3f}",
            f"{r['deserialize+generated']['median_per_s'] / 1e6:.3f}",
            f"{r['raw_over_generated']:.0f}x",
            f"{r['raw_over_deserialize_generated']:.0f}x",
            f"{r['raw']['median_us_per_msg']:.2f}",
            f"{r['deserialize+generated']['median_us_per_msg']:.1f}",
            "yes" if r["all_stored"] else "NO",
        ]
        for r in inproc
    ]
    t1 = h.md_table(
        [
            "transforms/msg",
            "messages raw / generated",
            "raw M/s",
            "set_transforms M/s",
            "deserialize+set M/s",
            "raw / set",
            "raw / deser+set",
            "raw µs/msg",
            "deser+set µs/msg",
            "all stored",
        ],
        rows1,
    )
    rows2 = []
    for r in dds:
        label = {
            "counter": "rclpy floor (counts only)",
            "rclfloor": "C floor: rcl takes only",
            "raw": "writer, raw: C take loop",
            "python": "writer, raw: Python ingest thread",
            "generated": "writer, generated messages",
        }.get(r["path"], r["path"])
        rows2.append(
            [
                label,
                f"{r['publishers']} x {r['rate']:g} x {r['per_msg']}",
                f"{r['offered_per_s'] / 1e3:.1f}",
                f"{r['stored_per_s'] / 1e3:.1f}",
                f"{100 * r['stored_per_s'] / max(r['offered_per_s'], 1):.0f} %",
                f"{r['messages_per_s']:.0f}",
                f"{r['writer_cpu_pct']:.0f}",
                f"{r['stored_per_cpu_s'] / 1e3:.0f}",
                ", ".join(f"{k} {v}" for k, v in r["rejected"].items()) or "none",
                f"{r['publishers_cpu_pct']:.0f}",
                f"{r['others_pct']:.0f} / {r['steal_pct']:.0f}",
            ]
        )
    t2 = h.md_table(
        [
            "path",
            "publishers x msg/s x transforms",
            "offered k/s",
            "stored k/s",
            "stored/offered",
            "msg/s taken",
            "CPU %",
            "k stored per CPU-s",
            "rejected",
            "publishers CPU %",
            "other procs / steal %",
        ],
        rows2,
    )
    paths = [
        p
        for p in ("raw", "python", "generated", "counter", "rclfloor")
        if any(r["path"] == p for r in dds)
    ]
    best = {p: max(r["stored_per_s"] for r in dds if r["path"] == p) for p in paths}
    verdict = (
        "Highest rate stored over DDS: "
        + ", ".join(f"{p} {best[p] / 1e3:.1f} k/s" for p in paths)
        + "."
    )

    def floor_of(kind: str) -> dict[tuple[Any, ...], dict[str, Any]]:
        return {(r["rate"], r["per_msg"], r["publishers"]): r for r in dds if r["path"] == kind}

    floors = {"the rclpy floor": floor_of("counter"), "the C floor": floor_of("rclfloor")}
    for r in dds:
        if r["path"] != "raw":
            continue
        key = (r["rate"], r["per_msg"], r["publishers"])
        against = [
            f"{name} {f[key]['writer_cpu_pct']:.1f} % "
            f"({r['writer_cpu_pct'] / max(f[key]['writer_cpu_pct'], 1e-9):.2f}x)"
            for name, f in floors.items()
            if key in f
        ]
        versus = " vs " + ", ".join(against) if against else ""
        verdict += (
            f" At {r['publishers']} x {r['rate']:g} x {r['per_msg']}: the C take loop "
            f"{r['writer_cpu_pct']:.1f} %{versus}, stored/offered "
            f"{100 * r['stored_per_s'] / max(r['offered_per_s'], 1):.0f} %."
        )
    return "\n\n".join(
        [
            "# Ingest: one writer, raw CDR path vs generated messages"
            + (" (quick)" if quick else ""),
            f"{meta['date']}, {meta['machine']}, Python {meta['python']}, commit {meta['commit']}. "
            + h.load_line(meta),
            "## In process (no DDS): the paths' own ceilings",
            "Pre-serialized TFMessages from simrobot, fed to a fresh TransformStore; median of "
            f"{meta['repeats']} runs, variants in turns. 'set_transforms' takes messages "
            "deserialized beforehand; 'deserialize+set' includes "
            "rclpy.serialization.deserialize_message, which the writer's generated path pays in "
            "its subscription.",
            t1,
            "## End to end over DDS: the real shmtf-writer under a /tf flood",
            f"{dds[0]['window_s']:.1f} s windows after a 2 s settle. 'offered' is what the "
            "publishers sent (their own counts), 'stored' the segment header's stored counter, "
            "both per second over the window. Rings hold 1024 samples, so at these rates old "
            "samples are overwritten, as they should be. 'rclpy floor' is not a writer: a node "
            "with the writer's raw /tf subscription whose callback only counts; its 'stored' is "
            "what it took, in transforms, and its CPU is what rclpy costs before the writer does "
            "anything. "
            "'C floor' is a C program that takes every message over rcl, in the rmw's new-message "
            "callback as the writer does, and does nothing else: what DDS and rcl cost here. "
            "'other procs' is the CPU the rest of the (shared) machine used during the window, "
            "'steal' what the hypervisor took from this virtual machine.",
            t2,
            verdict,
        ]
    )


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--window", type=float, default=None, help="seconds (default 8, quick 4)")
    parser.add_argument("--repeats", type=int, default=None, help="in-process runs (5, quick 3)")
    parser.add_argument(
        "--wait-load",
        type=float,
        default=None,
        metavar="L",
        help="first wait (up to 10 min) for the 1-min load to fall below L",
    )
    parser.add_argument("-v", "--verbose", action="store_true")
    parser.add_argument(
        "--loads",
        default=None,
        metavar="R:N:P,...",
        help="DDS loads: rate msg/s : transforms per message : publishers",
    )
    parser.add_argument(
        "--paths",
        default="raw,generated,counter",
        help="writer paths over DDS (raw, python, generated, counter, rclfloor)",
    )
    parser.add_argument("--no-in-process", action="store_true", help="skip the in-process part")
    parser.add_argument("--name", default=None, help="results file name (default ingest)")
    parser.add_argument("--role", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.role == "counter":
        return role_counter()
    window = args.window or (4.0 if args.quick else 8.0)
    repeats = args.repeats or (3 if args.quick else 5)
    if args.wait_load is not None:
        h.wait_for_quiet(args.wait_load, 600)
    meta = h.metadata(sys.argv)
    meta["repeats"] = repeats
    t0 = time.monotonic()
    inproc = (
        []
        if args.no_in_process
        else in_process(
            [1, 10, 100],
            50_000 if args.quick else 200_000,
            5_000 if args.quick else 10_000,
            repeats,
        )
    )
    # (rate msg/s, transforms per message, publishers)
    loads = (
        [(1000, 100, 1), (1000, 100, 2)]
        if args.quick
        else [(500, 100, 1), (1000, 100, 1), (1000, 100, 2), (2000, 100, 2)]
    )
    if args.loads:
        loads = [tuple(int(float(x)) for x in item.split(":")) for item in args.loads.split(",")]
    dds = []
    for rate, per_msg, pubs in loads:
        for path in args.paths.split(","):
            dds.append(end_to_end(path, rate, per_msg, pubs, window, args.verbose))
    h.finish(meta)
    meta["wall_s"] = time.monotonic() - t0
    md = markdown(meta, inproc, dds, args.quick)
    h.publish(
        args.name or ("ingest-quick" if args.quick else "ingest"),
        {"meta": meta, "in_process": inproc, "dds": dds},
        md,
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
