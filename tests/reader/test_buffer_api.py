"""The Buffer surface beyond scalar lookups: batches, points, can_transform, timeouts, tf2_ros,
and a reader in a second process. Expected values come from the tf2 reference model."""

from __future__ import annotations

import math
import multiprocessing
import threading
import time

import numpy as np
import pytest
import shmtf.tools.tf2check.reference as ref
from numpy.testing import assert_allclose
from support.store import S, open_store_and_buffer

ATOL = 1e-9


def yaw(angle: float) -> tuple[float, float, float, float]:
    return (0.0, 0.0, math.sin(angle / 2), math.cos(angle / 2))


def fill(store, model) -> None:
    """A small moving robot: world -> odom (static) -> base (10 Hz, 2 s) -> laser (static)."""
    writes = [("world", "odom", 0, (1.0, 2.0, 0.0), yaw(0.3), True)]
    for i in range(21):
        t = i * S // 10
        writes.append(("odom", "base", t, (0.1 * i, 0.02 * i * i, 0.0), yaw(0.05 * i), False))
    writes.append(("base", "laser", 0, (0.2, 0.0, 0.3), (0.0, 0.0, 0.0, 1.0), True))
    for parent, child, t, xyz, q, static in writes:
        assert store.set_transform(parent, child, t, xyz, q, static=static, authority="test")
        model.set_transform(parent, child, t, xyz, q, static=static, authority="test")


def same_rotations(actual, expected, atol=ATOL):
    actual = np.array(actual, dtype=float).reshape(-1, 4)
    expected = np.array(expected, dtype=float).reshape(-1, 4)
    signs = np.where(np.sum(actual * expected, axis=1) < 0, -1.0, 1.0)
    assert_allclose(actual * signs[:, None], expected, atol=atol)


def test_lookup_many_equals_one_lookup_per_stamp(shm):
    store, buf = shm
    model = ref.ReferenceBufferCore()
    fill(store, model)
    stamps = np.array([0, 1, 150_000_000, 1 * S, 1_999_999_999, 2 * S], dtype=np.int64)
    tr, rot = buf.lookup_many("world", "laser", stamps)
    assert tr.shape == (len(stamps), 3)
    assert rot.shape == (len(stamps), 4)
    for i, t in enumerate(stamps):
        expected = model.lookup("world", "laser", int(t))
        assert_allclose(tr[i], expected.translation, atol=ATOL)
        same_rotations(rot[i], expected.rotation)
        one = buf.lookup("world", "laser", int(t))
        assert_allclose(tr[i], one.translation, atol=1e-12)
        same_rotations(rot[i], one.rotation, atol=1e-12)


def test_lookup_many_raises_a_transform_exception_for_a_stamp_out_of_range(shm, shmtf_api):
    store, buf = shm
    fill(store, ref.ReferenceBufferCore())
    with pytest.raises(shmtf_api.ExtrapolationException):
        buf.lookup_many("world", "laser", np.array([1 * S, 3 * S], dtype=np.int64))


def test_lookup_many_refuses_float_stamps(shm):
    store, buf = shm
    fill(store, ref.ReferenceBufferCore())
    with pytest.raises(TypeError):
        buf.lookup_many("world", "laser", np.array([1.0e9, 1.5e9]))


def test_transform_points_with_one_stamp_and_with_one_stamp_per_point(shm):
    store, buf = shm
    model = ref.ReferenceBufferCore()
    fill(store, model)
    rng = np.random.default_rng(7)
    points = rng.normal(size=(50, 3))
    stamps = rng.integers(0, 2 * S, size=50, dtype=np.int64)

    def expected_at(t, p):
        x = model.lookup("world", "laser", int(t))
        m = ref.quat_to_matrix(x.rotation)
        return np.array(m) @ p + np.array(x.translation)

    out = buf.transform_points(points, "world", "laser", 1 * S)
    assert out.shape == (50, 3)
    assert_allclose(out, [expected_at(1 * S, p) for p in points], atol=ATOL)
    out = buf.transform_points(points, "world", "laser", stamps)
    assert_allclose(
        out, [expected_at(t, p) for t, p in zip(stamps, points, strict=True)], atol=ATOL
    )


def test_can_transform_waits_for_data_within_its_timeout(shm):
    store, buf = shm
    assert not buf.can_transform("world", "base", 0)

    def later():
        time.sleep(0.2)
        store.set_transform(
            "world",
            "base",
            1 * S,
            (1.0, 0.0, 0.0),
            (0.0, 0.0, 0.0, 1.0),
            static=False,
            authority="t",
        )

    threading.Thread(target=later).start()
    assert buf.can_transform("world", "base", 0, timeout=3.0)


def test_lookup_with_timeout_waits_for_data_written_meanwhile(shm):
    store, buf = shm

    def later():
        time.sleep(0.2)
        store.set_transform(
            "world",
            "base",
            1 * S,
            (1.0, 0.0, 0.0),
            (0.0, 0.0, 0.0, 1.0),
            static=False,
            authority="t",
        )

    threading.Thread(target=later).start()
    got = buf.lookup("world", "base", 1 * S, timeout=3.0)
    assert_allclose(got.translation, (1, 0, 0), atol=0)


