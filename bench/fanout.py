"""Fan-out: K processes that need transforms, with shmtf and with a listener in every process.

Run from the repository root::

    .venv/bin/python bench/fanout.py           # K = 1, 2, 4, 8 at 200 and 1000 msg/s, ~6 min
    .venv/bin/python bench/fanout.py --quick   # K = 1, 8, shorter windows, ~2 min

For every /tf rate R (messages a second from ``shmtf.tools.simrobot``, with its 27 static
frames; 5 transforms a message at 200 msg/s and 1 at 1000 msg/s, the loads tf2_ros listeners
were first measured under on this machine, unless ``--per-msg`` is given) and every K, two
configurations are measured one after the other, the order alternating:

* **shmtf**: one ``shmtf-writer`` (raw CDR path) and K reader processes, plain Python without
  rclpy, each doing ``Buffer.lookup("map", "base_link")`` and ``Buffer.lookup("map",
  "velodyne_top")`` at 20 Hz;
* **listeners**: K rclpy processes, each a node with tf2_ros TransformListener's subscriptions
  (``/tf`` depth 100 reliable volatile, ``/tf_static`` depth 100 reliable transient local) that
  takes every ``TFMessage`` as a generated message (rclpy deserializes it) and inserts every
  ``TransformStamped`` into a dict-of-sorted-lists buffer with a 10 s cache, and does the same
  two lookups (latest common time, interpolated, composed) at 20 Hz. tf2_ros is not installable
  here; this stand-in does the work its TransformListener does (the Python side of it:
  deserializing and storing; tf2's C++ insert is cheaper than this dict insert, and
  rclpy's take-and-deserialize is most of a listener's cost: bench/ingest.py's rclpy floor).

Over a window of ``--window`` seconds, after every process has done a successful lookup and
the graph has settled, it reads ``/proc/<pid>/stat`` (utime + stime), ``/proc/<pid>/status``
(VmRSS, RssShmem, Threads) and ``/proc/<pid>/smaps_rollup`` (Pss) of every process of each
side: the writer is in the shmtf side; the publisher is in neither (it is the same process in
both) and is reported on its own. DDS participants are counted from the ROS graph: an observer
process lists the nodes (``Node.get_node_names_and_namespaces``) before the window, and its own
node and the publisher's are taken out; every process here has one rclpy context with one
node, so nodes and participants are the same number. Each consumer also reports what it
received, so a side that cannot keep up with the topic shows it.

Writes ``bench/results/fanout.{json,md}`` (``--quick``: ``fanout-quick.*``).
"""

from __future__ import annotations

import argparse
import bisect
import json
import math
import os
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

LOOKUPS = (("map", "base_link"), ("map", "velodyne_top"))
LOOKUP_HZ = 20.0
READY_TIMEOUT_S = 90.0


def emit(event: str, **data: object) -> None:
    sys.stdout.write(json.dumps({"event": event, **data}) + "\n")
    sys.stdout.flush()


# --------------------------------------------------------------------------- the shmtf reader


def role_reader(segment: str) -> int:
    """A reader process: two Buffer.lookup calls at 20 Hz, counts reported every second."""
    from shmtf import Buffer, TransformException

    stop = []
    signal.signal(signal.SIGINT, lambda *_: stop.append(1))
    signal.signal(signal.SIGTERM, lambda *_: stop.append(1))
    buf = Buffer(name=segment, timeout=READY_TIMEOUT_S)
    while not all(buf.can_transform(t, s, 0) for t, s in LOOKUPS):
        if stop:
            return 1
        time.sleep(0.05)
    emit("ready")
    ok = fail = 0
    period = 1.0 / LOOKUP_HZ
    next_at = next_tick = time.monotonic()
    while not stop:
        next_at += period
        for target, source in LOOKUPS:
            try:
                buf.lookup(target, source)
                ok += 1
            except TransformException:
                fail += 1
        now = time.monotonic()
        if now >= next_tick:
            emit("tick", lookups=ok, failed=fail)
            next_tick += 1.0
        time.sleep(max(0.0, next_at - time.monotonic()))
    buf.close()
    return 0


# --------------------------------------------------------------------------- the listener stand-in


