"""shmtf-writer end to end: real rclpy publishers in other processes, Fast DDS, the real writer.

Each test starts its own writer on a unique segment; publishers and readers are
``rosproc.py`` children. Everything runs in one ROS domain per module with discovery kept on
this host. Frame names carry a per-test prefix, so nothing else on the domain can interfere.
"""

from __future__ import annotations

import math
import signal
import time
import uuid

import pytest
from shmtf.reader import WriterStatus, snapshot
from shmtf.tools.procs import writer_command
from support.writer import S, needs_ros, wait_alive, wait_until

import shmtf
from shmtf import _core

pytestmark = [pytest.mark.slow, pytest.mark.ros, needs_ros]

IDENTITY = (0.0, 0.0, 0.0, 1.0)
Q90Z = (0.0, 0.0, math.sin(math.pi / 4), math.cos(math.pi / 4))


def tf(parent, child, stamp_ns, xyz=(0.0, 0.0, 0.0), q=IDENTITY):
    return [parent, child, int(stamp_ns), list(xyz), list(q)]


def prefix() -> str:
    return "t" + uuid.uuid4().hex[:6] + "_"


def samples(segment: str, frame: str) -> list[tuple]:
    """A frame's samples straight from the segment: (stamp, parent, translation, rotation)."""
    from shmtf.segment import open_segment

    mapping = open_segment(segment)
    try:
        reader = _core.Reader(mapping.map)
        try:
            return [(int(s), str(p), tuple(t), tuple(q)) for s, p, t, q in reader.samples(frame)]
        finally:
            reader.release()
    finally:
        mapping.close()


def counters(segment: str) -> dict:
    """The header's counters; ``rejected`` is the sum over every reason."""
    head = snapshot(segment).header
    out = {k: int(head[k]) for k in ("stored", "overwritten", "clears", "messages")}
    out.update({k: int(v) for k, v in head["rejected"].items()})
    out["rejected"] = sum(int(v) for v in head["rejected"].values())
    return out


def c_take_loop() -> bool:
    """Whether the writer children take /tf with the C loop (the same environment as this)."""
    from shmtf.ingest.rclloop import unavailable

    return unavailable() is None


def wait_counter(segment: str, key: str, value: int, timeout: float = 15.0) -> dict:
    return wait_until(
        lambda: (c := counters(segment))[key] >= value and c,
        timeout,
        f"{key} >= {value} on {segment}",
    )


def writer_with_publisher(procs, segment, **params):
    """A live writer on ``segment`` and a publisher whose /tf and /tf_static it has matched."""
    writer = procs.writer(segment, **params)
    pub = procs.role("pub", "shmtf_test_pub")
    wait_alive(segment, writer)
    for topic in ("/tf", "/tf_static"):
        assert pub.call("wait_subs", topic=topic, count=1)["count"] >= 1
    return writer, pub