def test_lookup_with_timeout_raises_a_transform_exception_after_the_timeout(shm, shmtf_api):
    """tf2_ros_py waits with can_transform, then raises the lookup's own exception."""
    _, buf = shm
    start = time.monotonic()
    with pytest.raises(shmtf_api.TransformException):
        buf.lookup("world", "base", 1 * S, timeout=0.3)
    assert time.monotonic() - start >= 0.25


def _read_in_child(name, queue):
    import shmtf

    buf = shmtf.Buffer(name=name, timeout=1.0)
    t = buf.lookup("world", "laser", 1 * S)
    queue.put((list(map(float, t.translation)), list(map(float, t.rotation)), int(t.stamp_ns)))


def test_a_reader_in_another_process_sees_the_same_transforms(shm):
    store, buf = shm
    model = ref.ReferenceBufferCore()
    fill(store, model)
    ctx = multiprocessing.get_context("spawn")
    queue = ctx.Queue()
    proc = ctx.Process(target=_read_in_child, args=(store_name(store, buf), queue))
    proc.start()
    translation, rotation, stamp = queue.get(timeout=30)
    proc.join(timeout=30)
    assert proc.exitcode == 0
    expected = model.lookup("world", "laser", 1 * S)
    assert_allclose(translation, expected.translation, atol=ATOL)
    same_rotations(rotation, expected.rotation)
    assert stamp == 1 * S


def store_name(store, buf) -> str:
    for obj in (store, buf):
        for attr in ("name", "segment_name", "_name"):
            value = getattr(obj, attr, None)
            if isinstance(value, str):
                return value.lstrip("/")
    pytest.skip("store exposes no name")
    raise AssertionError  # unreachable


def test_lookup_transform_returns_transform_stamped_like_tf2_ros(shm):
    pytest.importorskip("geometry_msgs.msg")
    rclpy_time = pytest.importorskip("rclpy.time")
    store, buf = shm
    model = ref.ReferenceBufferCore()
    fill(store, model)
    stamp = 1 * S + 250_000_000
    msg = buf.lookup_transform("world", "laser", rclpy_time.Time(nanoseconds=stamp))
    expected = model.lookup("world", "laser", stamp)
    assert msg.header.frame_id == "world"
    assert msg.child_frame_id == "laser"
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (1, 250_000_000)
    tr = msg.transform.translation
    rot = msg.transform.rotation
    assert_allclose((tr.x, tr.y, tr.z), expected.translation, atol=ATOL)
    assert_allclose((rot.x, rot.y, rot.z, rot.w), expected.rotation, atol=ATOL)
    latest = buf.lookup_transform("world", "laser", rclpy_time.Time())
    assert (latest.header.stamp.sec, latest.header.stamp.nanosec) == (2, 0)


def test_full_ring_drops_the_oldest_and_reports_tf2_past_extrapolation(shmtf_api):
    """shmtf keeps ring_capacity samples per frame (tf2 keeps all within cache_time): what falls
    out of the ring is counted as overwritten and looks to a reader like pruned data."""
    with open_store_and_buffer(ring_capacity=4) as (store, buf):
        for i in range(10):
            assert store.set_transform(
                "w", "b", i * S, (float(i), 0.0, 0.0), (0.0, 0.0, 0.0, 1.0), authority="a"
            )
        assert store.counters()["overwritten"] == 6
        with pytest.raises(shmtf_api.ExtrapolationException) as info:
            buf.lookup("w", "b", 3 * S)
        assert str(info.value) == (
            "Lookup would require extrapolation into the past.  Requested time 3.000000 but the "
            "earliest data is at time 6.000000, when looking up transform from frame [b] to "
            "frame [w]"
        )
        assert_allclose(buf.lookup("w", "b", 7 * S).translation, (7, 0, 0), atol=0)


def test_frame_capacity_and_name_length_refusals_are_counted(shmtf_api):
    ident = (0.0, 0.0, 0.0, 1.0)
    with open_store_and_buffer(max_frames=4, name_capacity=8) as (store, buf):
        assert not store.set_transform("w", "x" * 9, S, (0.0, 0.0, 0.0), ident, authority="a")
        assert store.counters()["TF_NAME_TOO_LONG"] == 1
        for i in range(2):
            assert store.set_transform(f"p{i}", f"c{i}", S, (0.0, 0.0, 0.0), ident, authority="a")
        assert not store.set_transform("p9", "c9", S, (0.0, 0.0, 0.0), ident, authority="a")
        assert store.counters()["TF_FRAME_CAPACITY"] == 1
        assert buf.all_frames_as_string() == (
            "Frame c0 exists with parent p0.\nFrame c1 exists with parent p1.\n"
        )