def _qmul(a: tuple[float, ...], b: tuple[float, ...]) -> tuple[float, float, float, float]:
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return (
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
        aw * bw - ax * bx - ay * by - az * bz,
    )


def _rotate(q: tuple[float, ...], v: tuple[float, ...]) -> tuple[float, float, float]:
    x, y, z, _ = _qmul(_qmul(q, (*v, 0.0)), (-q[0], -q[1], -q[2], q[3]))
    return (x, y, z)


def _slerp(a: tuple[float, ...], b: tuple[float, ...], r: float) -> tuple[float, ...]:
    dot = sum(x * y for x, y in zip(a, b, strict=True))
    if dot < 0:
        b, dot = tuple(-x for x in b), -dot
    if dot > 0.9995:
        out = tuple(x + r * (y - x) for x, y in zip(a, b, strict=True))
    else:
        th = math.acos(dot)
        sa, sb = math.sin((1 - r) * th), math.sin(r * th)
        out = tuple((sa * x + sb * y) / math.sin(th) for x, y in zip(a, b, strict=True))
    n = math.sqrt(sum(x * x for x in out))
    return tuple(x / n for x in out)


class DictBuffer:
    """A minimal tf buffer in Python: per child frame a list of samples sorted by stamp.

    Samples are ``(stamp_ns, parent, (tx, ty, tz), (qx, qy, qz, qw))``. Dynamic frames keep
    ``cache_ns`` of history; a static frame keeps one sample. ``lookup(target, source)`` is
    tf2's latest-common-time lookup: each chain up to the root, interpolated at the oldest of
    the newest stamps on the way (lerp, slerp), composed.
    """

    def __init__(self, cache_ns: int = 10_000_000_000) -> None:
        self.cache_ns = cache_ns
        self.frames: dict[str, list[tuple[int, str, tuple[float, ...], tuple[float, ...]]]] = {}
        self.static: set[str] = set()
        self.inserted = 0

    def set_transform(self, msg: Any, static: bool) -> None:
        stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        tr, rot = msg.transform.translation, msg.transform.rotation
        sample = (stamp, msg.header.frame_id, (tr.x, tr.y, tr.z), (rot.x, rot.y, rot.z, rot.w))
        child = msg.child_frame_id
        self.inserted += 1
        if static:
            self.frames[child] = [sample]
            self.static.add(child)
            return
        samples = self.frames.setdefault(child, [])
        if samples and stamp < samples[-1][0] - self.cache_ns:
            return
        i = bisect.bisect_left(samples, stamp, key=lambda s: s[0])
        if i < len(samples) and samples[i][0] == stamp:
            return
        samples.insert(i, sample)
        cut = bisect.bisect_left(samples, samples[-1][0] - self.cache_ns, key=lambda s: s[0])
        if cut:
            del samples[:cut]

    def _chain(self, frame: str) -> list[str]:
        out = [frame]
        while frame in self.frames and len(out) < 1000:
            frame = self.frames[frame][-1][1]
            out.append(frame)
        return out

    def _at(self, frame: str, t: int) -> tuple[tuple[float, ...], tuple[float, ...]]:
        samples = self.frames[frame]
        if frame in self.static or len(samples) == 1:
            return samples[0][2], samples[0][3]
        i = bisect.bisect_left(samples, t, key=lambda s: s[0])
        if i == len(samples):
            raise LookupError("extrapolation into the future")
        if samples[i][0] == t or i == 0:
            return samples[i][2], samples[i][3]
        a, b = samples[i - 1], samples[i]
        r = (t - a[0]) / (b[0] - a[0])
        return (
            tuple(x + r * (y - x) for x, y in zip(a[2], b[2], strict=True)),
            _slerp(a[3], b[3], r),
        )

    def _to_root(self, chain: list[str], t: int) -> tuple[tuple[float, ...], tuple[float, ...]]:
        pos: tuple[float, ...] = (0.0, 0.0, 0.0)
        rot: tuple[float, ...] = (0.0, 0.0, 0.0, 1.0)
        for frame in chain[:-1]:
            p, q = self._at(frame, t)
            r = _rotate(q, pos)
            pos, rot = (p[0] + r[0], p[1] + r[1], p[2] + r[2]), _qmul(q, rot)
        return pos, rot

    def lookup(self, target: str, source: str) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """The transform from ``source`` into ``target`` at their latest common time."""
        tc, sc = self._chain(target), self._chain(source)
        if tc[-1] != sc[-1]:
            raise LookupError(f"{target} and {source} are not connected")
        dynamic = [self.frames[f][-1][0] for f in (*tc[:-1], *sc[:-1]) if f not in self.static]
        t = min(dynamic) if dynamic else 0
        tp, tq = self._to_root(tc, t)
        sp, sq = self._to_root(sc, t)
        inv = (-tq[0], -tq[1], -tq[2], tq[3])
        d = _rotate(inv, (sp[0] - tp[0], sp[1] - tp[1], sp[2] - tp[2]))
        return d, _qmul(inv, sq)


