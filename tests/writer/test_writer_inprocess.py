"""The writer's pieces in this process: time jumps, parameters, both ingest paths, sim-time waits.

No DDS traffic here: rclpy is used for serialization and, in a context of its own on an unused
domain, for the node-level checks. The end-to-end tests are in test_writer_e2e.py.
"""

from __future__ import annotations

import logging
import math
import os
import random
import threading
import time
import uuid
from collections.abc import Iterator

import pytest
from shmtf.reader import WriterStatus
from shmtf.writer import TransformStore
from shmtf.writer.config import WriterConfig
from shmtf.writer.logbridge import RclpyLogHandler, route_to_rclpy
from shmtf.writer.main import ExitCode, main
from support.writer import S, needs_ros

import shmtf
from shmtf import _core
from shmtf.errors import SegmentNotFoundError, WriterConfigError, WriterRunningError
from shmtf.ingest.clock import BackwardJumpDetector


def unique() -> str:
    return f"/shmtf_wunit_{os.getpid()}_{uuid.uuid4().hex[:10]}"


@pytest.fixture
def store() -> Iterator[TransformStore]:
    st = TransformStore.create(unique(), max_frames=64, ring_capacity=64, heartbeat_hz=0)
    try:
        yield st
    finally:
        st.close()
        st.unlink()


# --------------------------------------------------------------------------- time jumps


def test_backward_jump_detector_reports_only_falls_beyond_the_threshold():
    d = BackwardJumpDetector()
    assert d.observe(100 * S) is None
    assert d.observe(500 * S) is None  # forward, by any amount
    assert d.observe(499 * S) is None  # exactly one second back: not more than the threshold
    jump = d.observe(40 * S)
    assert jump is not None and jump.size_ns == 459 * S
    assert "jumped back by 459.000 s" in jump.describe()
    assert d.observe(40 * S - 1) is None
    d.reset()
    assert d.observe(0) is None
    with pytest.raises(ValueError):
        BackwardJumpDetector(0)


# --------------------------------------------------------------------------- parameters


def test_writer_config_defaults_and_refusals():
    cfg = WriterConfig.from_values({}, use_sim_time=True)
    assert cfg.capacities.max_frames == 512 and cfg.capacities.cache_time_ns == 10 * S
    assert cfg.raw and cfg.heartbeat_hz == 20.0 and cfg.use_sim_time
    assert cfg.segment.startswith("/")
    assert (
        WriterConfig.from_values({"cache_time": 2, "segment": "abc"}).capacities.cache_time_ns
        == 2 * S
    )
    for bad, needle in [
        ({"max_frames": 0}, "max_frames"),
        ({"ring_capacity": 1}, "ring_capacity"),
        ({"name_capacity": 12}, "multiple of 8"),
        ({"cache_time": 0.0}, "cache_time"),
        ({"cache_time": "10"}, "number"),
        ({"heartbeat_hz": 5.0}, "stale"),
        ({"segment": "a/b"}, "segment"),
        ({"raw": "yes"}, "raw"),
        ({"max_frames": True}, "max_frames"),
    ]:
        with pytest.raises(WriterConfigError, match=needle):
            WriterConfig.from_values(bad)


def test_main_help_and_bad_arguments_need_no_ros(capsys):
    assert main(["shmtf-writer", "--help"]) == ExitCode.OK
    out = capsys.readouterr().out
    for needle in ("use_sim_time", "cache_time", "heartbeat_hz", "exit codes", "3 another writer"):
        assert needle in out
    assert main(["shmtf-writer", "--bogus"]) == ExitCode.USAGE
    assert "--ros-args" in capsys.readouterr().err


# --------------------------------------------------------------------------- no writer


def test_buffer_requiring_a_writer_says_it_is_not_running_and_how_to_start_it():
    with pytest.raises(SegmentNotFoundError) as info:
        shmtf.Buffer(name=unique(), timeout=0.05, require_writer=True)
    text = str(info.value)
    assert "writer is not running" in text and "shmtf-writer" in text and "0.05 s" in text
    with pytest.raises(ValueError, match="needs node="):
        shmtf.Buffer(name=unique(), timeout=0.0, fallback=True)


# --------------------------------------------------------------------------- the two ingest paths


