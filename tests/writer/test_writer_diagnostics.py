"""The writer's health on /diagnostics, seen by a real rclpy subscriber: one test per status.

Each test starts a real ``shmtf-writer`` process (5 Hz diagnostics, to be quick), drives it into
the situations the status names with a publisher process, and waits for the levels a robot's
monitor would show. The subscriber is an rclpy node of the test's own, spun on a thread.
"""

from __future__ import annotations

import sys
import threading
import time
from collections.abc import Callable, Iterator
from typing import Any

import pytest
from support.writer import S, needs_ros, wait_alive, wait_until

pytestmark = [pytest.mark.slow, pytest.mark.ros, needs_ros]

OK, WARN, ERROR = 0, 1, 2


class Monitor:
    """The latest ``DiagnosticStatus`` of each name, from a /diagnostics subscription."""

    def __init__(self, context: Any) -> None:
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.executors import SingleThreadedExecutor

        self.node = rclpy.create_node("shmtf_test_monitor", context=context)
        self.latest: dict[str, Any] = {}
        self.arrays = 0
        self._lock = threading.Lock()
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self._on_array, 10)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        self._thread = threading.Thread(target=self.executor.spin, daemon=True)
        self._thread.start()

    def _on_array(self, msg: Any) -> None:
        with self._lock:
            self.arrays += 1
            for status in msg.status:
                self.latest[status.name] = status

    def status(self, part: str) -> Any:
        with self._lock:
            return self.latest.get(f"shmtf_writer: {part}")

    def wait_level(
        self,
        part: str,
        level: int,
        contains: str = "",
        timeout: float = 20.0,
        check: Callable[[Any], bool] | None = None,
    ) -> Any:
        """Wait until ``part``'s status has ``level`` and its message ``contains``; return it."""

        def matches() -> Any:
            s = self.status(part)
            if s is None or s.level[0] != level or contains not in s.message:
                return None
            return s if check is None or check(s) else None

        try:
            return wait_until(matches, timeout, f"{part} at level {level} ({contains!r})")
        except AssertionError as exc:
            s = self.status(part)
            now = (
                None if s is None else (s.level[0], s.message, [(v.key, v.value) for v in s.values])
            )
            raise AssertionError(f"{exc}; last: {now}") from None

    def close(self) -> None:
        self.executor.shutdown(timeout_sec=1.0)
        self.node.destroy_node()


@pytest.fixture
def monitor(ros_context: Any) -> Iterator[Monitor]:
    m = Monitor(ros_context)
    try:
        yield m
    finally:
        m.close()


def values(status: Any) -> dict[str, str]:
    return {v.key: v.value for v in status.values}


def tf(parent: str, child: str, stamp_ns: int, xyz: tuple[float, ...] = (0.0, 0.0, 0.0)) -> list:
    return [parent, child, stamp_ns, list(xyz), [0.0, 0.0, 0.0, 1.0]]


def start(procs: Any, segment: str, *params: str, env: dict[str, str] | None = None) -> Any:
    procs.segments.append(segment)
    cmd = [sys.executable, "-m", "shmtf.writer.main", "--ros-args", "-p", f"segment:={segment}"]
    for p in ("diagnostics_hz:=5.0", *params):
        cmd += ["-p", p]
    writer = procs.start(cmd, name=f"writer:{segment}", env={**procs.env, **(env or {})})
    wait_alive(segment, writer)
    return writer


def publisher(procs: Any, name: str) -> Any:
    pub = procs.role("pub", name)
    assert pub.call("wait_subs", topic="/tf", count=1)["count"] >= 1
    assert pub.call("wait_subs", topic="/tf_static", count=1)["count"] >= 1
    return pub


def test_ingest_reports_stored_per_second_and_warns_while_transforms_are_refused(
    procs, segment, monitor
):
    writer = start(procs, segment)
    pub = publisher(procs, "shmtf_test_diag_ingest")
    status = monitor.wait_level("ingest", OK, "storing")
    assert status.hardware_id and status.name == "shmtf_writer: ingest"
    assert {"stored per second", "rejected", "stored"} <= set(values(status))
    for k in range(20):
        pub.call("tf", transforms=[tf("map", "odom", (10 + k) * S)])
    monitor.wait_level("ingest", OK, check=lambda s: values(s)["stored"] == "20")
    pub.call("tf", transforms=[tf("map", "odom", 50 * S, (float("nan"), 0.0, 0.0))])
    warn = monitor.wait_level("ingest", WARN, "TF_NAN_INPUT")
    assert values(warn)["rejected TF_NAN_INPUT"].startswith("1 ")
    # nothing refused for a period: back to OK, the count kept
    ok = monitor.wait_level("ingest", OK, "storing")
    assert values(ok)["rejected TF_NAN_INPUT"].startswith("1 ")
    assert writer.alive()