def role_listener(name: str) -> int:
    """A listener process: rclpy node, /tf and /tf_static into a DictBuffer, lookups at 20 Hz."""
    import rclpy
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from tf2_msgs.msg import TFMessage

    rclpy.init()
    node = rclpy.create_node(name)
    buf = DictBuffer()
    counts = {"messages": 0, "lookups": 0, "failed": 0}
    ready = []

    def on_tf(msg: Any, static: bool = False) -> None:
        counts["messages"] += 1
        for t in msg.transforms:
            buf.set_transform(t, static)

    def on_timer() -> None:
        for target, source in LOOKUPS:
            try:
                buf.lookup(target, source)
                counts["lookups"] += 1
            except LookupError:
                counts["failed"] += 1
        if not ready and counts["lookups"] >= 2 and counts["failed"] == 0:
            ready.append(1)
            emit("ready")
        elif not ready:
            counts["lookups"] = counts["failed"] = 0

    node.create_subscription(TFMessage, "/tf", on_tf, QoSProfile(depth=100))
    static_qos = QoSProfile(
        depth=100,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL,
    )
    node.create_subscription(TFMessage, "/tf_static", lambda m: on_tf(m, True), static_qos)
    node.create_timer(1.0 / LOOKUP_HZ, on_timer)
    node.create_timer(1.0, lambda: emit("tick", inserted=buf.inserted, **counts))
    return h.spin_until_stopped(node)


NOT_COUNTED = ("fanout_observer", "shmtf_simrobot")


def role_observer(seconds: float, expect: int) -> int:
    """List the ROS graph's nodes once ``expect`` of them (observer and publisher not counted)
    have been discovered, or after ``seconds``, whichever comes first."""
    import rclpy

    rclpy.init()
    node = rclpy.create_node("fanout_observer")
    deadline = time.monotonic() + seconds
    names: list[str] = []
    while time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.1)
        names = sorted(n for n, _ in node.get_node_names_and_namespaces())
        if len([n for n in names if n not in NOT_COUNTED]) >= expect:
            break
    emit("nodes", names=names)
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


# --------------------------------------------------------------------------- the harness


def _last(c: procs.Child, name: str, timeout_s: float = 3.0) -> dict[str, Any]:
    """The newest event ``name`` of ``c`` (waiting for one if none is queued)."""
    last = None
    while not c.events.empty():
        e = c.events.get_nowait()
        if e["event"] == name:
            last = e
    return last if last is not None else c.wait_event(name, timeout_s)