def _corpus(seed: int = 7) -> list[tuple[bool, list[tuple]]]:
    """Messages (static?, transforms) exercising every insert rule, in a fixed order."""
    rng = random.Random(seed)
    frames = [f"f{i}" for i in range(12)]
    out: list[tuple[bool, list[tuple]]] = []
    for k in range(400):
        static = rng.random() < 0.1
        batch = []
        for _ in range(rng.randint(0, 4)):
            parent, child = rng.sample(frames, 2)
            stamp = rng.choice([0, 1, 2, 3]) * S if static else rng.randint(0, 40) * S // 4
            t = [rng.uniform(-5, 5) for _ in range(3)]
            q = [rng.gauss(0, 1) for _ in range(4)]
            n = math.sqrt(sum(v * v for v in q))
            q = [v / n for v in q]
            r = rng.random()
            if r < 0.03:
                child = parent  # TF_SELF_TRANSFORM
            elif r < 0.06:
                t[1] = float("nan")
            elif r < 0.075:
                q = [v * 1.5 for v in q]  # stored normalised: tf2 keeps its read-back rotation
            elif r < 0.09:
                q = [0.0, 0.0, 0.0, 0.0]  # tf2 tags it TF_NAN_INPUT and TF_DENORMALIZED_QUATERNION
            elif r < 0.11:
                child = ""
            elif r < 0.13:
                parent = "/" + parent
            elif r < 0.15 and batch:
                batch.append(batch[-1])  # exact duplicate
                continue
            batch.append((parent, child, stamp, t, q))
        out.append((static, batch))
        if k == 200:
            out.append((False, [("f0", "f1", 0, [0, 0, 0], [0, 0, 0, 1])]))
    return out


def _message(transforms: list[tuple]) -> object:
    from geometry_msgs.msg import TransformStamped
    from tf2_msgs.msg import TFMessage

    msgs = []
    for parent, child, stamp, t, q in transforms:
        m = TransformStamped()
        m.header.frame_id, m.child_frame_id = parent, child
        m.header.stamp.sec, m.header.stamp.nanosec = divmod(stamp, S)
        tr = m.transform.translation
        tr.x, tr.y, tr.z = (float(v) for v in t)
        r = m.transform.rotation
        r.x, r.y, r.z, r.w = (float(v) for v in q)
        msgs.append(m)
    return TFMessage(transforms=msgs)


def _contents(st: TransformStore) -> tuple:
    """Frames with their samples, and the counters: what a reader can observe."""
    reader = _core.Reader(st._mapping.map)
    try:
        frames = [
            {k: v for k, v in f.items() if k != "last_insert_mono_ns"} for f in reader.frames()
        ]
        samples = {
            f["name"]: [(s, p, tuple(t), tuple(q)) for s, p, t, q in reader.samples(f["name"])]
            for f in frames
        }
    finally:
        reader.release()
    return frames, samples, st.counters()


@needs_ros
def test_raw_cdr_and_generated_messages_give_identical_segments():
    from rclpy.serialization import deserialize_message, serialize_message
    from tf2_msgs.msg import TFMessage

    caps = {"max_frames": 10, "ring_capacity": 4, "cache_time_ns": 5 * S, "heartbeat_hz": 0}
    raw, typed = TransformStore.create(unique(), **caps), TransformStore.create(unique(), **caps)
    try:
        for static, batch in _corpus():
            data = serialize_message(_message(batch))
            raw.ingest_cdr(data, static=static, authority="pub")
            typed.set_transforms(
                deserialize_message(data, TFMessage).transforms, "pub", static=static
            )
        a, b = _contents(raw), _contents(typed)
        assert a == b
        c = a[2]
        for key in (
            "overwritten",
            "TF_OLD_DATA",
            "TF_DUPLICATE",
            "TF_SELF_TRANSFORM",
            "TF_NAN_INPUT",  # a zero quaternion's read-back is NaN: counted here, its first tag
            "TF_NO_CHILD_FRAME_ID",
            "TF_FRAME_CAPACITY",
        ):
            assert c[key] > 0, key  # the corpus exercises every rule
    finally:
        for st in (raw, typed):
            st.close()
            st.unlink()


