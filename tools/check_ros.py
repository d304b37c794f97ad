#!/usr/bin/env python3
"""Check that the ROS 2 environment set up by ``tools/bootstrap.sh`` works end to end.

Runs, each in processes of their own started from this interpreter:

1. ``/tf``: one process publishes ``tf2_msgs/msg/TFMessage`` (one transform) with rclpy, another
   receives it twice over, with a typed subscription and with ``raw=True``. Checks that the raw
   callback gets ``bytes`` holding the serialized CDR with its 4-byte encapsulation header, that
   those bytes equal ``rclpy.serialization.serialize_message`` of the typed message and that
   ``deserialize_message`` gives the typed message back. Prints a hex dump of the raw bytes.
2. ``/tf_static``: a publisher with reliable, transient-local, depth-1 QoS publishes once; a
   subscriber started a second later (a late joiner) with the same QoS must get the message, and
   a volatile subscriber in the same process must not (the control).
3. Start-up cost: time to import rclpy and to create a node, seen from inside the process, and
   from spawning the process until it is ready, against a bare ``python -c pass``.

Traffic stays on this machine (``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``) on an unusual
``ROS_DOMAIN_ID`` (random in 60..99 unless ``--domain`` is given). Exits 0 when every check
passed, 1 otherwise. Usage::

    .venv/bin/python tools/check_ros.py [--domain N] [--json]
"""

from __future__ import annotations

import argparse
import json
import os
import queue
import random
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from collections.abc import Callable, Iterator

    from geometry_msgs.msg import TransformStamped
    from rclpy.node import Node
    from rclpy.qos import QoSProfile
    from tf2_msgs.msg import TFMessage

T_START = time.monotonic()

#: Transform published by the checks, chosen so every field is recognisable in a hex dump.
SAMPLE: dict[str, Any] = {
    "sec": 1,
    "nanosec": 2,
    "frame_id": "world",
    "child_frame_id": "base_link",
    "translation": [1.0, 2.0, 3.0],
    "rotation": [0.0, 0.0, 0.0, 1.0],  # x, y, z, w as in ROS
}

CHILD_TIMEOUT_S = 20.0


# --------------------------------------------------------------------------- child side


def emit(event: str, **data: object) -> None:
    """Send one JSON line to the parent on stdout.

    Args:
        event: Name of the event.
        **data: JSON-serialisable payload.
    """
    sys.stdout.write(json.dumps({"event": event, **data}) + "\n")
    sys.stdout.flush()


def sample_transform() -> TransformStamped:
    """Build the sample transform described by ``SAMPLE``.

    Returns:
        A ``geometry_msgs/TransformStamped`` taking points from ``child_frame_id`` into
        ``frame_id``.
    """
    from geometry_msgs.msg import TransformStamped

    t = TransformStamped()
    t.header.stamp.sec = SAMPLE["sec"]
    t.header.stamp.nanosec = SAMPLE["nanosec"]
    t.header.frame_id = SAMPLE["frame_id"]
    t.child_frame_id = SAMPLE["child_frame_id"]
    tr, rot = t.transform.translation, t.transform.rotation
    tr.x, tr.y, tr.z = SAMPLE["translation"]
    rot.x, rot.y, rot.z, rot.w = SAMPLE["rotation"]
    return t


def describe(msg: TFMessage) -> list[dict[str, Any]]:
    """Turn a TFMessage into plain data for comparison in the parent.

    Args:
        msg: Message to describe.

    Returns:
        One dict per transform.
    """
    out = []
    for t in msg.transforms:
        tr, rot = t.transform.translation, t.transform.rotation
        out.append(
            {
                "sec": t.header.stamp.sec,
                "nanosec": t.header.stamp.nanosec,
                "frame_id": t.header.frame_id,
                "child_frame_id": t.child_frame_id,
                "translation": [tr.x, tr.y, tr.z],
                "rotation": [rot.x, rot.y, rot.z, rot.w],
            }
        )
    return out


