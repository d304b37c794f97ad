"""A simulated robot publishing an Autoware-like transform tree on ``/tf`` and ``/tf_static``.

Run it with the venv's python (``ROS_DOMAIN_ID`` and ``ROS_AUTOMATIC_DISCOVERY_RANGE`` come from
the environment)::

    python -m shmtf.tools.simrobot                      # the robot, until Ctrl-C
    python -m shmtf.tools.simrobot --duration 10 --json # ... for 10 s, JSON events on stdout
    python -m shmtf.tools.simrobot --rate 1000 --per-msg 5 --duration 8   # a benchmark load

The tree (every transform maps points from the child frame into the parent frame):

* ``map -> odom -> base_link`` on ``/tf`` at 50 Hz, one message of two transforms: the robot
  drives a circle of radius :data:`CIRCLE_RADIUS_M` around ``odom``'s origin in
  :data:`LAP_S` seconds, counter-clockwise, heading along the circle; ``map -> odom`` drifts
  slowly, as a localiser's correction does;
* four wheels (``wheel_{front,rear}_{left,right}_link`` under ``base_link``) spinning about
  their y axis, and a pan-tilt gimbal (``gimbal_pan_link -> gimbal_tilt_link``) swinging, on
  ``/tf`` at 100 Hz, one message of six transforms;
* :data:`STATIC_TRANSFORMS` (27 sensor frames: sensor kit, four lidars, six cameras with their
  optical frames, four radars, IMU, GNSS) in one message on ``/tf_static``, reliable,
  transient local, depth 1, as ``tf2_ros.StaticTransformBroadcaster`` sends them.

Every stamp is the node's ROS time (``use_sim_time`` is honoured) when the message is built, and
every pose is a pure function of its stamp (:func:`dynamic_pose`), so a test or a benchmark can
compute what any lookup must return. Motions are periodic with integer-nanosecond periods and
their phases are computed in integers, so values do not lose precision with epoch stamps.

Benchmark mode (``--rate R``): instead of the two robot streams, publish R messages per second
of ``--per-msg N`` transforms each. The transforms are taken round-robin from the pool of the
robot's eight dynamic frames followed by ``<prefix>joint_<j>`` frames under ``base_link``, the
pool being ``max(8, N)`` long (``--no-robot``: extra joints only, and no ``/tf_static``). Each
message gets a fresh stamp, so no two transforms of one frame share one. Messages are
serialized by this module (:class:`TFMessageTemplate`) and published as CDR bytes, so the
publisher's own cost stays small and the same whatever consumes the topic.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import signal
import struct
import sys
import threading
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from collections.abc import Sequence

    import numpy.typing as npt

__all__ = [
    "CIRCLE_RADIUS_M",
    "DYNAMIC_FRAMES",
    "LAP_S",
    "STATIC_TRANSFORMS",
    "Motion",
    "MotionSet",
    "Stream",
    "TFMessageTemplate",
    "benchmark_pool",
    "dynamic_pose",
    "expected_transform",
    "main",
    "robot_streams",
    "static_qos",
    "tf_qos",
]

S = 1_000_000_000
CIRCLE_RADIUS_M = 20.0
LAP_S = 60
WHEEL_RADIUS_M = 2 * math.pi * CIRCLE_RADIUS_M / LAP_S / (2 * math.pi)
"""Chosen so that a wheel turns exactly once a second at the robot's speed (about 0.333 m)."""

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]


# --------------------------------------------------------------------------- geometry


@dataclass(frozen=True)
class Motion:
    """How one dynamic frame moves: its pose relative to its parent as a function of time.

    With ``t`` the stamp in integer nanoseconds and ``frac(P) = (t mod P) / P``:

    * translation = ``offset + radius * (cos a, sin a, 0)`` with
      ``a = phase + 2 pi frac(orbit_period_ns)`` (no orbit when the period is 0);
    * rotation = a rotation of angle ``angle0 + spin * 2 pi frac(spin_period_ns)
      + swing * sin(2 pi frac(swing_period_ns))`` about the unit vector ``axis``;
      quaternion (x, y, z, w) with w >= 0 at angle 0.
    """

    parent: str
    child: str
    offset: Vec3 = (0.0, 0.0, 0.0)
    radius: float = 0.0
    orbit_period_ns: int = 0
    phase: float = 0.0
    axis: Vec3 = (0.0, 0.0, 1.0)
    angle0: float = 0.0
    spin: float = 0.0
    spin_period_ns: int = 0
    swing: float = 0.0
    swing_period_ns: int = 0


