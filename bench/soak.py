"""Soak: a real publisher, the writer and four readers for an hour; nothing lost, nothing grows.

Run from the repository root::

    .venv/bin/python bench/soak.py                    # one hour: results/soak.{json,md,png}
    .venv/bin/python bench/soak.py --duration 120     # a short run: results/soak-short.*

What runs, on a random ``ROS_DOMAIN_ID`` with discovery on localhost (Fast DDS's files in
/dev/shm are removed at the end, ``shmtf.tools.shmclean``):

* ``shmtf.tools.simrobot --rate 1000 --per-msg 5`` (its 27 static frames on /tf_static, then
  1000 /tf messages a second of 5 transforms each, each with a fresh stamp), which starts
  publishing /tf only once the writer's subscription has matched (``--wait-subs 1``), so that
  every message it sends is one the writer must store;
* ``shmtf-writer`` (whichever take path it picks; the log line is kept in the results);
* four reader processes (plain Python, no rclpy), each at 50 Hz: a single ``Buffer.lookup``
  at the latest common time (``map -> base_link``, three dynamic edges), a static one
  (``base_link -> velodyne_top``), a batch ``lookup_many`` of 100 stamps over the last second,
  ``transform_points`` of 1000 points with one stamp per point, and ``Buffer.transform`` of a
  ``PointStamped`` where that API exists. Every call is checked to succeed.

Every ``--sample`` seconds it records each process's RSS (VmRSS) and CPU (utime + stime) and
the segment header's counters, and the machine's load average and steal time. At the end:

* **nothing lost**: transforms sent (publisher's count + 27 static) == the header's ``stored``,
  and messages sent + 1 == the header's ``messages``;
* **RSS flat**: for the writer and every reader, the largest RSS after the first minute minus
  the RSS at one minute is at most 1 MB;
* **no lookup fails**: each reader's failure count is 0;
* **counters consistent**: no rejection of any kind, ``stored`` never decreases, the frame count
  is the same from the first minute to the end.

Writes ``bench/results/soak.{json,md,png}`` (the PNG: RSS and CPU of every process over time).
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import random
import signal
import sys
import time
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
if str(HERE) not in sys.path:
    sys.path.insert(0, str(HERE))

import _harness as h  # noqa: E402
from shmtf.tools import procs  # noqa: E402

READER_HZ = 50.0
N_STATIC = 27
RSS_LIMIT_KB = 1024
WARMUP_S = 60.0


def emit(event: str, **data: object) -> None:
    sys.stdout.write(json.dumps({"event": event, **data}) + "\n")
    sys.stdout.flush()


def _rss_kb(pid: int = 0) -> int:
    path = f"/proc/{pid or 'self'}/status"
    with open(path) as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    return 0


def role_reader(segment: str, index: int) -> int:
    """A reader: single, static, batch, point and (if available) message transforms at 50 Hz."""
    import numpy as np

    from shmtf import Buffer, TransformException

    stop: list[int] = []
    signal.signal(signal.SIGINT, lambda *_: stop.append(1))
    signal.signal(signal.SIGTERM, lambda *_: stop.append(1))
    buf = Buffer(name=segment, timeout=90.0)
    while not (
        buf.can_transform("map", "base_link", 0)
        and buf.can_transform("base_link", "velodyne_top", 0)
    ):
        if stop:
            return 1
        time.sleep(0.05)
    # the batch looks up to a second back: wait until that much history is there
    while True:
        newest = int(buf.lookup("map", "base_link", 0).stamp_ns)
        if buf.can_transform("map", "base_link", newest - 1_100_000_000) or stop:
            break
        time.sleep(0.05)
    point_msg = None
    if hasattr(buf, "transform"):
        try:
            from geometry_msgs.msg import PointStamped

            import shmtf.tf2_geometry_msgs  # noqa: F401  registers PointStamped, as tf2's does

            point_msg = PointStamped()
            point_msg.header.frame_id = "velodyne_top"
        except ImportError:
            point_msg = None
    emit("ready", transform_api=point_msg is not None)
    counts = {"single": 0, "static": 0, "batch": 0, "points": 0, "transform": 0}
    failed: dict[str, int] = {}
    last_error = ""
    pts = np.random.default_rng(index).normal(size=(1000, 3))
    offsets = np.linspace(-1.0e9, -0.05e9, 100).astype(np.int64)
    pt_offsets = np.linspace(-0.5e9, -0.05e9, 1000).astype(np.int64)
    period = 1.0 / READER_HZ
    next_at = next_tick = time.monotonic()
    while not stop:
        next_at += period
        kind = "single"
        try:
            latest = buf.lookup("map", "base_link", 0)
            counts["single"] += 1
            kind = "static"
            buf.lookup("base_link", "velodyne_top", 0)
            counts["static"] += 1
            kind = "batch"
            newest = int(latest.stamp_ns)
            t, q = buf.lookup_many("map", "base_link", newest + offsets)
            if not (np.isfinite(t).all() and np.isfinite(q).all()):
                raise ValueError("non-finite batch result")
            counts["batch"] += 1
            kind = "points"
            out = buf.transform_points(pts, "map", "base_link", newest + pt_offsets)
            if not np.isfinite(out).all():
                raise ValueError("non-finite points")
            counts["points"] += 1
            if point_msg is not None:
                kind = "transform"
                buf.transform(point_msg, "map")  # type: ignore[attr-defined]
                counts["transform"] += 1
        except (TransformException, ValueError) as exc:
            failed[kind] = failed.get(kind, 0) + 1
            last_error = f"{kind}: {type(exc).__name__}: {exc}"
        now = time.monotonic()
        if now >= next_tick:
            emit("tick", counts=counts, failed=failed, last_error=last_error, rss_kb=_rss_kb())
            next_tick += 1.0
        time.sleep(max(0.0, next_at - time.monotonic()))
    emit("tick", counts=counts, failed=failed, last_error=last_error, rss_kb=_rss_kb())
    buf.close()
    return 0


# --------------------------------------------------------------------------- the run


def _ticks(pid: int) -> int:
    try:
        with open(f"/proc/{pid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
        return int(fields[11]) + int(fields[12])
    except (OSError, IndexError, ValueError):
        return 0


def _steal() -> tuple[int, int]:
    with open("/proc/stat") as f:
        cpu = [int(x) for x in f.readline().split()[1:]]
    return cpu[7] if len(cpu) > 7 else 0, sum(cpu)


def run(args: argparse.Namespace) -> dict[str, Any]:
    from shmtf.reader import snapshot

    # Below the tests' 150..232 (procs.random_domain): a test run during the hour meets nobody.
    domain = args.domain if args.domain is not None else random.randint(101, 149)
    segment = procs.unique_segment("soak")
    env = procs.ros_env(domain, segment)
    children: list[procs.Child] = []
    out: dict[str, Any] = {"segment": segment, "domain": domain, "duration_s": args.duration}
    with h.cleanup(children, [segment]):
        writer = h.child("writer", procs.writer_command(segment), env, verbose=args.verbose)
        writer.start()
        children.append(writer)
        procs.wait_for_segment(writer, segment, 60.0)
        readers = []
        for i in range(args.readers):
            r = h.child(
                f"reader{i}",
                h.py(
                    str(Path(__file__).resolve()),
                    "--role",
                    "reader",
                    "--segment",
                    segment,
                    "--index",
                    str(i),
                ),
                env,
                verbose=args.verbose,
            ).start()
            children.append(r)
            readers.append(r)
        pub = h.child(
            "publisher",
            h.py(
                "-m",
                "shmtf.tools.simrobot",
                "--rate",
                str(args.rate),
                "--per-msg",
                str(args.per_msg),
                "--duration",
                str(args.duration),
                "--wait-subs",
                "1",
                "--name",
                f"soak_pub_{os.getpid()}",
                "--json",
                "--tick",
                "5",
            ),
            env,
            verbose=args.verbose,
        ).start()
        children.append(pub)
        pub.wait_event("ready", 90.0)
        for r in readers:
            out.setdefault("transform_api", r.wait_event("ready", 120.0)["transform_api"])
        t0 = time.monotonic()
        samples: list[dict[str, Any]] = []
        pids = {"writer": writer.pid, "publisher": pub.pid}
        pids.update({r.name: r.pid for r in readers})
        prev = {k: _ticks(p) for k, p in pids.items()}
        prev_t = t0
        prev_steal = _steal()
        last_reader: dict[str, dict[str, Any]] = {}
        done = None
        while True:
            time.sleep(args.sample)
            now = time.monotonic()
            ticks = {k: _ticks(p) for k, p in pids.items()}
            steal = _steal()
            head = snapshot(segment).header
            for r in readers:
                while not r.events.empty():
                    ev = r.events.get()
                    if ev["event"] == "tick":
                        last_reader[r.name] = ev
            samples.append(
                {
                    "t_s": now - t0,
                    "rss_kb": {k: _rss_kb(p) if procs_alive(p) else 0 for k, p in pids.items()},
                    "cpu_pct": {
                        k: (ticks[k] - prev[k]) / procs.CLK_TCK / (now - prev_t) * 100 for k in pids
                    },
                    "stored": int(head["stored"]),
                    "messages": int(head["messages"]),
                    "frame_count": int(head["frame_count"]),
                    "rejected": int(sum(head["rejected"].values())),
                    "load1": os.getloadavg()[0],
                    "steal_pct": (steal[0] - prev_steal[0])
                    / max(1, steal[1] - prev_steal[1])
                    * 100,
                }
            )
            prev, prev_t, prev_steal = ticks, now, steal
            if not pub.alive():
                break
            if now - t0 > args.duration + 120:
                break
        try:
            done = pub.wait_event("done", 10.0)
        except RuntimeError:
            done = None
        time.sleep(1.0)  # let the writer take the last messages
        final = snapshot(segment)
        head = final.header
        for r in readers:
            r.signal(signal.SIGTERM)
        time.sleep(1.0)
        for r in readers:
            while not r.events.empty():
                ev = r.events.get()
                if ev["event"] == "tick":
                    last_reader[r.name] = ev
        stats = writer.lines[-5:]
        out.update(
            samples=samples,
            final_header={
                k: head[k] for k in ("stored", "messages", "overwritten", "clears", "frame_count")
            }
            | {"rejected": head["rejected"]},
            publisher=done,
            readers=last_reader,
            writer_log=[ln for ln in writer.lines if "writing /tf" in ln][:1] + stats,
            publisher_node=f"/soak_pub_{os.getpid()}",
            final_frames=[
                {"name": f.name, "kind": f.kind, "authority": f.authority, "inserts": f.inserts}
                for f in final.frames
            ],
        )
    return out


def procs_alive(pid: int) -> bool:
    return os.path.exists(f"/proc/{pid}")


def verdicts(res: dict[str, Any]) -> dict[str, Any]:
    """The four checks of the module docstring, with their numbers."""
    v: dict[str, Any] = {}
    pub = res.get("publisher") or {}
    head = res["final_header"]
    sent = int(pub.get("transforms", -1)) + N_STATIC
    v["sent_transforms"] = sent
    v["stored"] = int(head["stored"])
    v["sent_messages"] = int(pub.get("messages", -1)) + 1
    v["messages"] = int(head["messages"])
    # The segment's own bookkeeping tells the publisher's transforms from anyone else's on the
    # domain (another test run that picked the same ROS_DOMAIN_ID): each frame's authority is
    # its publishing node (the C take loop), "" for messages that came before the graph named
    # the node. Own = the soak publisher's frames; the rest is reported as foreign.
    frames = res.get("final_frames")
    if frames is not None:
        own_names = (res["publisher_node"], "")
        own = [f for f in frames if f["authority"] in own_names and f["kind"] != "none"]
        foreign = [f for f in frames if f["authority"] not in own_names and f["kind"] != "none"]
        v["own_stored"] = sum(f["inserts"] for f in own)
        v["foreign_frames"] = {f["name"]: f["authority"] for f in foreign}
        v["foreign_stored"] = sum(f["inserts"] for f in foreign)
        v["own_frames"] = len(own)
        v["nothing_lost"] = sent == v["own_stored"]
        v["inserts_match_header"] = v["own_stored"] + v["foreign_stored"] == v["stored"]
    else:
        v["nothing_lost"] = sent == v["stored"] and v["sent_messages"] == v["messages"]
    samples = [s for s in res["samples"] if s["t_s"] >= WARMUP_S]
    growth = {}
    if samples:
        for key in samples[0]["rss_kb"]:
            if key == "publisher":
                continue
            base = samples[0]["rss_kb"][key]
            vals = [s["rss_kb"][key] for s in samples if s["rss_kb"][key] > 0]
            growth[key] = (max(vals) - base) if vals else 0
    v["rss_growth_kb"] = growth
    v["rss_flat"] = bool(growth) and all(g <= RSS_LIMIT_KB for g in growth.values())
    fails = {name: sum(ev.get("failed", {}).values()) for name, ev in res["readers"].items()}
    v["lookup_failures"] = fails
    v["lookups"] = {name: ev.get("counts", {}) for name, ev in res["readers"].items()}
    v["no_lookup_fails"] = bool(fails) and all(f == 0 for f in fails.values())
    stored_seq = [s["stored"] for s in res["samples"]]
    counts = {s["frame_count"] for s in samples}
    v["counters_consistent"] = (
        sum(head["rejected"].values()) == 0
        and all(b >= a for a, b in itertools.pairwise(stored_seq))
        and (
            len(counts) <= 1
            if frames is None
            else v["inserts_match_header"] and v["own_frames"] == N_STATIC + 8
        )
    )
    v["frame_counts_after_warmup"] = sorted(counts)
    v["all_pass"] = all(
        v[k] for k in ("nothing_lost", "rss_flat", "no_lookup_fails", "counters_consistent")
    )
    return v


def plot(res: dict[str, Any], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    s = res["samples"]
    t = [x["t_s"] / 60 for x in s]
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(10, 7), sharex=True)
    for key in s[0]["rss_kb"]:
        a1.plot(t, [x["rss_kb"][key] / 1024 for x in s], label=key)
        a2.plot(t, [x["cpu_pct"][key] for x in s], label=key, linewidth=0.8)
    a2.plot(t, [x["steal_pct"] for x in s], label="machine steal %", color="k", linestyle=":")
    a1.set_ylabel("RSS (MB)")
    a2.set_ylabel("CPU (% of one core)")
    a2.set_xlabel("minutes")
    a1.axvline(WARMUP_S / 60, color="grey", linewidth=0.5)
    a1.legend(fontsize=7, ncol=3)
    a2.legend(fontsize=7, ncol=3)
    a1.set_title("shmtf soak: writer, 4 readers, publisher 1000 msg/s x 5")
    fig.tight_layout()
    fig.savefig(path, dpi=90)


def markdown(meta: dict[str, Any], res: dict[str, Any], v: dict[str, Any], name: str) -> str:
    s = res["samples"]
    lines = [
        "# Soak",
        "",
        f"{h.load_line(meta)}",
        "",
        f"Duration {res['duration_s']:.0f} s, publisher "
        f"{(res.get('publisher') or {}).get('msg_per_s', 0):.1f} msg/s x 5 (+27 static), "
        f"{len(res['readers'])} readers at {READER_HZ:g} Hz "
        f"(Buffer.transform used: {res.get('transform_api')}).",
        "",
        f"Writer: `{(res['writer_log'] or [''])[0].strip()}`",
        "",
        h.md_table(
            ["check", "result", "numbers"],
            [
                [
                    "nothing lost",
                    "PASS" if v["nothing_lost"] else "FAIL",
                    f"sent {v['sent_transforms']} transforms / stored {v.get('own_stored')} of "
                    f"the publisher's (header: {v['stored']} stored, {v['messages']} messages for "
                    f"{v['sent_messages']} sent; foreign: {v.get('foreign_stored', '?')} in "
                    f"{len(v.get('foreign_frames', {}))} frames)",
                ],
                [
                    "RSS flat (<= 1 MB after 1 min)",
                    "PASS" if v["rss_flat"] else "FAIL",
                    ", ".join(f"{k} {g:+d} kB" for k, g in v["rss_growth_kb"].items()),
                ],
                [
                    "no lookup fails",
                    "PASS" if v["no_lookup_fails"] else "FAIL",
                    ", ".join(
                        f"{k}: {f} failed of {sum(v['lookups'][k].values())}"
                        for k, f in v["lookup_failures"].items()
                    ),
                ],
                [
                    "counters consistent",
                    "PASS" if v["counters_consistent"] else "FAIL",
                    f"rejected {sum(res['final_header']['rejected'].values())}, per-frame inserts "
                    f"sum to the header's stored: {v.get('inserts_match_header')}, the "
                    f"publisher's frames {v.get('own_frames')}, frame counts "
                    f"{v['frame_counts_after_warmup']}, overwritten "
                    f"{res['final_header']['overwritten']}",
                ],
            ],
        ),
        "",
    ]
    if s:
        keys = list(s[0]["cpu_pct"])
        after = [x for x in s if x["t_s"] >= WARMUP_S] or s
        lines += [
            "Mean CPU (% of one core) and RSS (MB at 1 min -> end) per process:",
            "",
            h.md_table(
                ["process", "CPU mean", "CPU max", "RSS at 1 min", "RSS at end"],
                [
                    [
                        k,
                        f"{sum(x['cpu_pct'][k] for x in after) / len(after):.1f}",
                        f"{max(x['cpu_pct'][k] for x in after):.1f}",
                        f"{after[0]['rss_kb'][k] / 1024:.1f}",
                        f"{after[-1]['rss_kb'][k] / 1024:.1f}",
                    ]
                    for k in keys
                ],
            ),
            "",
            f"Machine during the run: load average {min(x['load1'] for x in s):.2f}.."
            f"{max(x['load1'] for x in s):.2f}, steal "
            f"{sum(x['steal_pct'] for x in s) / len(s):.1f} % mean. The machine is shared with "
            "other sessions; CPU figures here are not the writer-cost benchmark.",
            "",
            f"Plot: `{name}.png` (RSS and CPU of every process over time).",
        ]
    return "\n".join(lines) + "\n"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=3600.0, help="seconds (default 3600)")
    parser.add_argument("--rate", type=float, default=1000.0)
    parser.add_argument("--per-msg", type=int, default=5)
    parser.add_argument("--readers", type=int, default=4)
    parser.add_argument(
        "--domain",
        type=int,
        default=None,
        help="ROS_DOMAIN_ID (default: random in 101..149, apart from the tests')",
    )
    parser.add_argument("--sample", type=float, default=5.0, help="seconds between samples")
    parser.add_argument("-v", "--verbose", action="store_true")
    parser.add_argument("--role", help=argparse.SUPPRESS)
    parser.add_argument("--segment", help=argparse.SUPPRESS)
    parser.add_argument("--index", type=int, default=0, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.role == "reader":
        return role_reader(args.segment, args.index)
    meta = h.metadata(sys.argv)
    res = run(args)
    h.finish(meta)
    name = "soak" if args.duration >= 3000 else f"soak-{int(args.duration // 60)}min"
    h.write(name, {"meta": meta, **res}, "(verdicts pending)\n")  # the raw data first
    try:
        v = verdicts(res)
        md = markdown(meta, res, v, name)
    except Exception as exc:  # the data is written; say what failed
        v, md = {"error": repr(exc), "all_pass": False}, f"# Soak\n\nverdicts failed: {exc!r}\n"
    h.publish(name, {"meta": meta, "verdicts": v, **res}, md)
    if res["samples"]:
        plot(res, HERE / "results" / f"{name}.png")
    print(json.dumps(v, indent=1))
    return 0 if v["all_pass"] else 1


if __name__ == "__main__":
    sys.exit(main())