def start_ros(name: str) -> Node:
    """Import rclpy, init it and create a node, reporting the time each step took.

    Args:
        name: Node name.

    Returns:
        The node.
    """
    t0 = time.monotonic()
    import rclpy

    t1 = time.monotonic()
    import tf2_msgs.msg  # noqa: F401

    t2 = time.monotonic()
    rclpy.init()
    node = rclpy.create_node(name)
    t3 = time.monotonic()
    emit(
        "ready",
        since_start_s=t0 - T_START,
        import_s=t1 - t0,
        import_msgs_s=t2 - t1,
        init_and_node_s=t3 - t2,
        domain=os.environ.get("ROS_DOMAIN_ID"),
    )
    return node


def spin_until(node: Node, done: Callable[[], bool], timeout_s: float) -> bool:
    """Spin ``node`` until ``done()`` is true or ``timeout_s`` passes.

    Args:
        node: rclpy node.
        done: Zero-argument callable.
        timeout_s: Upper bound in seconds.

    Returns:
        Whether ``done()`` became true.
    """
    import rclpy

    deadline = time.monotonic() + timeout_s
    while not done() and time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.05)
    return bool(done())


def role_tf_pub(duration_s: float) -> None:
    """Publish a one-transform TFMessage on /tf at 20 Hz for ``duration_s`` seconds.

    Args:
        duration_s: How long to publish.
    """
    node = start_ros("shmtf_check_tf_pub")
    from rclpy.qos import QoSProfile
    from tf2_msgs.msg import TFMessage

    pub = node.create_publisher(TFMessage, "/tf", QoSProfile(depth=100))
    msg = TFMessage(transforms=[sample_transform()])
    count = 0
    deadline = time.monotonic() + duration_s
    while time.monotonic() < deadline:
        pub.publish(msg)
        count += 1
        spin_until(node, lambda: False, 0.05)
    emit("published", count=count)


def role_tf_sub(count: int) -> None:
    """Receive /tf both typed and raw until ``count`` of each arrived, then report.

    Args:
        count: Messages to collect per subscription.
    """
    node = start_ros("shmtf_check_tf_sub")
    from rclpy.qos import QoSProfile
    from rclpy.serialization import deserialize_message, serialize_message
    from tf2_msgs.msg import TFMessage

    typed: list[TFMessage] = []
    raw: list[Any] = []
    qos = QoSProfile(depth=100)
    node.create_subscription(TFMessage, "/tf", typed.append, qos)
    node.create_subscription(TFMessage, "/tf", raw.append, qos, raw=True)
    t0 = time.monotonic()
    ok = spin_until(node, lambda: len(typed) >= count and len(raw) >= count, CHILD_TIMEOUT_S)
    first_s = time.monotonic() - t0
    if not ok:
        emit("result", ok=False, typed=len(typed), raw=len(raw))
        return
    # Every message published is the same, so any raw one can be compared with any typed one.
    data, from_typed = raw[0], typed[0]
    from_raw = deserialize_message(data, TFMessage) if isinstance(data, bytes) else None
    emit(
        "result",
        ok=True,
        wait_s=first_s,
        typed=len(typed),
        raw=len(raw),
        raw_type=type(data).__name__,
        raw_hex=data.hex() if isinstance(data, bytes) else None,
        typed_msg=describe(from_typed),
        deserialized_raw=describe(from_raw) if from_raw is not None else None,
        reserialized_hex=serialize_message(from_typed).hex(),
    )


def static_qos(*, transient: bool) -> QoSProfile:
    """Return the /tf_static QoS (reliable, keep last 1), transient-local or volatile.

    Args:
        transient: Transient-local durability if true, volatile if false.

    Returns:
        An rclpy ``QoSProfile``.
    """
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(
        depth=1,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if transient else DurabilityPolicy.VOLATILE,
    )


def role_static_pub(duration_s: float) -> None:
    """Publish one TFMessage on /tf_static (transient local) once, then stay up.

    Args:
        duration_s: How long to stay up after publishing.
    """
    node = start_ros("shmtf_check_static_pub")
    from tf2_msgs.msg import TFMessage

    pub = node.create_publisher(TFMessage, "/tf_static", static_qos(transient=True))
    pub.publish(TFMessage(transforms=[sample_transform()]))
    emit("published", count=1)
    spin_until(node, lambda: False, duration_s)