def run_point(
    side: str, k: int, rate: float, per_msg: int, window_s: float, verbose: bool
) -> dict[str, Any]:
    """Measure one side at one K and rate; return its figures."""
    from shmtf.reader import snapshot

    domain = procs.random_domain()
    segment = procs.unique_segment("fanout")
    env = procs.ros_env(domain, segment)
    me = str(Path(__file__).resolve())
    children: list[procs.Child] = []
    load = os.getloadavg()
    with h.cleanup(children, [segment]):
        if side == "shmtf":
            writer = h.child(
                "writer", procs.writer_command(segment, raw=True), env, verbose=verbose
            )
            children.append(writer.start())
            procs.wait_for_segment(writer, segment, READY_TIMEOUT_S)
        pub = h.child(
            "publisher",
            h.py(
                "-m",
                "shmtf.tools.simrobot",
                "--rate",
                str(rate),
                "--per-msg",
                str(per_msg),
                "--json",
                "--tick",
                "0.5",
            ),
            env,
            verbose=verbose,
        )
        children.append(pub.start())
        consumers = []
        for i in range(k):
            role = (
                ["--role", "reader", "--segment", segment]
                if side == "shmtf"
                else ["--role", "listener", "--name", f"listener_{i}"]
            )
            c = h.child(f"{side}-{i}", h.py(me, *role), env, verbose=verbose)
            consumers.append(c.start())
        children.extend(consumers)
        pub.wait_event("ready", READY_TIMEOUT_S)
        for c in consumers:
            c.wait_event("ready", READY_TIMEOUT_S)
        # The observer waits until it has discovered the nodes this side should have, for at
        # most 20 s; what it reports is what it saw, not the expectation.
        expect = 1 if side == "shmtf" else k
        observer = h.child(
            "observer",
            h.py(me, "--role", "observer", "--seconds", "20", "--expect", str(expect)),
            env,
        )
        children.append(observer.start())
        names = observer.wait_event("nodes", 40.0)["names"]
        assert observer.proc is not None
        observer.proc.wait(timeout=10)
        time.sleep(1.0)  # let the observer's departure settle

        pids = {c.name: c.pid for c in consumers}
        if side == "shmtf":
            pids["writer"] = children[0].pid
        pids["publisher"] = pub.pid
        before = {c.name: _last(c, "tick") for c in (*consumers, pub)}
        header0 = snapshot(segment).header if side == "shmtf" else None
        win = h.Window(pids)
        win.start()
        time.sleep(window_s)
        win.stop()
        header1 = snapshot(segment).header if side == "shmtf" else None
        after = {c.name: _last(c, "tick") for c in (*consumers, pub)}
        dt = win.seconds

    side_keys = [n for n in pids if n != "publisher"]
    cons = [c.name for c in consumers]
    cpu = {n: win.cpu_pct(n) for n in pids}
    received = []
    lookups = failed = 0
    for n in cons:
        a, b = before[n], after[n]
        span = b["at_s"] - a["at_s"] or 1.0
        if side == "listeners":
            received.append((b["messages"] - a["messages"]) / span)
        lookups += b["lookups"] - a["lookups"]
        failed += b["failed"] - a["failed"]
    if side == "shmtf":
        assert header0 is not None and header1 is not None
        received.append((int(header1["messages"]) - int(header0["messages"])) / dt)
    nodes = [n for n in names if n not in NOT_COUNTED]
    pa, pb = before[pub.name], after[pub.name]
    published = (pb["messages"] - pa["messages"]) / ((pb["at_s"] - pa["at_s"]) or 1.0)
    return {
        "side": side,
        "k": k,
        "rate": rate,
        "per_msg": per_msg,
        "window_s": dt,
        "loadavg_at_start": list(load),
        "others_pct": win.others_pct,
        "steal_pct": win.steal_pct,
        "cpu_pct_total": sum(cpu[n] for n in side_keys),
        "cpu_pct": cpu,
        "consumer_cpu_pct_mean": sum(cpu[n] for n in cons) / k,
        "consumer_cpu_pct_max": max(cpu[n] for n in cons),
        "writer_cpu_pct": cpu.get("writer"),
        "publisher_cpu_pct": cpu["publisher"],
        "rss_kb_sum": sum(win.after[n].rss_kb for n in side_keys),
        "shmem_kb_sum": sum(win.after[n].shmem_kb for n in side_keys),
        "pss_kb_sum": sum(win.after[n].pss_kb for n in side_keys),
        "threads_sum": sum(win.after[n].threads for n in side_keys),
        "ros_nodes": nodes,
        "participants": len(nodes),
        "published_msg_per_s": published,
        "received_msg_per_s_min": min(received),
        "received_msg_per_s_mean": sum(received) / len(received),
        "kept_up": min(received) >= 0.97 * published,
        # A side that fell behind would have used about this much to keep up (CPU taken as
        # proportional to the messages taken): an estimate, marked as such in the table.
        "cpu_pct_total_if_kept_up": (
            sum(cpu[n] for n in side_keys) * published / max(sum(received) / len(received), 1e-9)
        ),
        "lookups": lookups,
        "lookups_failed": failed,
    }


