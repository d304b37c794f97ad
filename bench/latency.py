"""Latency: from a /tf publish to the transform being visible in the segment, on loopback.

Run from the repository root::

    .venv/bin/python bench/latency.py           # ~2 min
    .venv/bin/python bench/latency.py --quick   # ~1 min

The publisher (``shmtf.tools.simrobot --no-robot``) stamps every message with its ROS time,
which is the system clock (``CLOCK_REALTIME``) unless ``use_sim_time`` is set, just before it
serializes and publishes it; one frame per message, a fresh stamp each. A poller process (plain
Python, no rclpy) calls ``Buffer.lookup(parent, child)`` in a loop and, the first time it sees
a new stamp, records ``time.time_ns() - stamp``: publish (including serialization) to visible
in shared memory, through DDS and the writer. Both clocks are the same host clock. The poller
sleeps ``--poll-us`` between lookups; the gaps between its polls (the resolution of each
figure) are reported with the latencies. A message is missed only if two arrive within one
poll.

Scenarios: the real writer on its raw path and on its generated-message path, and, as the
floor, no writer but a raw rclpy subscriber timing its own callbacks (spun by rclpy's executor,
as any node's subscriptions are; the writer's ingest thread waits on its subscriptions itself,
so it can come in under this floor), and the C floor (``bench/rcl_floor.c --latency``: a C
subscriber over rcl that records the system time on entering the rmw's new-message callback
minus the stamp, where the writer's C loop takes: what DDS delivery alone costs here); each
with the measured
stream alone (100 msg/s), and with a background /tf load (the simulated robot plus a flood of
500 msg/s x 2 transforms) through the same writer.

Writes ``bench/results/latency.{json,md}`` (``--quick``: ``latency-quick.*``).
"""

from __future__ import annotations

import argparse
import json
import signal
import statistics
import struct
import sys
import time
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
for _path in (HERE, HERE.parent / "tests"):  # the bench helpers; the tests' support.cdr
    if str(_path) not in sys.path:
        sys.path.insert(0, str(_path))

import _harness as h  # noqa: E402
from _rclfloor import rcl_floor  # noqa: E402
from shmtf.tools import procs  # noqa: E402
from support.cdr import first_child_frame  # noqa: E402

READY_TIMEOUT_S = 60.0
FRAME = ("base_link", "lat_joint_0")


def _pct(values: list[float], q: float) -> float:
    s = sorted(values)
    return s[min(len(s) - 1, max(0, round(q / 100 * (len(s) - 1))))]