def role_static_sub() -> None:
    """Join /tf_static late with a transient-local and a volatile subscription, then report."""
    node = start_ros("shmtf_check_static_sub")
    from tf2_msgs.msg import TFMessage

    latched: list[TFMessage] = []
    volatile: list[TFMessage] = []
    node.create_subscription(TFMessage, "/tf_static", latched.append, static_qos(transient=True))
    node.create_subscription(TFMessage, "/tf_static", volatile.append, static_qos(transient=False))
    t0 = time.monotonic()
    ok = spin_until(node, lambda: bool(latched), CHILD_TIMEOUT_S / 2)
    wait_s = time.monotonic() - t0
    spin_until(node, lambda: False, 1.0)  # give the volatile one a chance to (wrongly) get it
    emit(
        "result",
        ok=ok,
        wait_s=wait_s,
        latched=len(latched),
        volatile=len(volatile),
        typed_msg=describe(latched[0]) if latched else None,
    )


# --------------------------------------------------------------------------- parent side


@dataclass
class Child:
    """A child process running one role, with its JSON events read on a thread."""

    role: list[str]
    env: dict[str, str]
    spawned_at: float = 0.0
    proc: subprocess.Popen[str] | None = None
    events: queue.Queue[dict[str, Any]] = field(default_factory=queue.Queue)
    stderr: list[str] = field(default_factory=list)

    def start(self) -> Child:
        """Spawn the process.

        Returns:
            ``self``.
        """
        self.spawned_at = time.monotonic()
        self.proc = subprocess.Popen(
            [sys.executable, os.path.abspath(__file__), "--role", *self.role],
            env=self.env,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        threading.Thread(target=self._read_stdout, daemon=True).start()
        threading.Thread(target=self._read_stderr, daemon=True).start()
        return self

    def _read_stdout(self) -> None:
        assert self.proc is not None
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            try:
                event = json.loads(line)
            except json.JSONDecodeError:
                continue
            event["at_s"] = time.monotonic() - self.spawned_at
            self.events.put(event)

    def _read_stderr(self) -> None:
        assert self.proc is not None
        assert self.proc.stderr is not None
        self.stderr.extend(self.proc.stderr)

    def wait_event(self, name: str, timeout_s: float = CHILD_TIMEOUT_S) -> dict[str, Any]:
        """Wait for the child's next event called ``name``.

        Args:
            name: Event name.
            timeout_s: Upper bound in seconds.

        Returns:
            The event.

        Raises:
            RuntimeError: On time-out, or if the child exits first; with its stderr.
        """
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            try:
                event = self.events.get(timeout=0.1)
            except queue.Empty:
                if self.proc is not None and self.proc.poll() is not None and self.events.empty():
                    break
                continue
            if event["event"] == name:
                return event
        msg = f"{self.role[0]}: no {name!r} event; stderr:\n{''.join(self.stderr[-20:])}"
        raise RuntimeError(msg)

    def stop(self) -> None:
        """Terminate the child if it still runs, and reap it."""
        if self.proc is None:
            return
        if self.proc.poll() is None:
            self.proc.terminate()
        try:
            self.proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()


def hexdump(data: bytes, width: int = 16) -> Iterator[str]:
    """Yield ``xxd``-style lines for ``data``.

    Args:
        data: Bytes to show.
        width: Bytes per line.

    Yields:
        One line per ``width`` bytes: offset, hex bytes, printable ASCII.
    """
    for off in range(0, len(data), width):
        chunk = data[off : off + width]
        hexes = " ".join(f"{b:02x}" for b in chunk)
        text = "".join(chr(b) if 32 <= b < 127 else "." for b in chunk)
        yield f"  {off:04x}: {hexes:<{width * 3}} {text}"


def tfmessage_fields(data: bytes) -> list[tuple[int, int, str, Any]]:
    """Walk a serialized TFMessage the way a plain CDR parser would.

    Layout: 4-byte encapsulation header (``00 01`` = CDR little endian, then 2 option bytes),
    then XCDR1 with alignment counted from the end of the header: every primitive is aligned
    to its own size (so float64 to 8), strings are a uint32 length that counts the NUL, the
    bytes and the NUL, sequences a uint32 count and the elements.

    Args:
        data: Serialized message with its encapsulation header.

    Returns:
        ``(offset, size, name, value)`` for every field, offsets from the start of ``data``;
        bytes not covered are alignment padding.

    Raises:
        ValueError: If the header is not CDR little endian or the data is truncated.
    """
    import struct

    if data[:2] != b"\x00\x01":
        msg = f"not CDR little endian: {data[:4].hex()}"
        raise ValueError(msg)
    fields: list[tuple[int, int, str, Any]] = [(0, 4, "encapsulation header", data[:4].hex(" "))]
    pos = 4

    def take(fmt: str, name: str) -> int:
        """Read one primitive, record it and return it (as int: only counts are used)."""
        nonlocal pos
        size = struct.calcsize(fmt)
        pos += -(pos - 4) % size
        if pos + size > len(data):
            msg = f"truncated at {name}"
            raise ValueError(msg)
        (value,) = struct.unpack_from("<" + fmt, data, pos)
        fields.append((pos, size, name, value))
        pos += size
        return int(value)

    def take_string(name: str) -> None:
        """Read one string (length, bytes, NUL) and record it."""
        nonlocal pos
        length = take("I", name + " length")
        text = data[pos : pos + length].rstrip(b"\x00").decode()
        fields.append((pos, length, name, text))
        pos += length

    for i in range(take("I", "transforms count")):
        p = f"transforms[{i}]."
        take("i", p + "header.stamp.sec")
        take("I", p + "header.stamp.nanosec")
        take_string(p + "header.frame_id")
        take_string(p + "child_frame_id")
        for axis in "xyz":
            take("d", p + "transform.translation." + axis)
        for axis in "xyzw":
            take("d", p + "transform.rotation." + axis)
    if pos != len(data):
        msg = f"{len(data) - pos} bytes left over"
        raise ValueError(msg)
    return fields


def without_padding(data: bytes) -> bytes:
    """Return ``data`` with the alignment padding of a TFMessage set to zero.

    ``serialize_message`` leaves padding bytes uninitialised (they differ between processes),
    so serialized messages can only be compared byte for byte with the padding masked.

    Args:
        data: Serialized TFMessage.

    Returns:
        A copy with every byte outside a field zeroed.
    """
    out = bytearray(len(data))
    for off, size, _name, _value in tfmessage_fields(data):
        out[off : off + size] = data[off : off + size]
    return bytes(out)


class Report:
    """Collects check results and prints them as they come."""

    def __init__(self) -> None:
        """Start with no results."""
        self.results: dict[str, Any] = {}
        self.failed: list[str] = []

    def check(self, name: str, ok: bool, detail: str = "") -> None:
        """Record and print one check.

        Args:
            name: Short name of the check.
            ok: Whether it passed.
            detail: Extra text printed after the verdict.
        """
        self.results[name] = ok
        if not ok:
            self.failed.append(name)
        print(f"{'PASS' if ok else 'FAIL'} {name}{': ' + detail if detail else ''}", flush=True)


def expected_sample() -> list[dict[str, Any]]:
    """Return :func:`describe` of a message holding the sample transform."""
    return [dict(SAMPLE)]


def check_serialization(report: Report) -> bytes:
    """Check serialize/deserialize of a TFMessage in this process.

    Args:
        report: Where to record the result.

    Returns:
        The serialized sample message.
    """
    from rclpy.serialization import deserialize_message, serialize_message
    from tf2_msgs.msg import TFMessage

    msg = TFMessage(transforms=[sample_transform()])
    data: bytes = serialize_message(msg)
    back = deserialize_message(data, TFMessage)
    report.check(
        "serialize_message/deserialize_message round trip",
        isinstance(data, bytes) and back == msg and describe(back) == expected_sample(),
        f"{len(data)} bytes",
    )
    empty = serialize_message(TFMessage())
    report.check(
        "empty TFMessage serializes to header + zero length",
        empty == b"\x00\x01\x00\x00\x00\x00\x00\x00",
        empty.hex(),
    )
    return data


def check_tf(report: Report, env: dict[str, str], verbose: bool) -> dict[str, Any]:
    """Run the /tf publisher and subscriber processes and check what arrived.

    Args:
        report: Where to record results.
        env: Environment for the children.
        verbose: Print the children's events.

    Returns:
        The subscriber's ``ready`` and ``result`` events and the publisher's ``ready`` event.
    """
    sub = Child(["tf_sub", "3"], env).start()
    pub: Child | None = None
    try:
        sub_ready = sub.wait_event("ready")
        pub = Child(["tf_pub", str(CHILD_TIMEOUT_S)], env).start()
        pub_ready = pub.wait_event("ready")
        res = sub.wait_event("result")
    finally:
        sub.stop()
        if pub is not None:
            pub.stop()
    if verbose:
        print(json.dumps({"sub_ready": sub_ready, "pub_ready": pub_ready, "result": res}))
    report.check(
        "/tf typed and raw subscriptions receive",
        bool(res.get("ok")),
        f"typed {res.get('typed')}, raw {res.get('raw')}, "
        f"{res.get('wait_s', 0):.2f} s after subscribing",
    )
    if not res.get("ok"):
        return {"sub_ready": sub_ready, "pub_ready": pub_ready, "result": res}
    report.check("typed message content", res["typed_msg"] == expected_sample())
    report.check("raw=True delivers bytes", res["raw_type"] == "bytes", res["raw_type"])
    raw = bytes.fromhex(res["raw_hex"] or "")
    report.check(
        "raw bytes start with CDR little-endian encapsulation header 00 01 00 00",
        raw[:4] == b"\x00\x01\x00\x00",
        raw[:4].hex(" "),
    )
    report.check(
        "raw bytes deserialize to the typed message", res["deserialized_raw"] == res["typed_msg"]
    )
    again = bytes.fromhex(res["reserialized_hex"])
    report.check(
        "serialize_message(typed) == raw bytes, padding masked",
        without_padding(again) == without_padding(raw),
        "exactly equal" if again == raw else "padding bytes differ",
    )
    return {"sub_ready": sub_ready, "pub_ready": pub_ready, "result": res}


def check_static(report: Report, env: dict[str, str], verbose: bool) -> dict[str, Any]:
    """Check that a late /tf_static subscriber gets the transient-local message.

    Args:
        report: Where to record results.
        env: Environment for the children.
        verbose: Print the children's events.

    Returns:
        The late subscriber's ``result`` event.
    """
    pub = Child(["static_pub", str(CHILD_TIMEOUT_S)], env).start()
    sub: Child | None = None
    try:
        pub.wait_event("published")
        time.sleep(1.0)  # the subscriber joins after the only publish
        sub = Child(["static_sub"], env).start()
        res = sub.wait_event("result")
    finally:
        if sub is not None:
            sub.stop()
        pub.stop()
    if verbose:
        print(json.dumps(res))
    report.check(
        "/tf_static transient-local late joiner gets the message",
        bool(res.get("ok")) and res.get("typed_msg") == expected_sample(),
        f"after {res.get('wait_s', 0):.2f} s",
    )
    report.check(
        "/tf_static volatile late joiner gets nothing (control)",
        res.get("volatile") == 0,
        f"{res.get('volatile')} messages",
    )
    return res


def time_bare_python(env: dict[str, str], runs: int = 3) -> float:
    """Return the best wall time of ``python -c pass`` from this venv, bootstrapper included.

    Args:
        env: Environment (without the bootstrap guard, so the re-exec happens).
        runs: Repetitions.

    Returns:
        Seconds.
    """
    best = float("inf")
    for _ in range(runs):
        t0 = time.monotonic()
        subprocess.run([sys.executable, "-c", "pass"], env=env, check=True)
        best = min(best, time.monotonic() - t0)
    return best


def child_env(domain: int) -> dict[str, str]:
    """Return the environment for child processes.

    Args:
        domain: ROS domain id.

    Returns:
        ``os.environ`` with the ROS settings and without the bootstrapper's guard, so each
        child starts as a process launched from a shell would.
    """
    env = dict(os.environ)
    env.pop("_ROS_WHEELS_BOOTSTRAP_COMPLETE", None)
    env["ROS_DOMAIN_ID"] = str(domain)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env.setdefault("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
    env["PYTHONUNBUFFERED"] = "1"
    return env


def run_checks(domain: int, *, verbose: bool, as_json: bool) -> int:
    """Run every check and print the findings.

    Args:
        domain: ROS domain id for the children.
        verbose: Print the children's raw events.
        as_json: Also print a JSON summary as the last line.

    Returns:
        Process exit code.
    """
    env = child_env(domain)
    report = Report()
    print(f"ROS_DOMAIN_ID={domain} ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST python={sys.executable}")
    summary: dict[str, Any] = {"domain": domain}
    try:
        local = check_serialization(report)
        tf = check_tf(report, env, verbose)
        summary["tf"] = tf
        raw_hex = tf["result"].get("raw_hex")
        if raw_hex:
            raw = bytes.fromhex(raw_hex)
            print(f"raw CDR of a TFMessage with one transform ({len(raw)} bytes):")
            for line in hexdump(raw):
                print(line)
            fields = tfmessage_fields(raw)
            for off, size, name, value in fields:
                print(f"  @{off:3d} +{size:<2d} {name} = {value!r}")
            report.check(
                "raw bytes equal the locally serialized sample, padding masked",
                without_padding(raw) == without_padding(local),
            )
            print(
                "note: padding bytes of raw vs local serialization "
                + ("are equal" if raw == local else "differ (uninitialised padding)")
            )
        summary["static"] = check_static(report, env, verbose)
        bare = time_bare_python(env)
        ready = tf["sub_ready"]
        summary["timing"] = {
            "bare_python_s": bare,
            "spawn_to_ready_s": ready["at_s"],
            "import_rclpy_s": ready["import_s"],
            "import_msgs_s": ready["import_msgs_s"],
            "init_and_node_s": ready["init_and_node_s"],
        }
        print(
            f"timing: python -c pass {bare * 1000:.0f} ms (with bootstrapper re-exec); "
            f"import rclpy {ready['import_s'] * 1000:.0f} ms; "
            f"import tf2_msgs.msg {ready['import_msgs_s'] * 1000:.0f} ms; "
            f"rclpy.init + create_node {ready['init_and_node_s'] * 1000:.0f} ms; "
            f"spawn to node ready {ready['at_s'] * 1000:.0f} ms"
        )
    except RuntimeError as exc:
        report.check("child processes", False, str(exc))
    summary["failed"] = report.failed
    n_pass = len(report.results) - len(report.failed)
    print(f"{n_pass} passed, {len(report.failed)} failed")
    if as_json:
        print(json.dumps(summary))
    return 1 if report.failed else 0


def main() -> int:
    """Parse the command line and run the checks or one child role.

    Returns:
        Process exit code.
    """
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--domain", type=int, default=None, help="ROS_DOMAIN_ID (default 60..99)")
    parser.add_argument("--json", action="store_true", help="print a JSON summary at the end")
    parser.add_argument("-v", "--verbose", action="store_true", help="print the children's events")
    parser.add_argument("--role", nargs="+", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.role:
        name, *rest = args.role
        if name == "tf_pub":
            role_tf_pub(float(rest[0]))
        elif name == "tf_sub":
            role_tf_sub(int(rest[0]))
        elif name == "static_pub":
            role_static_pub(float(rest[0]))
        elif name == "static_sub":
            role_static_sub()
        else:
            parser.error(f"unknown role {name}")
        return 0
    domain = args.domain if args.domain is not None else random.randint(60, 99)
    return run_checks(domain, verbose=args.verbose, as_json=args.json)


if __name__ == "__main__":
    sys.exit(main())