_ROBOT_50HZ = (
    Motion("map", "odom", offset=(100.0, 50.0, 0.0), radius=0.5, orbit_period_ns=600 * S,
           angle0=0.1, swing=0.01, swing_period_ns=300 * S),
    Motion("odom", "base_link", radius=CIRCLE_RADIUS_M, orbit_period_ns=LAP_S * S,
           angle0=math.pi / 2, spin=1.0, spin_period_ns=LAP_S * S),
)
_ROBOT_100HZ = (
    *(Motion("base_link", f"wheel_{fr}_{lr}_link",
             offset=(x, y, WHEEL_RADIUS_M), axis=(0.0, 1.0, 0.0), spin=1.0, spin_period_ns=S)
      for fr, x in (("front", 1.4), ("rear", -1.4)) for lr, y in (("left", 0.8), ("right", -0.8))),
    Motion("base_link", "gimbal_pan_link", offset=(0.5, 0.0, 2.2),
           swing=0.6, swing_period_ns=4 * S),
    Motion("gimbal_pan_link", "gimbal_tilt_link", offset=(0.0, 0.0, 0.1), axis=(0.0, 1.0, 0.0),
           angle0=0.1, swing=0.3, swing_period_ns=3 * S),
)
DYNAMIC_FRAMES: tuple[Motion, ...] = (*_ROBOT_50HZ, *_ROBOT_100HZ)
"""The robot's dynamic frames: two at 50 Hz, then six at 100 Hz."""