def test_dynamic_and_static_transforms_arrive_as_published(procs, segment):
    """Several transforms per message, dynamic and static: the segment holds what was sent."""
    p = prefix()
    writer, pub = writer_with_publisher(procs, segment)
    sent = []
    for k in range(5):
        stamp = 100 * S + k * S // 10
        msg = [
            tf(p + "map", p + "odom", stamp, (k, 0.5, 0.0), Q90Z),
            tf(p + "odom", p + "base", stamp, (0.1 * k, -1.0, 0.25)),
        ]
        sent.append(msg)
        pub.call("tf", transforms=msg)
    pub.call(
        "static",
        transforms=[
            tf(p + "base", p + "lidar", 0, (0.5, 0.0, 1.5)),
            tf(p + "base", p + "camera", 7 * S, (0.2, 0.1, 1.0), Q90Z),
        ],
    )
    c = wait_counter(segment, "stored", 12)
    assert c["messages"] == 6 and c["stored"] == 12
    assert c["rejected"] == 0

    got = samples(segment, p + "odom")
    assert [(s, par, t, q) for s, par, t, q in got] == [
        (100 * S + k * S // 10, p + "map", (float(k), 0.5, 0.0), Q90Z) for k in range(5)
    ]
    assert [s[2] for s in samples(segment, p + "base")] == [(0.1 * k, -1.0, 0.25) for k in range(5)]
    assert samples(segment, p + "camera") == [(7 * S, p + "base", (0.2, 0.1, 1.0), Q90Z)]

    with shmtf.Buffer(name=segment, timeout=1.0) as buf:
        frames = {f.name: f for f in snapshot(segment).frames}
        assert frames[p + "lidar"].kind == "static" and frames[p + "odom"].kind == "dynamic"
        # the C take loop records the publishing node (below); the Python path cannot
        if not c_take_loop():
            assert frames[p + "odom"].authority == "Authority undetectable"
        t = buf.lookup(p + "map", p + "base", 100 * S + 2 * S // 10)
        # odom at (2, 0.5, 0) rotated 90 degrees about z; base at (0.2, -1, 0.25) in odom
        assert t.translation.tolist() == pytest.approx([2 + 1.0, 0.5 + 0.2, 0.25])
        mid = buf.lookup(p + "map", p + "odom", 100 * S + S // 20)
        assert mid.translation.tolist() == pytest.approx([0.5, 0.5, 0.0])
        assert buf.lookup(p + "base", p + "lidar", 0).translation.tolist() == [0.5, 0.0, 1.5]
    assert writer.alive()
    if c_take_loop():
        assert publisher_known(pub, segment, p + "map", p + "odom", "/shmtf_test_pub")


def publisher_known(
    pub, segment: str, parent: str, frame: str, node: str, timeout: float = 10.0
) -> bool:
    """Publish ``parent -> frame`` until the writer records ``node`` as its authority.

    Fast DDS announces a node's name a little after its endpoints: the first messages of a new
    publisher may be stored with an empty authority (docs/writer.md). Once the graph has the
    name, every message records it.
    """
    k, deadline = 0, time.monotonic() + timeout
    while time.monotonic() < deadline:
        k += 1
        pub.call("tf", transforms=[tf(parent, frame, 1000 * S + k)])
        time.sleep(0.05)
        got = {f.name: f.authority for f in snapshot(segment).frames}.get(frame)
        if got == node:
            return True
        assert got in ("", None, node), f"{frame} recorded as published by {got!r}"
    return False


def test_static_transforms_published_before_the_writer_started_arrive_from_two_publishers(
    procs, segment
):
    """/tf_static is transient local: a writer that starts late gets every latched message."""
    p = prefix()
    pub_a = procs.role("pub", "shmtf_test_static_a", wait=False)
    pub_b = procs.role("pub", "shmtf_test_static_b", wait=False)
    for pub in (pub_a, pub_b):
        pub.wait_event("ready", 30.0)
    pub_a.call(
        "static",
        transforms=[
            tf(p + "base", p + "lidar", 0, (1.0, 0.0, 0.0)),
            tf(p + "base", p + "imu", 0, (0.0, 1.0, 0.0)),
        ],
    )
    pub_b.call("static", transforms=[tf(p + "base", p + "camera", 0, (0.0, 0.0, 1.0))])
    time.sleep(0.5)  # both publishes are well over before the writer exists
    writer = procs.writer(segment)
    wait_alive(segment, writer)
    t0 = time.monotonic()
    names = wait_until(
        lambda: (
            {f.name for f in snapshot(segment).frames} >= {p + "lidar", p + "imu", p + "camera"}
            and True
        ),
        15.0,
        "three static frames",
    )
    assert names
    print(f"latched statics arrived {time.monotonic() - t0:.2f} s after the writer was up")
    with shmtf.Buffer(name=segment, timeout=1.0) as buf:
        assert buf.lookup(p + "lidar", p + "camera", 0).translation.tolist() == [-1.0, 0.0, 1.0]
        assert buf.lookup(p + "base", p + "imu", 0).translation.tolist() == [0.0, 1.0, 0.0]
    c = counters(segment)
    assert c["stored"] == 3 and c["messages"] == 2


def test_bad_transforms_are_counted_and_logged_and_good_ones_in_the_same_message_stored(
    procs, segment
):
    p = prefix()
    writer, pub = writer_with_publisher(procs, segment)
    nan = float("nan")
    pub.call(
        "tf",
        transforms=[
            tf(p + "map", p + "good1", S, (1.0, 2.0, 3.0)),
            tf(p + "map", p + "nan_child", S, (nan, 0.0, 0.0)),
            tf(p + "selfie", p + "selfie", S),
            tf(p + "map", "", S),
            tf("", p + "orphan", S),
            tf(p + "map", p + "squashed", S, q=(0.0, 0.0, 0.0, 0.0)),  # NaN after tf2's matrix
            tf(
                "/" + p + "map", p + "good2", S, (4.0, 5.0, 6.0)
            ),  # a leading '/' is stripped, as tf2 does
        ],
    )
    c = wait_counter(segment, "messages", 1)
    c = wait_until(
        lambda: (c := counters(segment))["stored"] + c["rejected"] >= 7 and c,
        10.0,
        "all seven handled",
    )
    assert c["stored"] == 2
    assert (
        c["TF_NAN_INPUT"],
        c["TF_SELF_TRANSFORM"],
        c["TF_NO_CHILD_FRAME_ID"],
        c["TF_NO_FRAME_ID"],
        c["TF_DENORMALIZED_QUATERNION"],
    ) == (2, 1, 1, 1, 0)  # the zero quaternion: both tags logged, counted under the first
    assert samples(segment, p + "good1")[0][2] == (1.0, 2.0, 3.0)
    assert samples(segment, p + "good2")[0][1] == p + "map"
    names = {f.name for f in snapshot(segment).frames}
    assert (
        p + "nan_child" not in names and p + "squashed" not in names and p + "selfie" not in names
    )
    log = wait_until(
        lambda: p + "orphan" in writer.output() and writer.output(),
        5.0,
        "the rejections in the writer's log",
    )
    for needle in (
        "TF_NAN_INPUT",
        p + "nan_child",
        "TF_SELF_TRANSFORM",
        p + "selfie",
        "TF_NO_CHILD_FRAME_ID",
        "TF_NO_FRAME_ID",
        p + "orphan",
        # not squashed: its line (TF_NAN_INPUT first) is rate-limited with nan_child's
        "[shmtf_writer]",
    ):
        assert needle in log, needle


@pytest.mark.parametrize("raw", [True, False], ids=["raw", "typed"])
def test_malformed_cdr_is_counted_and_dropped_and_the_writer_keeps_running(procs, segment, raw):
    """Bytes that are no TFMessage, published as they are: dropped, never a crash."""
    p = prefix()
    writer, pub = writer_with_publisher(procs, segment, raw=raw)
    good = bytes.fromhex("000100000100000001000000020000000600000077")  # cut short in a string
    for junk in (good, b"\x07\x07\x07\x07garbage", b"\x00\x01\x00\x00\xff\xff\xff\x7f"):
        pub.call("raw", topic="/tf", hex=junk.hex())
    pub.call("tf", transforms=[tf(p + "map", p + "after", S, (1.0, 0.0, 0.0))])
    wait_until(lambda: samples(segment, p + "after"), 15.0, "the good message after the junk")
    assert writer.alive()
    c = counters(segment)
    if raw:
        assert c["TF_MALFORMED_MESSAGE"] == 3 and c["messages"] == 4
        # the log line can trail the counters a little (the writer's output is read through a pipe)
        wait_until(
            lambda: "TF_MALFORMED_MESSAGE" in writer.output(), 10.0, "the malformed log line"
        )
    else:
        # Fast DDS drops what it cannot deserialize before rclpy sees it: on the generated-message
        # path junk is invisible, hence not counted (a limit of that path, see docs/writer.md)
        assert c["messages"] == 1 and c["TF_MALFORMED_MESSAGE"] == 0
    assert snapshot(segment).status is WriterStatus.ALIVE


def test_raw_and_generated_message_paths_give_identical_segments(procs, segment):
    """The C CDR fast path and the generated-message fallback store exactly the same."""
    p = prefix()
    other = segment + "_typed"
    procs.segments.append(other)
    w_raw = procs.writer(segment, raw=True, max_frames=32, ring_capacity=4, cache_time=2.0)
    w_typed = procs.writer(other, raw=False, max_frames=32, ring_capacity=4, cache_time=2.0)
    pub = procs.role("pub", "shmtf_test_pub_ident")
    wait_alive(segment, w_raw)
    wait_alive(other, w_typed)
    for topic in ("/tf", "/tf_static"):
        assert pub.call("wait_subs", topic=topic, count=2)["count"] >= 2
    n = 0
    for k in range(12):  # ring of 4: overwrites; a 2 s cache: old data refused
        stamp = 10 * S + (k * 7 % 12) * S // 3
        pub.call(
            "tf",
            transforms=[
                tf(p + "map", p + "odom", stamp, (k, 0, 0)),
                tf(p + "odom", p + "base", stamp, (0, k, 0), Q90Z),
                tf(p + "map", p + "odom", stamp, (k, 0, 0)),
            ],
        )  # an exact copy (tf2 keeps other samples at one stamp)
        n += 1
    pub.call(
        "tf", transforms=[tf(p + "x", p + "x", S), tf(p + "map", p + "bad", S, q=(0, 0, 0, 0))]
    )
    # /tf and /tf_static are separate topics: their relative order differs between the two
    # writers, so the static frames here are disjoint from the dynamic ones (the in-process test
    # covers a frame switching between the two, in a fixed order)
    pub.call(
        "static",
        transforms=[
            tf(p + "base", p + "lidar", 0, (0.5, 0, 1)),
            tf(p + "map", p + "mast", 0),
            tf(p + "mast", p + "mast", 0),
        ],
    )
    n += 2
    wait_counter(segment, "messages", n)
    wait_counter(other, "messages", n)
    time.sleep(0.2)
    a, b = snapshot(segment), snapshot(other)
    # frame ids follow the order of first arrival, which differs across topics: compare by name.
    # The authority differs by design: only the C take loop (raw path) knows the publisher.
    strip = ("last_insert_mono_ns", "authority")
    fa = sorted(
        ({k: v for k, v in vars(f).items() if k not in strip} for f in a.frames),
        key=lambda f: f["name"],
    )
    fb = sorted(
        ({k: v for k, v in vars(f).items() if k not in strip} for f in b.frames),
        key=lambda f: f["name"],
    )
    assert fa == fb
    assert counters(segment) == counters(other)
    c = counters(segment)
    assert c["overwritten"] > 0 and c["TF_DUPLICATE"] > 0 and c["TF_SELF_TRANSFORM"] == 2
    for f in a.frames:
        assert samples(segment, f.name) == samples(other, f.name), f.name


def test_second_writer_refuses_with_exit_code_3_naming_the_first_which_keeps_serving(
    procs, segment
):
    p = prefix()
    first, pub = writer_with_publisher(procs, segment)
    incarnation = snapshot(segment).header["incarnation"]
    second = procs.writer(segment)
    assert second.wait_exit(20.0) == 3
    err = second.output()
    assert f"pid {first.pid}" in err and segment in err and "one writer per segment" in err
    assert first.alive()
    snap = snapshot(segment)
    assert snap.header["incarnation"] == incarnation and snap.status is WriterStatus.ALIVE
    pub.call("tf", transforms=[tf(p + "map", p + "still", S, (3.0, 0, 0))])
    wait_until(lambda: samples(segment, p + "still"), 10.0, "the first writer still ingesting")


def test_sigint_and_sigterm_shut_down_cleanly_and_mark_the_segment_closed(procs, segment):
    other = segment + "_b"
    procs.segments.append(other)
    w_int, w_term = procs.writer(segment), procs.writer(other)
    wait_alive(segment, w_int)
    wait_alive(other, w_term)
    w_int.signal(signal.SIGINT)
    w_term.signal(signal.SIGTERM)
    assert w_int.wait_exit() == 0, w_int.output()
    assert w_term.wait_exit() == 0, w_term.output()
    assert snapshot(segment).status is WriterStatus.CLOSED
    assert snapshot(other).status is WriterStatus.CLOSED
    assert "SIGINT" in w_int.output() and "SIGTERM" in w_term.output()
    assert "marked closed" in w_term.output()


def test_writer_killed_and_restarted_while_readers_look_up(procs, segment):
    """SIGKILL: the segment stays readable, readers call it stale; a new writer: they switch."""
    p = prefix()
    first, pub = writer_with_publisher(procs, segment)
    pub.call("static", transforms=[tf(p + "map", p + "odom", 0, (1.0, 0, 0))])
    wait_until(lambda: samples(segment, p + "odom"), 10.0, "the static transform")
    readers = [procs.role("reader", segment, p + "map", p + "odom") for _ in range(2)]
    time.sleep(0.3)
    first.signal(signal.SIGKILL)
    first.wait_exit()
    time.sleep(1.3)  # past the 1 s staleness threshold
    for r in readers:
        stats = r.call("stats")
        assert stats["status"] == "stale", stats
        assert stats["last"] == [1.0, 0.0, 0.0]  # the dead writer's data is still served

    second = procs.writer(segment)
    wait_alive(segment, second)
    # the static publisher's latched message reaches the new writer; then a new value
    wait_until(
        lambda: samples(segment, p + "odom"), 15.0, "the static transform in the new incarnation"
    )
    pub.call("static", transforms=[tf(p + "map", p + "odom", 0, (2.0, 0, 0))])
    for r in readers:
        stats = wait_until(
            lambda r=r: (s := r.call("stats"))["last"] == [2.0, 0.0, 0.0] and s,
            15.0,
            "the reader sees the new writer's value",
        )
        assert r.alive(), r.output()
        assert len(stats["incarnations"]) == 2, stats
        assert stats["status"] == "alive"
        # between the new segment's creation and the arrival of the latched transform, the
        # frame is briefly unknown; nothing else may go wrong
        assert set(stats["errors"]) <= {"LookupException"}, stats


def test_sim_time_follows_clock_and_a_backward_jump_clears_the_dynamic_history(procs, segment):
    p = prefix()
    writer = procs.writer(segment, use_sim_time=True)
    pub = procs.role("pub", "shmtf_test_clock")
    wait_alive(segment, writer)
    for topic in ("/tf", "/tf_static", "/clock"):
        assert pub.call("wait_subs", topic=topic, count=1)["count"] >= 1

    def sim_time(ns: int) -> None:
        """Publish /clock until the writer shows it: rclpy's /clock subscription is best effort."""
        wait_until(
            lambda: pub.call("clock", ns=ns) and snapshot(segment).header["writer_time_ns"] == ns,
            10.0,
            f"sim time {ns / S} s in the header",
        )

    sim_time(100 * S)
    with shmtf.Buffer(name=segment, timeout=1.0) as buf:
        assert buf.now_ns() == 100 * S
        assert snapshot(segment).header["clock_kind"] == 1
        pub.call(
            "tf", transforms=[tf(p + "map", p + "odom", 99 * S), tf(p + "map", p + "odom", 100 * S)]
        )
        pub.call("static", transforms=[tf(p + "odom", p + "lidar", 0, (1.0, 0, 0))])
        wait_counter(segment, "stored", 3)
        sim_time(int(99.5 * S))  # half a second back: not a jump
        assert buf.now_ns() == int(99.5 * S)
        assert counters(segment)["clears"] == 0

        sim_time(40 * S)  # a bag loops
        wait_until(lambda: counters(segment)["clears"] == 1, 10.0, "one clear")
        assert samples(segment, p + "odom") == []
        assert buf.lookup(p + "odom", p + "lidar", 0).translation.tolist() == [1.0, 0.0, 0.0]
        assert buf.now_ns() == 40 * S
        pub.call("tf", transforms=[tf(p + "map", p + "odom", 40 * S, (5.0, 0, 0))])
        wait_until(lambda: samples(segment, p + "odom"), 10.0, "new data after the jump")
        time.sleep(0.2)
        assert counters(segment)["clears"] == 1 and counters(segment)["TF_OLD_DATA"] == 0
    assert (
        "jumped back by 60.000 s" in writer.output() or "jumped back by 59.500 s" in writer.output()
    )


def _voluntary_switches(pid: int, tid: int) -> int:
    """How often thread ``tid`` of ``pid`` has blocked (each wake-up from a wait is one)."""
    with open(f"/proc/{pid}/task/{tid}/status") as f:
        for line in f:
            if line.startswith("voluntary_ctxt_switches:"):
                return int(line.split()[1])
    raise AssertionError(f"no voluntary_ctxt_switches for {pid}/{tid}")


def test_a_tf_flood_is_all_stored_promptly_without_waking_the_executor_and_sigterm_joins(
    procs, segment
):
    """1000 msg/s from a real publisher: every message stored, visible within milliseconds,
    taken by the ingest thread while the main thread (the executor) sleeps; SIGTERM mid-flood
    still stops the writer cleanly."""
    p = prefix()
    writer, pub = writer_with_publisher(procs, segment)
    parent, child = p + "map", p + "flood"
    n, rate = 3000, 1000.0
    pub.call("tf", transforms=[tf(parent, child, S)])  # the frame exists before the flood
    wait_counter(segment, "stored", 1)
    before = counters(segment)
    main_before = _voluntary_switches(writer.pid, writer.pid)  # tid == pid: the executor

    lags_us: list[float] = []
    pub.send("flood", count=n, rate=rate, parent=parent, child=child)
    with shmtf.Buffer(name=segment, timeout=1.0) as buf:
        last = buf.lookup(parent, child).stamp_ns
        deadline = time.monotonic() + n / rate + 20.0
        while time.monotonic() < deadline and len(lags_us) < n:
            stamp = buf.lookup(parent, child).stamp_ns
            if stamp != last:
                lags_us.append((time.time_ns() - stamp) / 1e3)
                last = stamp
            if not pub.events.empty():
                break
            time.sleep(0.0005)
    reply = pub.wait_event("reply", 30.0)
    assert reply["sent"] == n
    after = wait_until(
        lambda: (c := counters(segment))["messages"] - before["messages"] >= n and c,
        15.0,
        f"{n} more messages",
    )
    main_wakes = _voluntary_switches(writer.pid, writer.pid) - main_before
    assert after["messages"] - before["messages"] == n  # none lost (reliable, depth 100)
    assert after["stored"] - before["stored"] == n
    assert after["rejected"] == 0
    lags_us.sort()
    p50, p90 = lags_us[len(lags_us) // 2], lags_us[int(len(lags_us) * 0.9)]
    print(
        f"flood of {n} at {rate:g} msg/s in {reply['seconds']:.2f} s: newest stamp seen "
        f"{p50:.0f} / {p90:.0f} / {lags_us[-1]:.0f} µs (p50 / p90 / max) after its publish "
        f"({len(lags_us)} polls saw a new one); the main thread blocked {main_wakes} times"
    )
    # A backed-up queue would show as ~depth / rate = 100 ms; a poll sees a stamp that is up
    # to one message period (1 ms) plus one poll gap old even if delivery were instant.
    assert p50 < 5_000 and p90 < 20_000, (p50, p90)
    # The executor wakes for its 20 Hz heartbeat and 10 Hz spin timeout, not for /tf:
    # ~30 a second, against one per message when it took them.
    assert main_wakes < n / 5, main_wakes

    # SIGTERM in the middle of a flood: the ingest thread is stopped and joined, exit 0.
    pub.send("flood", count=3000, rate=rate, parent=parent, child=child)
    wait_until(
        lambda: counters(segment)["messages"] >= after["messages"] + 200, 15.0, "the second flood"
    )
    t0 = time.monotonic()
    writer.signal(signal.SIGTERM)
    assert writer.wait_exit(10.0) == 0, writer.output()
    assert time.monotonic() - t0 < 5.0
    assert snapshot(segment).status is WriterStatus.CLOSED
    out = writer.output()
    assert "SIGTERM" in out and "marked closed" in out and "did not stop" not in out, out


def test_an_idle_writers_executor_sleeps_about_a_second_and_a_signal_still_wakes_it(procs, segment):
    """With the C loop beating, the executor waits for its once-a-second tick, not for a
    10 Hz spin timeout and a 20 Hz timer; SIGTERM does not wait for that second."""
    if not c_take_loop():
        pytest.skip("the C take loop is unavailable here (the executor beats itself)")
    writer = procs.writer(segment)
    wait_alive(segment, writer)
    time.sleep(1.0)  # start-up done
    before = _voluntary_switches(writer.pid, writer.pid)
    time.sleep(4.0)
    wakes = _voluntary_switches(writer.pid, writer.pid) - before
    # ~1 a second (the tick) plus a few for graph traffic; it was ~30 a second before
    assert wakes <= 16, wakes
    beat = int(snapshot(segment).header["heartbeat_mono_ns"])
    assert time.monotonic_ns() - beat < 500_000_000  # the C thread keeps the heartbeat fresh
    writer.signal(signal.SIGTERM)
    assert writer.wait_exit(10.0) == 0, writer.output()
    assert snapshot(segment).status is WriterStatus.CLOSED


def test_each_frame_records_the_node_that_publishes_it_and_a_second_publisher_is_named(
    procs, segment
):
    """The C take loop maps each message's publisher GID to its node: tf2's authority."""
    if not c_take_loop():
        pytest.skip("the C take loop is unavailable here (the Python path cannot tell)")
    p = prefix()
    writer = procs.writer(segment)
    pub_a = procs.role("pub", "shmtf_test_auth_a")
    pub_b = procs.role("pub", "shmtf_test_auth_b")
    wait_alive(segment, writer)
    for pub, name in ((pub_a, "a"), (pub_b, "b")):
        assert pub.call("wait_subs", topic="/tf", count=1)["count"] >= 1
        assert pub.call("wait_subs", topic="/tf_static", count=1)["count"] >= 1
        assert publisher_known(
            pub, segment, p + "map", p + "warm_" + name, "/shmtf_test_auth_" + name
        )
    pub_a.call("tf", transforms=[tf(p + "map", p + "odom", 10 * S)])
    pub_b.call("tf", transforms=[tf(p + "odom", p + "base", 10 * S)])
    pub_b.call("static", transforms=[tf(p + "base", p + "lidar", 0)])
    # one frame from both: a common tf bug, the one the dump flags
    pub_a.call("tf", transforms=[tf(p + "map", p + "shared", 10 * S)])
    pub_b.call("tf", transforms=[tf(p + "map", p + "shared", 11 * S)])
    wait_until(
        lambda: (
            {p + n for n in ("odom", "base", "lidar")} <= {f.name for f in snapshot(segment).frames}
            and {f.name: f.count for f in snapshot(segment).frames}.get(p + "shared") == 2
        ),
        15.0,
        "the transforms of both publishers",
    )
    time.sleep(0.2)
    frames = {f.name: f for f in snapshot(segment).frames}
    assert frames[p + "odom"].authority == "/shmtf_test_auth_a"
    assert frames[p + "base"].authority == "/shmtf_test_auth_b"
    assert frames[p + "lidar"].authority == "/shmtf_test_auth_b"
    assert frames[p + "shared"].authority == "/shmtf_test_auth_b"
    if _core.FORMAT_VERSION >= 2:  # format v2 keeps the previous publisher (store_set's rule)
        assert frames[p + "shared"].other_authority == "/shmtf_test_auth_a"
        assert frames[p + "shared"].authority_changes == 1
        assert frames[p + "odom"].other_authority == ""


def start_line(writer) -> str:
    """The writer's start-up log line (the one that says which take path runs)."""

    def find() -> str | None:
        lines = [ln for ln in writer.output().splitlines() if "writing /tf and /tf_static" in ln]
        return lines[0] if lines else None

    return str(wait_until(find, 15.0, "the writer's start-up line"))


def test_the_log_says_which_take_path_runs_and_the_python_path_still_stores(procs, segment):
    """The C take loop by default; SHMTF_TAKE_LOOP=python (or no _rclloop) the Python thread."""
    cmd = writer_command(segment)
    writer = procs.start(cmd, name="writer:python", env={**procs.env, "SHMTF_TAKE_LOOP": "python"})
    procs.segments.append(segment)
    wait_alive(segment, writer)
    pub = procs.role("pub", "shmtf_test_path_pub")
    assert pub.call("wait_subs", topic="/tf", count=1)["count"] >= 1
    pub.call("tf", transforms=[tf("pmap", "pbase", 5 * S, (1.0, 2.0, 3.0))])
    wait_counter(segment, "stored", 1)
    start = start_line(writer)
    assert "Python ingest thread" in start
    assert "C take loop unavailable: SHMTF_TAKE_LOOP=python" in start
    assert samples(segment, "pbase")[0][2] == (1.0, 2.0, 3.0)
    if c_take_loop():
        other = procs.writer(segment + "_c")
        wait_alive(segment + "_c", other)
        start = start_line(other)
        assert (
            "C take loop (rcl, no Python per message; taken in the rmw's new-message callbacks)"
            in start
        )
        assert "unavailable" not in start
