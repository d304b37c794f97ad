"""shmtf-writer --bag: the live segment filled from a recording, in a separate process."""

from __future__ import annotations

import signal
import subprocess
import sys
import time

import pytest

pytest.importorskip("rosbags")

from shmtf.tools.tf2check.bags import write_bag
from support.store import unique_name

import shmtf
from shmtf import _core
from shmtf.segment import unlink_segment

S = 1_000_000_000
ID = (0.0, 0.0, 0.0, 1.0)


def _bag(tmp_path, n=50):
    recs = []
    for i in range(n):
        recs.append(
            ("/tf", 100 * S + i * S // 10, [("odom", "base", 100 * S + i * S // 10, (i, 0, 0), ID)])
        )
    recs.append(("/tf_static", 100 * S + 5 * S, [("base", "lidar", 0, (0, 0, 1), ID)]))  # late
    return write_bag(tmp_path / "r", recs)


def _writer(*args):
    code = "import sys; from shmtf.writer.main import main; sys.exit(main(sys.argv))"
    return subprocess.Popen(
        [sys.executable, "-c", code, *args],
        stderr=subprocess.PIPE,
        text=True,
    )


def test_replay_fills_the_segment_with_the_bags_clock_and_statics_first(tmp_path):
    name = "/" + unique_name()
    proc = _writer("--bag", str(_bag(tmp_path)), "--rate", "0", "--segment", name)
    try:
        _out, err = proc.communicate(timeout=60)
        assert proc.returncode == 0, err
        assert f"replaying bag {tmp_path / 'r'} into segment {name}" in err
        assert "/clock not published" in err
        with shmtf.Buffer(name=name, require_writer=True) as buf:
            clock = buf._conn.writer_clock()
            assert clock is not None and clock.clock_kind == _core.CLOCK_SIM
            assert clock.writer_time_ns == 100 * S + 49 * S // 10
            assert buf.lookup("odom", "lidar", 100 * S).translation[2] == 1.0  # static, first
            assert buf.lookup("odom", "base", 0).stamp_ns == 100 * S + 49 * S // 10
    finally:
        proc.kill()
        unlink_segment(name)


def test_replay_paces_and_loops_until_stopped(tmp_path):
    name = "/" + unique_name()
    proc = _writer("--bag", str(_bag(tmp_path, 20)), "--rate", "4", "--loop", "--segment", name)
    try:
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:
            try:
                buf = shmtf.Buffer(name=name, require_writer=True)
                break
            except shmtf.SegmentNotFoundError:
                time.sleep(0.05)
        time.sleep(0.3)
        newest = buf.lookup("odom", "base", 0).stamp_ns
        assert newest < 100 * S + 19 * S // 10  # 2 s of bag at rate 4 takes 0.5 s: not done yet
        time.sleep(1.2)  # past the end: a new round began (history cleared, statics kept)
        assert buf.lookup("odom", "lidar", 0).translation[2] == 1.0
        proc.send_signal(signal.SIGTERM)
        _out, err = proc.communicate(timeout=30)
        assert proc.returncode == 0, err
        assert "looping" in err
        assert buf.lookup("base", "lidar", 0).translation[2] == 1.0
        buf.close()
    finally:
        proc.kill()
        unlink_segment(name)


def test_replay_starts_where_asked(tmp_path):
    name = "/" + unique_name()
    proc = _writer("--bag", str(_bag(tmp_path)), "--rate", "0", "--start", "3", "--segment", name)
    try:
        _out, err = proc.communicate(timeout=60)
        assert proc.returncode == 0, err
        with shmtf.Buffer(name=name, require_writer=True) as buf:
            oldest = min(s[0] for s in buf._current().samples("base"))
            assert oldest == 103 * S  # 3 s into the bag
    finally:
        proc.kill()
        unlink_segment(name)


_CLOCK_LISTENER = """
import sys, rclpy
from rosgraph_msgs.msg import Clock
rclpy.init()
node = rclpy.create_node("bag_clock_probe")
got = []
node.create_subscription(Clock, "/clock", lambda m: got.append(m.clock.sec), 10)
print("ready", flush=True)
while rclpy.ok() and len(got) < 3:
    rclpy.spin_once(node, timeout_sec=0.1)
print("clock", got[-1], flush=True)
"""


def test_clock_is_published_only_with_clock(tmp_path):
    import os

    from support.writer import module_domain

    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    env["ROS_DOMAIN_ID"] = str(module_domain(__name__))
    env.pop("_ROS_WHEELS_BOOTSTRAP_COMPLETE", None)
    listener = subprocess.Popen(
        [sys.executable, "-c", _CLOCK_LISTENER], stdout=subprocess.PIPE, text=True, env=env
    )
    name = "/" + unique_name()
    bag = str(_bag(tmp_path, 200))  # 20 s of bag
    writer = None
    try:
        assert listener.stdout.readline().strip() == "ready"
        code = "import sys; from shmtf.writer.main import main; sys.exit(main(sys.argv))"
        writer = subprocess.Popen(
            [sys.executable, "-c", code, "--bag", bag, "--rate", "4", "--clock", "--segment", name],
            stderr=subprocess.PIPE,
            text=True,
            env=env,
        )
        line = listener.stdout.readline().split()
        assert line[0] == "clock" and 100 <= int(line[1]) <= 120  # the bag's time, not now
    finally:
        listener.kill()
        if writer is not None:
            writer.send_signal(signal.SIGTERM)
            _out, err = writer.communicate(timeout=30)
            assert "published on /clock" in err
        unlink_segment(name)
