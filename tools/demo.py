"""shmtf-demo: a real writer, a simulated robot and a reader process, for about ten seconds.

What it runs, each in a process (and process group) of its own::

    shmtf-writer   the real writer node: /tf and /tf_static -> the shared-memory segment
    simrobot       an Autoware-like robot on /tf (50 and 100 Hz) and /tf_static (27 frames)
    reader         a plain Python process (no rclpy): Buffer.lookup from the segment

The reader prints, a few times a second, ``map <- base_link`` (checked against the robot's
geometry, which is a function of time), a camera's optical frame in ``map`` and a
``lookup_many`` over the last 100 ms. Then the demo prints a summary of the segment, stops
everything, checks that no process is left and unlinks the segment. Its segment name and
``ROS_DOMAIN_ID`` are its own (random) unless given. Usage::

    shmtf-demo [--duration S] [--domain N] [--segment NAME] [--hz HZ]

``--duration`` is how long the reader prints lookups; starting the processes takes a few more
seconds. Ctrl-C stops it early, cleanly. Exit status 0 when every lookup succeeded and nothing
was left running.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib.util
import math
import signal
import subprocess
import sys
import threading
import time
from typing import TYPE_CHECKING, Any

from shmtf.tools import procs

if TYPE_CHECKING:
    from collections.abc import Sequence

__all__ = ["main"]

S = 1_000_000_000
SENSOR = "camera0/camera_optical_link"
WINDOW_NS = 100_000_000
STARTUP_TIMEOUT_S = 40.0


# --------------------------------------------------------------------------- the reader process


def _yaw_deg(q: Any) -> float:
    x, y, z, w = (float(c) for c in q)
    return math.degrees(math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z)))


def _fmt(v: Any) -> str:
    return "(" + ", ".join(f"{float(c):7.2f}" for c in v) + ")"


def run_reader(segment: str, duration_s: float, hz: float) -> int:
    """The reader process: look transforms up from ``segment`` and print them ``hz`` times a second.

    Returns:
        0 when every lookup succeeded, 1 otherwise.
    """
    import numpy as np
    from shmtf.tools.simrobot import CIRCLE_RADIUS_M, LAP_S, expected_transform

    from shmtf import Buffer, TransformException

    t_start = time.monotonic()
    buf = Buffer(name=segment, timeout=STARTUP_TIMEOUT_S)
    if not buf.can_transform("map", SENSOR, 0, timeout=STARTUP_TIMEOUT_S):
        print(f"reader: no map <- {SENSOR} within {STARTUP_TIMEOUT_S:.0f} s", flush=True)
        return 1
    # lookup_many below reaches 100 ms back: wait until that much history is there.
    first = buf.lookup("map", "base_link").stamp_ns
    if not buf.can_transform("map", "base_link", first + WINDOW_NS, timeout=STARTUP_TIMEOUT_S):
        print("reader: the robot's motion did not arrive", flush=True)
        return 1
    print(f"reader: attached to {segment}; map <- {SENSOR} known after "
          f"{time.monotonic() - t_start:.1f} s; {len(buf.frames())} frames", flush=True)
    model_speed = 2 * math.pi * CIRCLE_RADIUS_M / LAP_S
    lookups = failures = 0
    worst = 0.0
    t0 = time.monotonic()
    next_at = t0
    while time.monotonic() - t0 < duration_s:
        next_at += 1.0 / hz
        try:
            base = buf.lookup("map", "base_link")
            lookups += 1
            want_t, want_q = expected_transform("map", "base_link", base.stamp_ns)
            err = max(float(np.max(np.abs(base.translation - want_t))),
                      # q and -q are one rotation
                      float(min(np.max(np.abs(base.rotation - want_q)),
                                np.max(np.abs(base.rotation + np.asarray(want_q))))))
            worst = max(worst, err)
            age_ms = (time.time_ns() - base.stamp_ns) / 1e6
            cam = buf.lookup("map", SENSOR)
            lookups += 1
            # Integer stamps: float64 cannot hold an epoch stamp to the nanosecond.
            stamps = base.stamp_ns - WINDOW_NS + np.arange(11, dtype=np.int64) * (WINDOW_NS // 10)
            tr, _ = buf.lookup_many("map", "base_link", stamps)
            lookups += 1
            speed = float(np.sum(np.linalg.norm(np.diff(tr, axis=0), axis=1))) / (WINDOW_NS / S)
            print(f"[{time.monotonic() - t0:4.1f} s] map<-base_link {_fmt(base.translation)} "
                  f"yaw {_yaw_deg(base.rotation):7.1f} deg, age {age_ms:4.1f} ms, "
                  f"model error {err:.0e}"
                  f" | map<-{SENSOR} {_fmt(cam.translation)}"
                  f" | lookup_many x11 over 100 ms: {speed:.2f} m/s (model {model_speed:.2f})",
                  flush=True)
        except TransformException as exc:
            failures += 1
            print(f"[{time.monotonic() - t0:4.1f} s] lookup failed: {type(exc).__name__}: {exc}",
                  flush=True)
        time.sleep(max(0.0, next_at - time.monotonic()))
    try:
        ts = buf.lookup_transform("map", "velodyne_top", 0)
        tr_msg = ts.transform.translation
        print("reader: lookup_transform('map', 'velodyne_top', 0) -> TransformStamped "
              f"stamp {ts.header.stamp.sec}.{ts.header.stamp.nanosec:09d}, "
              f"translation ({tr_msg.x:.2f}, {tr_msg.y:.2f}, {tr_msg.z:.2f})", flush=True)
        lookups += 1
    except ImportError as exc:  # geometry_msgs missing: the fast path above needs no ROS
        print(f"reader: lookup_transform skipped ({exc})", flush=True)
    except TransformException as exc:
        failures += 1
        print(f"reader: lookup_transform failed: {exc}", flush=True)
    buf.close()
    print(f"reader: {lookups} lookups, {failures} failed; largest difference from the robot's "
          f"geometry {worst:.1e}", flush=True)
    return 0 if failures == 0 and lookups > 0 else 1


# --------------------------------------------------------------------------- the summary


def print_summary(segment: str, env: dict[str, str]) -> None:
    """Print what the segment holds: ``shmtf-dump`` if installed, else a summary of snapshot()."""
    if importlib.util.find_spec("shmtf.tools.dump.__main__") is not None:
        print(f"$ shmtf-dump --segment {segment}", flush=True)
        done = subprocess.run([sys.executable, "-m", "shmtf.tools.dump", "--segment", segment],
                              env=env, timeout=30, check=False)
        if done.returncode == 0:
            return
        print(f"(shmtf-dump exited with {done.returncode}; a summary instead)", flush=True)
    from shmtf.reader import snapshot

    snap = snapshot(segment)
    head = snap.header
    rejected = {k: int(v) for k, v in head["rejected"].items() if int(v)}
    static = [f for f in snap.frames if f.is_static]
    dynamic = [f for f in snap.frames if f.kind == "dynamic"]
    print(f"segment {snap.name}: writer {snap.status.value} (pid {head['writer_pid']}), "
          f"{snap.mapped_size / 1e6:.1f} MB mapped, {len(snap.frames)} frames "
          f"({len(static)} static, {len(dynamic)} dynamic)", flush=True)
    print(f"  {head['messages']} messages, {head['stored']} transforms stored, "
          f"{head['overwritten']} overwritten, rejected: {rejected or 'none'}", flush=True)
    now_ns = time.time_ns()  # the robot stamps with system time
    for f in dynamic:
        print(f"  {f.name:24s} <- {f.parent or '?':16s} {f.count:5d} samples {f.rate_hz:6.1f} Hz,"
              f" newest {(now_ns - f.newest_ns) / 1e6:5.1f} ms ago", flush=True)


# --------------------------------------------------------------------------- the orchestration


def run_demo(args: argparse.Namespace) -> int:
    """Start the writer, the robot and the reader; summarise; stop everything; return a status."""
    from shmtf.segment import unlink_segment

    domain = args.domain if args.domain is not None else procs.random_domain()
    segment = args.segment or procs.unique_segment("demo")
    env = procs.ros_env(domain, segment)
    lock = threading.Lock()

    def echo(name: str, line: str) -> None:
        with lock:
            print(line if name == "reader" else f"  [{name}] {line}", flush=True)

    print(f"shmtf demo: ROS_DOMAIN_ID={domain} (discovery on localhost), segment {segment}",
          flush=True)
    children = [
        procs.Child("writer", procs.writer_command(segment), env, echo),
        procs.Child("simrobot", [sys.executable, "-m", "shmtf.tools.simrobot", "--json"], env,
                    echo),
        procs.Child("reader", [sys.executable, "-m", "shmtf.tools.demo", "--role", "reader",
                               "--segment", segment, "--duration", str(args.duration),
                               "--hz", str(args.hz)], env, echo),
    ]
    writer, robot, reader = children
    status = 1
    try:
        procs.wait_for_segment(writer.start(), segment, STARTUP_TIMEOUT_S)
        robot.start()
        reader.start()
        print(f"started writer (pid {writer.pid}), simrobot (pid {robot.pid}), "
              f"reader (pid {reader.pid})", flush=True)
        assert reader.proc is not None
        reader.proc.wait(timeout=args.duration + 2 * STARTUP_TIMEOUT_S)
        status = reader.proc.returncode
        if writer.alive():
            print_summary(segment, env)
        else:
            print("the writer is not running any more", flush=True)
            status = 1
    except KeyboardInterrupt:
        print("\ninterrupted: stopping", flush=True)
        status = 130
    except (RuntimeError, subprocess.TimeoutExpired) as exc:
        print(f"demo failed: {exc}", flush=True)
        status = 1
    finally:
        with _ignoring_signals():
            left = procs.stop_all(children)
            unlinked = unlink_segment(segment)
            print(f"stopped {', '.join(c.name for c in children if c.proc is not None)}; "
                  + (f"STILL RUNNING: pids {left}" if left else "no process left")
                  + f"; segment {segment} {'unlinked' if unlinked else 'was already gone'}",
                  flush=True)
            if left:
                status = 1
    return status


@contextlib.contextmanager
def _ignoring_signals() -> Any:
    """Let the clean-up finish even if Ctrl-C is pressed again."""
    old = {sig: signal.signal(sig, signal.SIG_IGN) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)


def _raise_interrupt(*_: object) -> None:
    raise KeyboardInterrupt


def main(argv: Sequence[str] | None = None) -> int:
    """Parse the command line; run the demo (or, with ``--role reader``, the reader process)."""
    parser = argparse.ArgumentParser(prog="shmtf-demo", description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=10.0, metavar="S",
                        help="seconds of lookups (default 10)")
    parser.add_argument("--hz", type=float, default=4.0,
                        help="reader's lines per second (default 4)")
    parser.add_argument("--domain", type=int, default=None,
                        help="ROS_DOMAIN_ID (default: random in 150..232)")
    parser.add_argument("--segment", default=None, help="segment name (default: a unique one)")
    parser.add_argument("--role", choices=["reader"], help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.role == "reader":
        try:
            return run_reader(args.segment, args.duration, args.hz)
        except KeyboardInterrupt:  # the demo stops its children with SIGINT
            return 130
    signal.signal(signal.SIGTERM, _raise_interrupt)
    return run_demo(args)


if __name__ == "__main__":
    sys.exit(main())