def _realtime_minus_monotonic() -> int:
    """CLOCK_REALTIME - CLOCK_MONOTONIC in ns, from the tightest of 50 bracketed readings."""
    best = (1 << 62, 0)
    for _ in range(50):
        a = time.monotonic_ns()
        r = time.time_ns()
        b = time.monotonic_ns()
        best = min(best, (b - a, r - (a + b) // 2))
    return best[1]


def role_poller(segment: str, seconds: float, poll_us: float) -> int:
    """Poll the segment for new stamps of FRAME for ``seconds``; print the figures as JSON.

    Two figures per new stamp: ``seen`` (when this poll saw it: includes the poll gap) and
    ``visible`` (the writer's own CLOCK_MONOTONIC of the insert, which it records in the frame
    under the seqlock, converted to the stamp's clock: no poll resolution in it).
    """
    from shmtf.reader import snapshot

    from shmtf import Buffer, TransformException

    stop: list[int] = []
    signal.signal(signal.SIGTERM, lambda *_: stop.append(1))
    buf = Buffer(name=segment, timeout=READY_TIMEOUT_S)
    while not buf.can_transform(*FRAME, 0):
        time.sleep(0.01)
    print(json.dumps({"event": "ready"}), flush=True)
    latencies: list[float] = []
    visible: list[float] = []
    unmatched = 0
    offset = _realtime_minus_monotonic()
    gaps: list[float] = []
    last_stamp = buf.lookup(*FRAME).stamp_ns
    pause = poll_us / 1e6
    end = time.monotonic() + seconds
    prev = time.monotonic_ns()
    polls = 0
    while time.monotonic() < end and not stop:
        try:
            stamp = buf.lookup(*FRAME).stamp_ns
        except TransformException:
            stamp = last_stamp
        seen = time.time_ns()
        now = time.monotonic_ns()
        gaps.append((now - prev) / 1e3)
        prev = now
        polls += 1
        if stamp != last_stamp:
            latencies.append((seen - stamp) / 1e3)
            last_stamp = stamp
            info = next(f for f in snapshot(segment).frames if f.name == FRAME[1])
            if info.newest_ns == stamp:  # not already overtaken by the next sample
                visible.append((info.last_insert_mono_ns + offset - stamp) / 1e3)
            else:
                unmatched += 1
            prev = time.monotonic_ns()  # the snapshot's time is not a poll gap
        if pause:
            time.sleep(pause)
    buf.close()
    drift = _realtime_minus_monotonic() - offset
    print(
        json.dumps(
            {
                "event": "result",
                "latency_us": latencies,
                "visible_us": visible,
                "unmatched": unmatched,
                "clock_drift_us": drift / 1e3,
                "polls": polls,
                "gap_us_p50": _pct(gaps, 50),
                "gap_us_p99": _pct(gaps, 99),
                "gap_us_max": max(gaps),
            }
        ),
        flush=True,
    )
    return 0


def role_receiver(seconds: float) -> int:
    """rclpy's own delivery: a raw /tf subscriber recording receipt time - stamp of FRAME."""
    import rclpy
    from rclpy.qos import QoSProfile
    from tf2_msgs.msg import TFMessage

    rclpy.init()
    node = rclpy.create_node("latency_receiver")
    latencies: list[float] = []
    child = FRAME[1].encode()

    def on_tf(data: bytes) -> None:
        now = time.time_ns()
        if first_child_frame(data) == child:
            sec, nsec = struct.unpack_from("<iI", data, 8)
            latencies.append((now - (sec * 1_000_000_000 + nsec)) / 1e3)

    node.create_subscription(TFMessage, "/tf", on_tf, QoSProfile(depth=100), raw=True)
    while not latencies:
        rclpy.spin_once(node, timeout_sec=0.1)
    warm = time.monotonic() + 1.0  # drain what queued up while the match was being made
    while time.monotonic() < warm:
        rclpy.spin_once(node, timeout_sec=0.1)
    print(json.dumps({"event": "ready"}), flush=True)
    latencies.clear()
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        rclpy.spin_once(node, timeout_sec=0.1)
    print(json.dumps({"event": "result", "latency_us": latencies}), flush=True)
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


def scenario(
    path: str, background: bool, seconds: float, poll_us: float, verbose: bool
) -> dict[str, Any]:
    """One consumer with or without background load; return the figures.

    ``path`` "raw" or "generated": the real writer on that path and a poller process reading
    the segment; "rclpy": no writer, a raw rclpy subscriber timing its own receipt (the floor
    that a subscriber spun by rclpy's executor pays before doing anything).
    """
    domain = procs.random_domain()
    segment = procs.unique_segment("latency")
    env = procs.ros_env(domain, segment)
    if path == "python":  # the raw path on the Python ingest thread instead of the C loop
        env["SHMTF_TAKE_LOOP"] = "python"
    children: list[procs.Child] = []
    sim = ("-m", "shmtf.tools.simrobot", "--json")
    me = str(Path(__file__).resolve())
    floors = ("rclpy", "rclfloor")
    with h.cleanup(children, [segment]):
        writer = None
        if path not in floors:
            writer = h.child(
                "writer",
                procs.writer_command(segment, raw=path != "generated"),
                env,
                verbose=verbose,
            )
            children.append(writer.start())
            procs.wait_for_segment(writer, segment, READY_TIMEOUT_S)
        pubs = [
            h.child(
                "stream",
                h.py(
                    *sim,
                    "--rate",
                    "100",
                    "--per-msg",
                    "1",
                    "--no-robot",
                    "--prefix",
                    "lat_",
                    "--name",
                    "latency_pub",
                ),
                env,
                verbose=verbose,
            )
        ]
        if background:
            pubs.append(h.child("robot", h.py(*sim), env, verbose=verbose))
            pubs.append(
                h.child(
                    "flood",
                    h.py(
                        *sim,
                        "--rate",
                        "500",
                        "--per-msg",
                        "2",
                        "--no-robot",
                        "--prefix",
                        "bg_",
                        "--name",
                        "background",
                    ),
                    env,
                    verbose=verbose,
                )
            )
        for p in pubs:
            children.append(p.start())
        for p in pubs:
            p.wait_event("ready", READY_TIMEOUT_S)
        if writer is not None:
            reader = h.child(
                "poller",
                h.py(
                    me,
                    "--role",
                    "poller",
                    "--segment",
                    segment,
                    "--seconds",
                    str(seconds),
                    "--poll-us",
                    str(poll_us),
                ),
                env,
                verbose=verbose,
            )
        elif path == "rclfloor":
            reader = h.child(
                "receiver",
                [str(rcl_floor()), "--latency", FRAME[1], str(seconds)],
                env,
                verbose=verbose,
            )
        else:
            reader = h.child(
                "receiver",
                h.py(me, "--role", "receiver", "--seconds", str(seconds)),
                env,
                verbose=verbose,
            )
        children.append(reader.start())
        reader.wait_event("ready", READY_TIMEOUT_S)
        win = h.Window({"consumer": (writer or reader).pid, "reader": reader.pid})
        win.start()
        time.sleep(seconds / 2)  # the first half of the reader's run
        win.stop()
        res = reader.wait_event("result", seconds + 30.0)
    lat = res["latency_us"]
    vis = res.get("visible_us", lat)  # the floor's figure is its callback's entry
    row = {
        "path": path,
        "background": "robot + 500 msg/s x 2" if background else "none",
        "samples": len(lat),
        "expected_about": round(100 * seconds),
        "visible_samples": len(vis),
        "visible_p50_us": statistics.median(vis) if vis else None,
        "visible_p90_us": _pct(vis, 90) if vis else None,
        "visible_p99_us": _pct(vis, 99) if vis else None,
        "visible_max_us": max(vis) if vis else None,
        "clock_drift_us": res.get("clock_drift_us"),
        "p50_us": statistics.median(lat) if lat else None,
        "p90_us": _pct(lat, 90) if lat else None,
        "p99_us": _pct(lat, 99) if lat else None,
        "max_us": max(lat) if lat else None,
        "min_us": min(lat) if lat else None,
        "poll_gap_us_p50": res.get("gap_us_p50"),
        "poll_gap_us_p99": res.get("gap_us_p99"),
        "poll_gap_us_max": res.get("gap_us_max"),
        "polls": res.get("polls"),
        "consumer_cpu_pct": win.cpu_pct("consumer"),
        "others_pct": win.others_pct,
        "steal_pct": win.steal_pct,
    }
    print(
        f"{row['path']:9s} background {row['background']:24s}: {len(lat)} samples, p50 "
        f"{row['p50_us']:.0f} µs, p99 {row['p99_us']:.0f} µs, max {row['max_us']:.0f} µs; "
        f"visible p50 {row['visible_p50_us']:.0f} µs, p99 {row['visible_p99_us']:.0f} µs, "
        f"max {row['visible_max_us']:.0f} µs; steal {row['steal_pct']:.0f} %",
        flush=True,
    )
    return row


def markdown(meta: dict[str, Any], rows: list[dict[str, Any]], quick: bool) -> str:
    names = {
        "raw": "shmtf writer, raw path (C take loop)",
        "python": "shmtf writer, raw path (Python ingest thread)",
        "generated": "shmtf writer, generated path",
        "rclpy": "rclpy subscriber only (floor)",
        "rclfloor": "C floor: rcl new-message callback, takes only",
    }
    floors = ("rclpy", "rclfloor")
    c_floor = {r["background"]: r for r in rows if r["path"] == "rclfloor"}
    target_us = {"none": 500.0}  # issue #11: quiet <= 0.5 ms, with background traffic <= 1 ms

    def gaps(r: dict[str, Any]) -> str:
        if r["poll_gap_us_p50"] is None:
            return "-"
        return f"{r['poll_gap_us_p50']:.0f} / {r['poll_gap_us_p99']:.0f}"

    table = h.md_table(
        [
            "consumer",
            "background /tf",
            "samples",
            "visible p50 µs",
            "p90 µs",
            "p99 µs",
            "max µs",
            "seen by poller p50 / p99 µs",
            "poll gap p50 / p99 µs",
            "consumer CPU %",
            "other procs / steal %",
        ],
        [
            [
                names[r["path"]],
                r["background"],
                f"{r['visible_samples']} (~{r['expected_about']} sent)",
                f"{r['visible_p50_us']:.0f}",
                f"{r['visible_p90_us']:.0f}",
                f"{r['visible_p99_us']:.0f}",
                f"{r['visible_max_us']:.0f}",
                "-" if r["path"] in floors else f"{r['p50_us']:.0f} / {r['p99_us']:.0f}",
                gaps(r),
                f"{r['consumer_cpu_pct']:.0f}",
                f"{r['others_pct']:.0f} / {r['steal_pct']:.0f}",
            ]
            for r in rows
        ],
    )

    def verdict(r: dict[str, Any]) -> str:
        line = (
            f"- {names[r['path']]}, background {r['background']}: visible p99 "
            f"{r['visible_p99_us'] / 1e3:.2f} ms"
        )
        if r["path"] in floors:
            return line
        line += f", seen by the poller p99 {r['p99_us'] / 1e3:.2f} ms"
        f = c_floor.get(r["background"])
        if f is not None:
            line += (
                f"; {r['visible_p99_us'] / max(f['visible_p99_us'], 1e-9):.2f}x the C "
                f"floor's p99 ({f['visible_p99_us'] / 1e3:.2f} ms)"
            )
        if r["path"] == "raw":
            t = target_us.get(r["background"], 1000.0)
            line += f" (target ≤ {t / 1e3:g} ms: {'met' if r['visible_p99_us'] <= t else 'MISSED'})"
        return line

    verdicts = [verdict(r) for r in rows]
    return "\n\n".join(
        [
            f"# Latency: publish to visible in the segment{' (quick)' if quick else ''}",
            f"{meta['date']}, {meta['machine']}, Python {meta['python']}, commit {meta['commit']}. "
            + h.load_line(meta),
            f"{meta['seconds']:g} s per scenario; one frame at 100 msg/s, stamped with the "
            "publisher's ROS time (system clock) just before serializing and publishing. shmtf "
            "rows: the real writer, and a poller process calling Buffer.lookup every "
            f"~{meta['poll_us']:g} µs (plus the call). 'visible' is the writer's own "
            "CLOCK_MONOTONIC at the insert (it "
            "records it in the frame under the seqlock; read back by the poller as soon as it sees "
            "the new stamp, converted to the system clock with an offset measured at start) minus "
            "the stamp: publish to visible, with no poll resolution in it. 'seen by poller' is "
            "time.time_ns() - stamp when the poll noticed it, which adds up to one poll gap "
            "(shown). "
            "Floor rows: no writer; a raw rclpy subscription (the writer's QoS) records "
            "time.time_ns() - stamp on entering its callback, which is what a subscriber spun by "
            "rclpy's executor waits before it can do anything (the writer's ingest thread waits on "
            "its subscriptions itself, without the executor, so it can come in under it); the C "
            "floor records the same on entering the rmw's new-message callback of a C subscriber "
            "over rcl, where the writer's C loop takes: what delivery by DDS alone costs here. "
            "Loopback DDS "
            "(ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST). CPU figures over the first half of each "
            "run: the consumer's (writer or subscriber), the rest of the machine's ('other procs', "
            "the poller excluded) and what the hypervisor stole from this VM.",
            table,
            "\n".join(verdicts),
        ]
    )


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--seconds", type=float, default=None, help="per scenario (20, quick 6)")
    parser.add_argument(
        "--poll-us", type=float, default=100.0, help="poller's sleep between lookups, µs (0: spin)"
    )
    parser.add_argument(
        "--wait-load",
        type=float,
        default=None,
        metavar="L",
        help="first wait (up to 10 min) for the 1-min load to fall below L",
    )
    parser.add_argument("-v", "--verbose", action="store_true")
    parser.add_argument(
        "--paths",
        default="raw,python,generated,rclpy,rclfloor",
        help="consumers: raw (C loop), python, generated, rclpy and rclfloor (the floors)",
    )
    parser.add_argument("--role", help=argparse.SUPPRESS)
    parser.add_argument("--segment", help=argparse.SUPPRESS)
    args = parser.parse_args()
    seconds = args.seconds or (6.0 if args.quick else 20.0)
    if args.role == "poller":
        return role_poller(args.segment, seconds, args.poll_us)
    if args.role == "receiver":
        return role_receiver(seconds)
    if args.wait_load is not None:
        h.wait_for_quiet(args.wait_load, 600)
    meta = h.metadata(sys.argv)
    meta.update(seconds=seconds, poll_us=args.poll_us)
    rows = [
        scenario(path, bg, seconds, args.poll_us, args.verbose)
        for bg in (False, True)
        for path in args.paths.split(",")
    ]
    h.finish(meta)
    md = markdown(meta, rows, args.quick)
    name = "latency-quick" if args.quick else "latency"
    h.publish(name, {"meta": meta, "rows": rows}, md)
    return 0


if __name__ == "__main__":
    sys.exit(main())
