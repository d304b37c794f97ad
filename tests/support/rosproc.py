"""Child processes for the writer tests: ROS publishers and shmtf readers driven over stdin.

Run as ``python rosproc.py ROLE [ARGS]``. A child prints ``{"event": "ready", ...}`` once
set up, then reads one JSON command per line on stdin and answers each with one JSON line
(``{"event": "reply", ...}``) on stdout. It exits when stdin closes.

Roles:

``pub NAME``
    an rclpy node with publishers on ``/tf`` (tf2_ros's broadcaster QoS), ``/tf_static``
    (reliable, transient local, depth 1: tf2_ros's StaticTransformBroadcaster) and
    ``/clock``. Commands: ``tf`` / ``static`` (``transforms``: a list of
    ``[parent, child, stamp_ns, [x, y, z], [qx, qy, qz, qw]]``), ``raw`` (``topic``,
    ``hex``: bytes published as they are), ``clock`` (``ns``), ``wait_subs`` (``topic``,
    ``count``: wait until that many subscriptions are matched), ``flood`` (``count``, ``rate``,
    ``parent``, ``child``: that many /tf messages of one transform ``parent -> child``, paced at
    ``rate`` a second, each stamped with the system clock just before it is published; replies
    once all are sent, with ``sent`` and ``seconds``).
``reader SEGMENT TARGET SOURCE``
    no ROS: an ``shmtf.Buffer`` looking ``TARGET <- SOURCE`` up in a loop on a thread;
    ``stats`` replies with counts of successes and of each exception type, the last
    translation, and the incarnations seen.
``fallback SEGMENT``
    an rclpy node spun on a thread with ``shmtf.Buffer(node, fallback=True, timeout=0)``;
    ``lookup`` (``target``, ``source``) replies with the translation or the error and
    whether the fallback is active.
"""

from __future__ import annotations

import json
import sys
import threading
import time
from typing import Any


def emit(event: str, **data: Any) -> None:
    sys.stdout.write(json.dumps({"event": event, **data}) + "\n")
    sys.stdout.flush()


def commands() -> Any:
    for raw in sys.stdin:
        line = raw.strip()
        if line:
            yield json.loads(line)


def transform_msg(spec: list[Any]) -> Any:
    from geometry_msgs.msg import TransformStamped

    parent, child, stamp_ns, xyz, q = spec
    t = TransformStamped()
    t.header.frame_id = parent
    t.child_frame_id = child
    t.header.stamp.sec, t.header.stamp.nanosec = divmod(int(stamp_ns), 1_000_000_000)
    tr, rot = t.transform.translation, t.transform.rotation
    tr.x, tr.y, tr.z = (float(v) for v in xyz)
    rot.x, rot.y, rot.z, rot.w = (float(v) for v in q)
    return t


def role_pub(name: str) -> None:
    import rclpy
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from rosgraph_msgs.msg import Clock
    from tf2_msgs.msg import TFMessage

    rclpy.init()
    node = rclpy.create_node(name)
    static_qos = QoSProfile(
        depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL
    )
    pubs = {
        "/tf": node.create_publisher(TFMessage, "/tf", QoSProfile(depth=100)),
        "/tf_static": node.create_publisher(TFMessage, "/tf_static", static_qos),
        "/clock": node.create_publisher(Clock, "/clock", QoSProfile(depth=10)),
    }
    emit("ready", pid=__import__("os").getpid())
    for cmd in commands():
        op = cmd["op"]
        reply: dict[str, Any] = {}
        if op in ("tf", "static"):
            msg = TFMessage(transforms=[transform_msg(t) for t in cmd["transforms"]])
            pubs["/tf" if op == "tf" else "/tf_static"].publish(msg)
        elif op == "raw":
            pubs[cmd["topic"]].publish(bytes.fromhex(cmd["hex"]))
        elif op == "clock":
            msg = Clock()
            msg.clock.sec, msg.clock.nanosec = divmod(int(cmd["ns"]), 1_000_000_000)
            pubs["/clock"].publish(msg)
        elif op == "flood":
            t = transform_msg([cmd["parent"], cmd["child"], 0, [1.0, 0.0, 0.0], [0, 0, 0, 1]])
            msg = TFMessage(transforms=[t])
            stamp = msg.transforms[0].header.stamp
            period = 1.0 / float(cmd["rate"])
            t0 = time.monotonic()
            for i in range(int(cmd["count"])):
                delay = t0 + i * period - time.monotonic()
                if delay > 0:
                    time.sleep(delay)
                stamp.sec, stamp.nanosec = divmod(time.time_ns(), 1_000_000_000)
                pubs["/tf"].publish(msg)
            reply["sent"] = int(cmd["count"])
            reply["seconds"] = time.monotonic() - t0
        elif op == "wait_subs":
            deadline = time.monotonic() + float(cmd.get("timeout", 15.0))
            pub = pubs[cmd["topic"]]
            while pub.get_subscription_count() < int(cmd["count"]) and time.monotonic() < deadline:
                time.sleep(0.02)
            reply["count"] = pub.get_subscription_count()
        emit("reply", op=op, **reply)
    node.destroy_node()
    rclpy.try_shutdown()


def role_reader(segment: str, target: str, source: str) -> None:
    import shmtf

    buf = shmtf.Buffer(name=segment, timeout=10.0)
    stats: dict[str, Any] = {"ok": 0, "errors": {}, "last": None, "incarnations": []}
    lock = threading.Lock()
    stop = threading.Event()

    def loop() -> None:
        while not stop.is_set():
            try:
                t = buf.lookup(target, source, 0)
                with lock:
                    stats["ok"] += 1
                    stats["last"] = t.translation.tolist()
            except Exception as exc:
                with lock:
                    key = type(exc).__name__
                    stats["errors"][key] = stats["errors"].get(key, 0) + 1
                    stats["last_error"] = f"{key}: {exc}"
            reader = buf._reader
            inc = getattr(reader, "incarnation", None) if reader is not None else None
            with lock:
                if inc is not None and inc not in stats["incarnations"]:
                    stats["incarnations"].append(inc)
            time.sleep(0.001)

    thread = threading.Thread(target=loop, daemon=True)
    thread.start()
    emit("ready")
    for cmd in commands():
        if cmd["op"] == "stats":
            with lock:
                emit(
                    "reply",
                    op="stats",
                    **json.loads(json.dumps(stats)),
                    status=buf.writer_status().value,
                )
    stop.set()
    thread.join(2.0)
    buf.close()


def role_fallback(segment: str) -> None:
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    import shmtf

    rclpy.init()
    node = rclpy.create_node("shmtf_test_fallback")
    buf = shmtf.Buffer(node=node, name=segment, timeout=0.0, fallback=True)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    threading.Thread(target=executor.spin, daemon=True).start()
    emit("ready", fallback=buf.fallback_active)
    for cmd in commands():
        if cmd["op"] == "lookup":
            try:
                t = buf.lookup(cmd["target"], cmd["source"], 0)
                emit(
                    "reply",
                    ok=True,
                    translation=t.translation.tolist(),
                    fallback=buf.fallback_active,
                    status=buf.writer_status().value,
                )
            except Exception as exc:
                emit(
                    "reply",
                    ok=False,
                    error=f"{type(exc).__name__}: {exc}",
                    fallback=buf.fallback_active,
                )
    buf.close()
    executor.shutdown(timeout_sec=1.0)
    node.destroy_node()
    rclpy.try_shutdown()


if __name__ == "__main__":
    role, *args = sys.argv[1:]
    {"pub": role_pub, "reader": role_reader, "fallback": role_fallback}[role](*args)