def markdown(meta: dict[str, Any], points: list[dict[str, Any]], quick: bool) -> str:
    by = {(p["rate"], p["k"], p["side"]): p for p in points}
    rows = []
    order = sorted(by.items(), key=lambda kv: (kv[0][0], kv[0][1], kv[0][2] != "shmtf"))
    for (rate, k, side), p in order:
        other = by.get((rate, k, "listeners" if side == "shmtf" else "shmtf"))
        ratio = ""
        if side == "shmtf" and other:
            ratio = f"{other['cpu_pct_total'] / max(p['cpu_pct_total'], 1e-9):.1f}x"
            if not other["kept_up"]:
                est = other["cpu_pct_total_if_kept_up"] / max(p["cpu_pct_total"], 1e-9)
                ratio += f" (~{est:.1f}x if they had kept up)"
        rows.append(
            [
                f"{rate:g} x {p['per_msg']}",
                k,
                side,
                f"{p['cpu_pct_total']:.1f}",
                "" if p["writer_cpu_pct"] is None else f"{p['writer_cpu_pct']:.1f}",
                f"{p['consumer_cpu_pct_mean']:.2f}",
                ratio,
                f"{p['rss_kb_sum'] / 1024:.0f}",
                f"{p['pss_kb_sum'] / 1024:.0f}",
                p["threads_sum"],
                p["participants"],
                f"{p['published_msg_per_s']:.0f}",
                f"{p['received_msg_per_s_min']:.0f}{'' if p['kept_up'] else ' (behind)'}",
                f"{p['publisher_cpu_pct']:.1f}",
                f"{p['others_pct']:.0f} / {p['steal_pct']:.0f}",
            ]
        )
    table = h.md_table(
        [
            "/tf msg/s x transforms",
            "K",
            "side",
            "CPU % total",
            "writer %",
            "per consumer %",
            "listeners/shmtf CPU",
            "RSS MB sum",
            "PSS MB sum",
            "threads",
            "DDS participants",
            "published msg/s",
            "min received msg/s",
            "publisher %",
            "other procs / steal %",
        ],
        rows,
    )
    rates = sorted({p["rate"] for p in points})
    k8 = [(by.get((r, 8, "shmtf")), by.get((r, 8, "listeners"))) for r in rates]
    verdicts = []
    for s, lst in k8:
        if s and lst:
            ok = s["cpu_pct_total"] * 5 <= lst["cpu_pct_total"]
            behind = (
                ""
                if lst["kept_up"]
                else (
                    " The listeners did not keep up (slowest took "
                    f"{lst['received_msg_per_s_min']:.0f} of {lst['published_msg_per_s']:.0f}"
                    " msg/s), so their figure is a lower bound;"
                    f" keeping up would have taken ~{lst['cpu_pct_total_if_kept_up']:.0f} % "
                    f"(~{lst['cpu_pct_total_if_kept_up'] / max(s['cpu_pct_total'], 1e-9):.1f}x),"
                    " more than they got on this machine during the window."
                )
            )
            verdicts.append(
                f"- {s['rate']:g} msg/s, K=8: shmtf {s['cpu_pct_total']:.1f} % vs "
                f"listeners {lst['cpu_pct_total']:.1f} % of a core "
                f"({lst['cpu_pct_total'] / max(s['cpu_pct_total'], 1e-9):.1f}x): "
                f"target ≤ 1/5 {'met' if ok else 'MISSED'}.{behind}"
            )
    readers = [p for p in points if p["side"] == "shmtf"]
    if readers:
        worst = max(p["consumer_cpu_pct_max"] for p in readers)
        verdicts.append(
            f"- Largest CPU of one shmtf reader process: {worst:.2f} % of a core "
            f"(target ≤ 1 %: {'met' if worst <= 1.0 else 'MISSED'})."
        )
    loads = ", ".join(
        sorted({f"{p['per_msg']} transforms/msg at {p['rate']:g} msg/s" for p in points})
    )
    return "\n\n".join(
        [
            f"# Fan-out: shmtf vs a listener per process{' (quick)' if quick else ''}",
            f"{meta['date']}, {meta['machine']}, Python {meta['python']}, commit {meta['commit']}. "
            + h.load_line(meta),
            f"Each point: {points[0]['window_s']:.1f} s window; /tf from one simrobot publisher "
            f"({loads}; 27 static frames); every consumer "
            f"does {len(LOOKUPS)} lookups at {LOOKUP_HZ:g} Hz. CPU is user+sys from "
            "/proc/<pid>/stat in % of one core, summed over the side's processes: "
            "shmtf = writer + K readers, "
            "listeners = K listener processes; the publisher is excluded from both and shown on "
            "its own. RSS sums count the shared pages (libraries, the segment) once per process; "
            "PSS sums count them once. DDS participants = ROS nodes seen by an observer process, "
            "without the observer and the publisher (one context per process). 'published' is the "
            "publisher's own count over the window; 'min received' is the lowest "
            "rate at which a consumer (the writer, or each listener) took messages: below the "
            "published rate means it did not keep up. 'other procs' is the CPU the rest of the "
            "machine used during the window (shared machine), 'steal' what the hypervisor took. "
            "The listener is a faithful stand-in for tf2_ros's TransformListener (rclpy "
            "subscription, generated messages, a Python dict-of-lists buffer), not tf2_ros "
            "itself, which cannot be installed here.",
            table,
            "\n".join(verdicts),
        ]
    )


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="K = 1, 8 and 4 s windows")
    parser.add_argument("--k", type=int, nargs="+", help="values of K (default 1 2 4 8)")
    parser.add_argument("--rates", type=float, nargs="+", default=[200.0, 1000.0])
    parser.add_argument(
        "--per-msg",
        type=int,
        default=None,
        help="transforms per message (default 5 at 200 msg/s, else 1)",
    )
    parser.add_argument("--window", type=float, default=None, help="seconds (default 8, quick 4)")
    parser.add_argument(
        "--wait-load",
        type=float,
        default=None,
        metavar="L",
        help="first wait (up to 10 min) for the 1-min load to fall below L",
    )
    parser.add_argument("-v", "--verbose", action="store_true", help="echo the children's output")
    parser.add_argument("--role", help=argparse.SUPPRESS)
    parser.add_argument("--segment", help=argparse.SUPPRESS)
    parser.add_argument("--name", help=argparse.SUPPRESS)
    parser.add_argument("--seconds", type=float, default=20.0, help=argparse.SUPPRESS)
    parser.add_argument("--expect", type=int, default=1, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.role == "reader":
        return role_reader(args.segment)
    if args.role == "listener":
        return role_listener(args.name)
    if args.role == "observer":
        return role_observer(args.seconds, args.expect)
    ks = args.k or ([1, 8] if args.quick else [1, 2, 4, 8])
    window = args.window or (4.0 if args.quick else 8.0)
    if args.wait_load is not None:
        h.wait_for_quiet(args.wait_load, 600)
    meta = h.metadata(sys.argv)
    points = []
    flip = False
    t0 = time.monotonic()
    for rate in args.rates:
        for k in ks:
            sides = ["listeners", "shmtf"] if flip else ["shmtf", "listeners"]
            flip = not flip
            for side in sides:
                per_msg = args.per_msg or (5 if rate <= 200 else 1)
                p = run_point(side, k, rate, per_msg, window, args.verbose)
                points.append(p)
                print(
                    f"{rate:6g} msg/s K={k} {side:9s}: CPU {p['cpu_pct_total']:6.1f} % "
                    f"(per consumer {p['consumer_cpu_pct_mean']:.2f} %, writer "
                    f"{p['writer_cpu_pct'] or 0:.1f} %), RSS {p['rss_kb_sum'] / 1024:.0f} MB, "
                    f"threads {p['threads_sum']}, participants {p['participants']}, "
                    f"received >= {p['received_msg_per_s_min']:.0f} msg/s, "
                    f"others {p['others_pct']:.0f} %, steal {p['steal_pct']:.0f} %",
                    flush=True,
                )
    h.finish(meta)
    meta["wall_s"] = time.monotonic() - t0
    md = markdown(meta, points, args.quick)
    name = "fanout-quick" if args.quick else "fanout"
    h.publish(name, {"meta": meta, "points": points}, md)
    return 0


if __name__ == "__main__":
    sys.exit(main())