def test_capacity_warns_at_80_percent_and_errors_once_a_frame_was_refused_for_room(
    procs, segment, monitor
):
    start(procs, segment, "max_frames:=5")
    pub = publisher(procs, "shmtf_test_diag_capacity")
    pub.call("tf", transforms=[tf("map", "a", 1 * S), tf("map", "b", 1 * S)])
    ok = monitor.wait_level("capacity", OK, check=lambda s: values(s)["frames"] == "3 of 5")
    assert values(ok)["refused TF_FRAME_CAPACITY"] == "0"
    pub.call("tf", transforms=[tf("map", "c", 1 * S)])  # 4 of 5: 80 %
    warn = monitor.wait_level("capacity", WARN, "frames at 80%")
    assert "max_frames" in warn.message
    pub.call("tf", transforms=[tf("map", "d", 1 * S), tf("map", "e", 1 * S)])  # e: no room
    error = monitor.wait_level("capacity", ERROR, "no room for more than 5 frames")
    assert values(error)["refused TF_FRAME_CAPACITY"] == "1"
    time.sleep(1.0)  # it stays an error: the refused frame is still missing
    assert monitor.status("capacity").level[0] == ERROR


def test_publishers_warns_while_a_frame_has_two_publishing_nodes_naming_both(
    procs, segment, monitor
):
    from shmtf.reader import snapshot

    start(procs, segment)
    pub_a = publisher(procs, "shmtf_test_diag_pub_a")
    pub_b = publisher(procs, "shmtf_test_diag_pub_b")

    def known(pub: Any, child: str, node: str) -> bool:
        # the writer learns a publisher's node from the graph shortly after its first messages
        pub.call("tf", transforms=[tf("map", child, time.time_ns())])
        time.sleep(0.1)
        return any(f.name == child and f.authority == node for f in snapshot(segment).frames)

    wait_until(lambda: known(pub_a, "warm_a", "/shmtf_test_diag_pub_a"), 15.0, "a known")
    wait_until(lambda: known(pub_b, "warm_b", "/shmtf_test_diag_pub_b"), 15.0, "b known")
    monitor.wait_level("publishers", OK, "one publisher per frame")
    stamp = 100 * S
    pub_a.call("tf", transforms=[tf("map", "shared", stamp)])
    pub_b.call("tf", transforms=[tf("map", "shared", stamp + S // 10)])
    warn = monitor.wait_level("publishers", WARN, "'shared' has two publishers")
    assert "/shmtf_test_diag_pub_a" in warn.message and "/shmtf_test_diag_pub_b" in warn.message
    assert values(warn)["shared"] in (
        "/shmtf_test_diag_pub_b, /shmtf_test_diag_pub_a",
        "/shmtf_test_diag_pub_a, /shmtf_test_diag_pub_b",
    )
    # one publisher left: the warning goes after a while (RECENT_S)
    for k in range(2, 10):
        pub_b.call("tf", transforms=[tf("map", "shared", stamp + k * S // 10)])
    monitor.wait_level("publishers", OK, "one publisher per frame", timeout=30.0)


def test_clock_says_sim_or_system_time_and_warns_after_a_jump_back_that_cleared(
    procs, segment, monitor
):
    start(procs, segment, "use_sim_time:=true")
    pub = publisher(procs, "shmtf_test_diag_clock")
    waiting = monitor.wait_level("clock", WARN, "no /clock")
    assert values(waiting)["time source"] == "sim (/clock)"

    def tick(ns: int) -> Callable[[], bool]:
        def go() -> bool:
            pub.call("clock", ns=ns)
            s = monitor.status("clock")
            return s is not None and values(s)["ROS time"] == f"{ns / 1e9:.3f}"

        return go

    wait_until(tick(100 * S), 20.0, "sim time 100 s on /diagnostics")
    ok = monitor.wait_level("clock", OK, "sim time")
    clears = int(values(ok)["clears"])
    pub.call("clock", ns=40 * S)  # back by 60 s: tf2_ros clears, so does the writer
    warn = monitor.wait_level("clock", WARN, "jumped back")
    assert int(values(warn)["clears"]) == clears + 1
    monitor.wait_level("clock", OK, "sim time", timeout=30.0)


def test_clock_on_system_time_is_ok_and_says_so(procs, segment, monitor):
    start(procs, segment)
    ok = monitor.wait_level("clock", OK, "system time")
    assert values(ok)["time source"] == "system"


def test_loop_reports_the_take_mode_and_errors_while_a_take_is_stuck_in_the_store(
    procs, segment, monitor
):
    from shmtf.ingest.rclloop import unavailable

    if unavailable() is not None:
        pytest.skip(f"the C take loop is unavailable: {unavailable()}")
    from shmtf.writer.testhooks import HANG_STORE_ENV, HANG_STORE_SIGNAL

    writer = start(procs, segment, env={HANG_STORE_ENV: "4.0"})
    pub = publisher(procs, "shmtf_test_diag_loop")
    ok = monitor.wait_level("loop", OK, "events")
    assert values(ok)["take mode"] == "events" and "oldest running take [s]" in values(ok)
    writer.signal(HANG_STORE_SIGNAL)  # the store's lock held for 4 s: the next take sticks in it
    pub.call("tf", transforms=[tf("map", "odom", 1 * S)])
    error = monitor.wait_level("loop", ERROR, "has not come round", timeout=10.0)
    assert float(values(error)["oldest running take [s]"]) > 0.5
    monitor.wait_level("loop", OK, "events", timeout=15.0)  # the store returned
    assert writer.alive()


def test_diagnostics_hz_0_publishes_nothing(procs, segment, monitor):
    start(procs, segment, "diagnostics_hz:=0.0")
    time.sleep(2.0)
    assert monitor.arrays == 0