@needs_ros
def test_malformed_cdr_is_counted_and_dropped_whole_and_never_crashes(store, caplog):
    from rclpy.serialization import serialize_message

    good = serialize_message(
        _message(
            [
                ("map", "odom", S, [1, 2, 3], [0, 0, 0, 1]),
                ("odom", "base", S, [4, 5, 6], [0, 0, 0, 1]),
            ]
        )
    )
    for n in range(len(good)):  # every truncation
        assert store.ingest_cdr(good[:n], static=False) == 0
    c = store.counters()
    assert (
        c["TF_MALFORMED_MESSAGE"] == len(good) and c["stored"] == 0 and c["messages"] == len(good)
    )
    assert "TF_MALFORMED_MESSAGE" in caplog.text
    rng = random.Random(3)
    for _ in range(3000):  # random corruption: parsed or refused, never a crash
        data = bytearray(good)
        for _ in range(rng.randint(1, 4)):
            data[rng.randrange(len(data))] = rng.randrange(256)
        store.ingest_cdr(bytes(data), static=rng.random() < 0.5)
    assert store.ingest_cdr(good, static=False) in (0, 2)
    assert store.counters()["messages"] == len(good) + 3001


@needs_ros
def test_a_frame_id_that_is_not_utf8_is_refused_and_does_not_break_readers(store):
    from rclpy.serialization import serialize_message

    store.set_transform("map", "odom", 0, (1, 0, 0), (0, 0, 0, 1), static=True)
    data = bytearray(serialize_message(_message([("map", "zzzz", 0, [0, 0, 0], [0, 0, 0, 1])])))
    data[data.find(b"zzzz") + 1] = 0xFF  # what a C++ node may well publish
    assert store.ingest_cdr(bytes(data), static=True) == 0
    assert store.counters()["TF_INVALID_NAME"] == 1
    with shmtf.Buffer(name=store.name, timeout=1.0) as buf:
        assert buf.lookup("map", "odom", 0).translation.tolist() == [1.0, 0.0, 0.0]
        assert [f["name"] for f in buf._frame_info()] == ["odom", "map"]


# --------------------------------------------------------------------------- the reader's clock


class _SimClock:
    """Drives a store's header clock from a thread: sim time advancing at ``rate`` x real time."""

    def __init__(self, st: TransformStore, start_ns: int, rate: float, beat: bool = True) -> None:
        self.st, self.now, self.rate, self.beat = st, start_ns, rate, beat
        self._stop = threading.Event()
        st.set_clock(self.now, sim=True)
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        last = time.monotonic()
        while not self._stop.wait(0.01):
            t = time.monotonic()
            self.now += int((t - last) * self.rate * 1e9)
            last = t
            if self.beat:
                self.st.set_clock(self.now, sim=True)

    def __enter__(self) -> _SimClock:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join()


def test_lookup_timeouts_follow_sim_time(store):
    store.set_transform("map", "odom", 100 * S, (1, 0, 0), (0, 0, 0, 1))
    with shmtf.Buffer(name=store.name, timeout=1.0) as buf:
        with _SimClock(store, 100 * S, rate=10.0):  # 2 s of sim time pass in 0.2 s
            assert buf.now_ns() >= 100 * S
            t0 = time.monotonic()
            with pytest.raises(shmtf.LookupException):
                buf.lookup("map", "nope", 0, timeout=2.0)
            assert 0.15 < time.monotonic() - t0 < 1.0
            t0 = time.monotonic()
            assert not buf.can_transform("map", "nope", 0, timeout=2.0)
            assert 0.15 < time.monotonic() - t0 < 1.0

        with _SimClock(store, 200 * S, rate=0.0):  # paused: the timeout waits for sim time
            done: list[float] = []

            def publish_later() -> None:
                time.sleep(0.5)
                store.set_transform("map", "late", 200 * S, (2, 0, 0), (0, 0, 0, 1))
                done.append(time.monotonic())

            threading.Thread(target=publish_later).start()
            t = buf.lookup("map", "late", 0, timeout=0.1)  # 0.1 sim-s never pass while paused
            assert t.translation.tolist() == [2.0, 0.0, 0.0] and done
        store.set_clock(None)
        assert abs(buf.now_ns() - time.time_ns()) < S  # system time: the system clock
        t0 = time.monotonic()
        with pytest.raises(shmtf.LookupException):
            buf.lookup("map", "nope", 0, timeout=0.2)
        assert 0.18 < time.monotonic() - t0 < 0.6


def test_a_dead_sim_time_writer_times_out_on_wall_time_and_shows_stale(store):
    with shmtf.Buffer(name=store.name, timeout=1.0) as buf:
        store.set_clock(5 * S, sim=True)
        assert buf.writer_status() is WriterStatus.ALIVE
        assert buf.now_ns() == 5 * S
        t0 = time.monotonic()
        with pytest.raises(shmtf.LookupException):
            buf.lookup("map", "nope", 0, timeout=0.2)  # sim time never moves: wall time after 1 s
        assert 1.0 < time.monotonic() - t0 < 2.5
        assert buf.writer_status() is WriterStatus.STALE
        store.close()
        assert buf.writer_status() is WriterStatus.CLOSED