def _rpy_quat(roll: float, pitch: float, yaw: float) -> Quat:
    """Quaternion (x, y, z, w) of fixed-axis roll, pitch, yaw (tf2's setRPY)."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return (sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy, cr * cp * cy + sr * sp * sy)


def _static_tree() -> tuple[tuple[str, str, Vec3, Quat], ...]:
    out: list[tuple[str, str, Vec3, Quat]] = []

    def add(parent: str, child: str, xyz: Vec3, rpy: Vec3 = (0.0, 0.0, 0.0)) -> None:
        out.append((parent, child, xyz, _rpy_quat(*rpy)))

    add("base_link", "sensor_kit_base_link", (0.9, 0.0, 2.0), (0.0, 0.0, 0.0))
    for name, parent, xyz, rpy in (
        ("top", "sensor_kit_base_link", (0.0, 0.0, 0.15), (0.0, 0.0, 1.575)),
        ("left", "sensor_kit_base_link", (0.0, 0.56, 0.0), (-0.02, 0.71, 1.575)),
        ("right", "sensor_kit_base_link", (0.0, -0.56, 0.0), (-0.01, 0.71, -1.580)),
        ("rear", "base_link", (-0.36, 0.0, 1.8), (0.0, 0.0, 3.14159)),
    ):
        add(parent, f"velodyne_{name}_base_link", xyz, rpy)
        add(f"velodyne_{name}_base_link", f"velodyne_{name}", (0.0, 0.0, 0.0377))
    for i in range(6):
        yaw = i * math.pi / 3
        add("sensor_kit_base_link", f"camera{i}/camera_link",
            (0.1 * math.cos(yaw), 0.1 * math.sin(yaw), -0.05), (0.0, 0.0, yaw))
        add(f"camera{i}/camera_link", f"camera{i}/camera_optical_link", (0.0, 0.0, 0.0),
            (-math.pi / 2, 0.0, -math.pi / 2))
    for name, xyz, yaw in (("front_center", (3.8, 0.0, 0.6), 0.0),
                           ("front_left", (3.5, 0.9, 0.6), 0.8),
                           ("front_right", (3.5, -0.9, 0.6), -0.8),
                           ("rear_center", (-1.0, 0.0, 0.6), math.pi)):
        add("base_link", f"radar_{name}_link", xyz, (0.0, 0.0, yaw))
    add("sensor_kit_base_link", "tamagawa/imu_link", (0.0, 0.0, 0.0), (math.pi, 0.0, -math.pi / 2))
    add("sensor_kit_base_link", "gnss_link", (-0.1, 0.0, -0.2))
    return tuple(out)


STATIC_TRANSFORMS: tuple[tuple[str, str, Vec3, Quat], ...] = _static_tree()
"""``(parent, child, translation, rotation)`` of every static frame, rotation (x, y, z, w)."""


class MotionSet:
    """Vectorised :class:`Motion` evaluation for many frames at one stamp."""

    def __init__(self, motions: Sequence[Motion]) -> None:
        self.motions = tuple(motions)
        m = self.motions
        # A period of 0 (no such motion) is stored as 1 ns: t mod 1 is 0, and so is the turn.
        self._periods = np.array(
            [[max(x.orbit_period_ns, 1) for x in m], [max(x.spin_period_ns, 1) for x in m],
             [max(x.swing_period_ns, 1) for x in m]], dtype=np.int64).reshape(3, -1)
        self._rad_per_ns = 2 * np.pi / self._periods
        self._offset = np.array([x.offset for x in m], dtype=np.float64).reshape(-1, 3).T.copy()
        self._radius = np.array([x.radius for x in m], dtype=np.float64)
        self._phase = np.array([x.phase for x in m], dtype=np.float64)
        axes = np.array([x.axis for x in m], dtype=np.float64).reshape(-1, 3)
        self._axis = (axes / np.linalg.norm(axes, axis=1, keepdims=True)).T.copy()
        # Half angles: the quaternion needs sin and cos of angle / 2.
        self._half0 = np.array([x.angle0 / 2 for x in m], dtype=np.float64)
        self._half_spin = np.array([x.spin / 2 for x in m], dtype=np.float64)
        self._half_swing = np.array([x.swing / 2 for x in m], dtype=np.float64)

    def evaluate(
        self, t_ns: int, out: npt.NDArray[np.float64] | None = None
    ) -> npt.NDArray[np.float64]:
        """Poses at stamp ``t_ns``: a (7, n) array, rows ``tx ty tz qx qy qz qw``.

        The remainders ``t mod period`` are taken in integers, so an epoch stamp loses nothing.
        (Row-major rows of n are several times cheaper to fill than an (n, 7) array.)
        """
        if out is None:
            out = np.empty((7, len(self.motions)), dtype=np.float64)
        turn = (np.int64(t_ns) % self._periods) * self._rad_per_ns
        orbit = turn[0] + self._phase
        half = self._half0 + self._half_spin * turn[1] + self._half_swing * np.sin(turn[2])
        np.add(self._offset[0], self._radius * np.cos(orbit), out=out[0])
        np.add(self._offset[1], self._radius * np.sin(orbit), out=out[1])
        out[2] = self._offset[2]
        np.multiply(self._axis, np.sin(half), out=out[3:6])
        np.cos(half, out=out[6])
        return out


_ROBOT = MotionSet(DYNAMIC_FRAMES)
_BY_CHILD = {m.child: i for i, m in enumerate(DYNAMIC_FRAMES)}


def dynamic_pose(child: str, t_ns: int) -> tuple[str, Vec3, Quat]:
    """The robot's dynamic transform of ``child`` at stamp ``t_ns``.

    Returns:
        ``(parent, translation, rotation)``: the transform that maps points in ``child`` into
        ``parent``, translation in metres, rotation (x, y, z, w).

    Raises:
        KeyError: ``child`` is not one of :data:`DYNAMIC_FRAMES`.
    """
    i = _BY_CHILD[child]
    p = [float(v) for v in _ROBOT.evaluate(t_ns)[:, i]]
    return DYNAMIC_FRAMES[i].parent, (p[0], p[1], p[2]), (p[3], p[4], p[5], p[6])


def _qmul(a: Quat, b: Quat) -> Quat:
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return (aw * bx + ax * bw + ay * bz - az * by, aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw, aw * bw - ax * bx - ay * by - az * bz)


def _qrot(q: Quat, v: Vec3) -> Vec3:
    x, y, z, _ = _qmul(_qmul(q, (v[0], v[1], v[2], 0.0)), (-q[0], -q[1], -q[2], q[3]))
    return (x, y, z)


def _compose(a: tuple[Vec3, Quat], b: tuple[Vec3, Quat]) -> tuple[Vec3, Quat]:
    """``a * b``: b's points into a's parent."""
    r = _qrot(a[1], b[0])
    return (a[0][0] + r[0], a[0][1] + r[1], a[0][2] + r[2]), _qmul(a[1], b[1])


def _inverse(a: tuple[Vec3, Quat]) -> tuple[Vec3, Quat]:
    qi = (-a[1][0], -a[1][1], -a[1][2], a[1][3])
    r = _qrot(qi, a[0])
    return (-r[0], -r[1], -r[2]), qi


_STATIC_BY_CHILD = {c: (p, t, q) for p, c, t, q in STATIC_TRANSFORMS}


def _in_map(frame: str, t_ns: int) -> tuple[Vec3, Quat]:
    pose: tuple[Vec3, Quat] = ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0))
    while frame != "map":
        if frame in _BY_CHILD:
            frame, t, q = dynamic_pose(frame, t_ns)
        else:
            frame, t, q = _STATIC_BY_CHILD[frame]
        pose = _compose((t, q), pose)
    return pose


def expected_transform(target: str, source: str, t_ns: int) -> tuple[Vec3, Quat]:
    """What ``lookup(target, source, t_ns)`` must return for the robot's frames.

    Every dynamic frame on the way is taken at exactly ``t_ns`` (the model's value, not an
    interpolation between published samples).

    Returns:
        ``(translation, rotation)`` of the transform that maps points in ``source`` into
        ``target``, rotation (x, y, z, w).

    Raises:
        KeyError: a frame that is not the robot's.
    """
    return _compose(_inverse(_in_map(target, t_ns)), _in_map(source, t_ns))


def benchmark_pool(per_msg: int, *, robot: bool = True, prefix: str = "") -> tuple[Motion, ...]:
    """The frames a benchmark stream cycles through: at least ``per_msg`` of them.

    The robot's eight dynamic frames come first (unless ``robot`` is false), then as many
    ``<prefix>joint_<j>`` frames under ``base_link`` as are needed, each spinning about z with
    a period of ``1 + j % 7`` seconds.
    """
    pool = list(DYNAMIC_FRAMES) if robot else []
    j = 0
    while len(pool) < per_msg:
        pool.append(Motion("base_link", f"{prefix}joint_{j}", offset=(0.01 * j, 0.0, 1.0),
                           spin=1.0, spin_period_ns=(1 + j % 7) * S))
        j += 1
    return tuple(pool)


# --------------------------------------------------------------------------- serialization


class TFMessageTemplate:
    """A serialized ``tf2_msgs/msg/TFMessage`` (little-endian CDR) with patchable stamps and poses.

    The frame names are fixed at construction; :meth:`render` writes one stamp into every
    transform and the (n, 7) poses into place, then returns the bytes to publish. The layout is
    XCDR1 as Fast DDS writes it for ROS 2: a 4-byte encapsulation header, then the body, whose
    alignment counts from the end of that header.
    """

    def __init__(self, edges: Sequence[tuple[str, str]]) -> None:
        body = bytearray()

        def align(n: int) -> None:
            body.extend(b"\0" * (-len(body) % n))

        def string(s: str) -> None:
            raw = s.encode() + b"\0"
            align(4)
            body.extend(struct.pack("<I", len(raw)))
            body.extend(raw)

        stamp_at: list[int] = []
        pose_at: list[int] = []
        body.extend(struct.pack("<I", len(edges)))
        for parent, child in edges:
            align(4)
            stamp_at.append(len(body))
            body.extend(b"\0" * 8)
            string(parent)
            string(child)
            align(8)
            pose_at.append(len(body))
            body.extend(b"\0" * 56)
        self.n = len(edges)
        self._buf = bytearray(b"\x00\x01\x00\x00") + body
        # The body starts at offset 4, so its 4- and 8-aligned offsets are aligned in views that
        # start at 4 too.
        words = np.frombuffer(self._buf, dtype="<u4", count=len(body) // 4, offset=4)
        doubles = np.frombuffer(self._buf, dtype="<f8", count=len(body) // 8, offset=4)
        idx = np.array(stamp_at, dtype=np.intp) // 4
        self._sec, self._nsec, self._words = idx, idx + 1, words
        base = np.array(pose_at, dtype=np.intp) // 8
        self._pose_idx = np.arange(7)[:, None] + base  # (7, n), as MotionSet.evaluate's rows
        self._doubles = doubles

    def render(self, stamp_ns: int, poses: npt.NDArray[np.float64]) -> bytes:
        """The message with every transform stamped ``stamp_ns`` and posed ``poses``.

        ``poses`` is (7, n): rows ``tx ty tz qx qy qz qw``, column i for transform i.
        """
        self._words[self._sec] = stamp_ns // S
        self._words[self._nsec] = stamp_ns % S
        self._doubles[self._pose_idx] = poses
        return bytes(self._buf)


# --------------------------------------------------------------------------- streams


@dataclass
class Stream:
    """One periodic ``/tf`` publication: every ``period_ns`` a message of ``per_msg`` transforms.

    Message ``k`` carries pool entries ``(k * per_msg + i) mod len(pool)``, ``i < per_msg``.
    """

    pool: tuple[Motion, ...]
    per_msg: int
    period_ns: int

    def __post_init__(self) -> None:
        self._motions = MotionSet(self.pool)
        n = len(self.pool)
        # The selections repeat after n / gcd(n, per_msg) messages: one template each.
        cycle = n // math.gcd(n, self.per_msg)
        self._sel = [np.arange(k * self.per_msg, (k + 1) * self.per_msg) % n for k in range(cycle)]
        self._templates = [
            TFMessageTemplate([(self.pool[i].parent, self.pool[i].child) for i in sel])
            for sel in self._sel
        ]
        self._poses = np.empty((7, n), dtype=np.float64)
        self.sent = 0

    def message(self, stamp_ns: int) -> bytes:
        """The next message of the stream, stamped ``stamp_ns``."""
        k = self.sent % len(self._sel)
        self._motions.evaluate(stamp_ns, self._poses)
        self.sent += 1
        return self._templates[k].render(stamp_ns, self._poses[:, self._sel[k]])


def robot_streams() -> list[Stream]:
    """The robot's two ``/tf`` streams: its 50 Hz and its 100 Hz frames."""
    return [Stream(_ROBOT_50HZ, len(_ROBOT_50HZ), S // 50),
            Stream(_ROBOT_100HZ, len(_ROBOT_100HZ), S // 100)]


def static_message(stamp_ns: int) -> bytes:
    """The ``/tf_static`` message: every one of :data:`STATIC_TRANSFORMS`, stamped ``stamp_ns``."""
    template = TFMessageTemplate([(p, c) for p, c, _, _ in STATIC_TRANSFORMS])
    poses = np.array([(*t, *q) for _, _, t, q in STATIC_TRANSFORMS], dtype=np.float64).T
    return template.render(stamp_ns, poses)


# --------------------------------------------------------------------------- ROS


def tf_qos() -> Any:
    """``/tf`` QoS as tf2_ros's TransformBroadcaster: reliable, volatile, keep last 100."""
    from rclpy.qos import QoSProfile

    return QoSProfile(depth=100)  # type: ignore[no-untyped-call]


def static_qos() -> Any:
    """``/tf_static`` QoS as tf2_ros's StaticTransformBroadcaster.

    Reliable, transient local, keep last 1: a late subscriber still gets the one message.
    """
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(  # type: ignore[no-untyped-call]
        depth=1, reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL)


def _emit(enabled: bool, event: str, **data: object) -> None:
    if enabled:
        sys.stdout.write(json.dumps({"event": event, **data}) + "\n")
        sys.stdout.flush()


def run(args: argparse.Namespace) -> int:
    """Publish until ``--duration`` is over or a SIGINT/SIGTERM arrives; return an exit code."""
    import rclpy
    from rclpy.signals import SignalHandlerOptions
    from rclpy.utilities import try_shutdown
    from tf2_msgs.msg import TFMessage

    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node(args.name)
    try:
        clock = node.get_clock()
        robot = not args.no_robot
        if args.rate:
            streams = [Stream(benchmark_pool(args.per_msg, robot=robot, prefix=args.prefix),
                              args.per_msg, round(S / args.rate))]
        else:
            streams = robot_streams()
        pub = node.create_publisher(TFMessage, "/tf", tf_qos())
        static_pub = None
        if robot and not args.no_static:
            static_pub = node.create_publisher(TFMessage, "/tf_static", static_qos())
            static_pub.publish(static_message(clock.now().nanoseconds))
        n_static = len(STATIC_TRANSFORMS) if static_pub else 0
        while args.wait_subs and pub.get_subscription_count() < args.wait_subs:
            if stop.wait(0.01):  # nothing is published before that many subscribers match
                break
        _emit(args.json, "ready", pid=os.getpid(), node=node.get_name(),
              domain=os.environ.get("ROS_DOMAIN_ID"), static=n_static,
              streams=[{"per_msg": s.per_msg, "rate_hz": S / s.period_ns, "pool": len(s.pool)}
                       for s in streams])
        if not args.json:
            rates = ", ".join(f"{S / s.period_ns:g} msg/s x {s.per_msg}" for s in streams)
            print(f"simrobot: publishing {rates} on /tf, {n_static} static frames on /tf_static",
                  file=sys.stderr, flush=True)
        t0 = time.monotonic_ns()
        end = t0 + int(args.duration * S) if args.duration > 0 else None
        due = [t0] * len(streams)
        late_limit = S // 10  # behind by more than this: drop the backlog rather than burst
        tick_ns = int(args.tick * S) if args.json and args.tick > 0 else 0
        next_tick = t0 + tick_ns
        while not stop.is_set():
            now = time.monotonic_ns()
            if end is not None and now >= end:
                break
            if tick_ns and now >= next_tick:
                next_tick += tick_ns
                _emit(True, "tick", messages=sum(s.sent for s in streams),
                      transforms=sum(s.sent * s.per_msg for s in streams))
            i = min(range(len(streams)), key=due.__getitem__)
            if due[i] > now:
                wait_s = (due[i] - now) / S
                if wait_s > 0.002:
                    stop.wait(wait_s)  # wakes at once on a signal
                else:
                    time.sleep(wait_s)  # finer-grained than Event.wait
                continue
            pub.publish(streams[i].message(clock.now().nanoseconds))
            due[i] = max(due[i] + streams[i].period_ns, now - late_limit)
        elapsed = (time.monotonic_ns() - t0) / S
        with contextlib.suppress(Exception):  # "done" means delivered: reliable, all acked
            from rclpy.duration import Duration

            pub.wait_for_all_acked(Duration(seconds=2.0))
        sent = [s.sent for s in streams]
        _emit(args.json, "done", elapsed_s=elapsed, messages=sum(sent),
              transforms=sum(n * s.per_msg for n, s in zip(sent, streams, strict=True)),
              msg_per_s=sum(sent) / elapsed if elapsed else 0.0)
        if not args.json:
            print(f"simrobot: {sum(sent)} messages in {elapsed:.1f} s", file=sys.stderr, flush=True)
        return 0
    finally:
        node.destroy_node()  # type: ignore[no-untyped-call]
        try_shutdown()


def main(argv: Sequence[str] | None = None) -> int:
    """Parse the command line and publish."""
    parser = argparse.ArgumentParser(
        prog="shmtf-simrobot", description="Publish a simulated Autoware-like tf tree.",
        epilog="ROS_DOMAIN_ID and ROS_AUTOMATIC_DISCOVERY_RANGE are taken from the environment.")
    parser.add_argument("--rate", type=float, default=0.0, metavar="MSG_PER_S",
                        help="benchmark mode: this many /tf messages a second (default: the robot)")
    parser.add_argument("--per-msg", type=int, default=5, metavar="N",
                        help="benchmark mode: transforms per message (default 5)")
    parser.add_argument("--duration", type=float, default=0.0, metavar="S",
                        help="stop after S seconds (default: run until SIGINT/SIGTERM)")
    parser.add_argument("--no-static", action="store_true", help="do not publish /tf_static")
    parser.add_argument("--wait-subs", type=int, default=0, metavar="N",
                        help="publish /tf only once N subscriptions have matched")
    parser.add_argument("--no-robot", action="store_true",
                        help="benchmark mode: only <prefix>joint_<j> frames, no /tf_static")
    parser.add_argument("--prefix", default="", help="prefix of the benchmark joint frames")
    parser.add_argument("--name", default="shmtf_simrobot", help="node name")
    parser.add_argument("--json", action="store_true",
                        help="JSON events on stdout (ready, done, and tick with --tick)")
    parser.add_argument("--tick", type=float, default=0.0, metavar="S",
                        help="with --json: report the counts sent so far every S seconds")
    args = parser.parse_args(argv)
    if args.rate < 0 or args.per_msg < 1:
        parser.error("--rate must be >= 0 and --per-msg >= 1")
    if args.no_robot and not args.rate:
        parser.error("--no-robot needs --rate")
    return run(args)


if __name__ == "__main__":
    sys.exit(main())