# --------------------------------------------------------------------------- logging


class _FakeRosLogger:
    def __init__(self) -> None:
        self.lines: list[tuple[str, str]] = []

    def get_effective_level(self) -> int:
        return 10

    def __getattr__(self, level: str):
        return lambda msg: self.lines.append((level, msg))


def test_python_log_records_reach_the_rclpy_logger_at_their_severity():
    fake = _FakeRosLogger()
    handler = route_to_rclpy(fake, "shmtf.test_bridge")
    try:
        log = logging.getLogger("shmtf.test_bridge.child")
        log.debug("d")
        log.info("i")
        log.warning("w")
        log.error("e")
        log.critical("c")
        assert fake.lines == [
            ("debug", "d"),
            ("info", "i"),
            ("warning", "w"),
            ("error", "e"),
            ("fatal", "c"),
        ]
        assert isinstance(handler, RclpyLogHandler)
    finally:
        logging.getLogger("shmtf.test_bridge").removeHandler(handler)


# --------------------------------------------------------------------------- rclpy, no traffic


@needs_ros
def test_listener_clears_on_a_backward_jump_of_ros_time_only(ros_context, store):
    import rclpy
    from rclpy.parameter import Parameter
    from rclpy.serialization import serialize_message
    from rclpy.time import Time

    from shmtf.ingest.listener import StoreListener

    node = rclpy.create_node(
        "shmtf_test_listener",
        context=ros_context,
        parameter_overrides=[Parameter("use_sim_time", value=True)],
    )
    try:
        listener = StoreListener(node, store)
        clock = node.get_clock()
        clock.set_ros_time_override(Time(seconds=100, clock_type=clock.clock_type))
        listener.tick()
        head = store.header()
        assert (head["writer_time_ns"], head["clock_kind"]) == (100 * S, 1)
        listener._on_tf_raw(
            serialize_message(_message([("map", "odom", 99 * S, [1, 0, 0], [0, 0, 0, 1])]))
        )
        listener._on_static_raw(
            serialize_message(_message([("odom", "lidar", 0, [0, 0, 1], [0, 0, 0, 1])]))
        )
        assert store.counters()["stored"] == 2

        clock.set_ros_time_override(
            Time(seconds=99.2, clock_type=clock.clock_type)
        )  # small step back
        listener.tick()
        assert store.counters()["clears"] == 0
        clock.set_ros_time_override(
            Time(seconds=30, clock_type=clock.clock_type)
        )  # the jump callback
        assert store.counters()["clears"] == 1
        listener.tick()  # and the timer does not count it twice
        assert store.counters()["clears"] == 1
        with shmtf.Buffer(name=store.name, timeout=1.0) as buf:
            assert buf.frames() == ["odom", "map", "lidar"]
            assert not buf.can_transform("map", "odom", 0)  # dynamic history gone
            assert buf.lookup("odom", "lidar", 0).translation.tolist() == [0.0, 0.0, 1.0]
            assert buf.now_ns() == 30 * S
        listener.close()
        store.close()
        listener._on_tf_raw(b"\x00\x01\x00\x00")  # a late callback after close: ignored
    finally:
        node.destroy_node()


@needs_ros
def test_writer_node_refuses_a_second_writer_and_bad_parameters(ros_context):
    from rclpy.parameter import Parameter
    from shmtf.writer.node import WriterNode

    name = unique()
    first = WriterNode(
        context=ros_context,
        parameter_overrides=[
            Parameter("segment", value=name),
            Parameter("max_frames", value=16),
            Parameter("cache_time", value=3),
        ],
    )
    try:
        assert first.config.capacities.cache_time_ns == 3 * S
        assert first.store is not None and first.store.header()["max_frames"] == 16
        with pytest.raises(WriterRunningError, match=f"pid {os.getpid()}"):
            WriterNode(context=ros_context, parameter_overrides=[Parameter("segment", value=name)])
        assert first.store.header()["state"] == _core.STATE_OPEN
        with pytest.raises(WriterConfigError, match="heartbeat_hz"):
            WriterNode(
                context=ros_context,
                parameter_overrides=[
                    Parameter("segment", value=unique()),
                    Parameter("heartbeat_hz", value=2.0),
                ],
            )
    finally:
        first.close()
        first.destroy_node()
        from shmtf.segment import unlink_segment

        unlink_segment(name)
