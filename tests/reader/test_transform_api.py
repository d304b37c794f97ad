"""Buffer.transform() / transform_full() as tf2_ros's BufferInterface, and the registries.

The Buffers read real segments written by a TransformStore. What ``transform()`` must do,
from tf2_ros: look the transform up from ``header.frame_id`` at ``header.stamp`` into the
target frame (``transform_full``: at the object's stamp into ``target_frame`` at
``target_time`` through ``fixed_frame``), hand it to the function registered for the
object's type, and convert the result with ``new_type`` when one is given.
"""

from __future__ import annotations

import math
import os
import struct

import pytest
from builtin_interfaces.msg import Time
from geometry_msgs.msg import PointStamped, PoseStamped, PoseWithCovarianceStamped, Vector3Stamped
from support.store import S, open_store_and_buffer

import shmtf
import shmtf.tf2_geometry_msgs as g
from shmtf.errors import (
    ExtrapolationException,
    LookupException,
    SegmentCorruptError,
    SegmentNotFoundError,
    TransformException,
    TypeException,
)
from shmtf.registration import ConvertRegistration, TransformRegistration, convert

H = math.sqrt(0.5)
IDENT = (0.0, 0.0, 0.0, 1.0)


def chain(store):
    """map -> odom (moving along x, turned 90° about z) -> base (moving along y) -> lidar."""
    for sec, x in ((1, 1.0), (3, 3.0)):
        store.set_transform("map", "odom", sec * S, (x, 0, 0), (0, 0, H, H), authority="t")
        store.set_transform("odom", "base", sec * S, (0, x, 0), IDENT, authority="t")
    store.set_transform("base", "lidar", 0, (0, 0, 1), IDENT, static=True, authority="t")


def point(frame, sec, nanosec=0, xyz=(1.0, 0.0, 0.0)):
    p = PointStamped()
    p.header.frame_id = frame
    p.header.stamp = Time(sec=sec, nanosec=nanosec)
    p.point.x, p.point.y, p.point.z = xyz
    return p


@pytest.fixture
def tree():
    with open_store_and_buffer() as (store, buf):
        chain(store)
        yield store, buf


def test_transform_point_interpolates_at_the_header_stamp(tree):
    _store, buf = tree
    out = buf.transform(point("lidar", 2), "map")
    # at t = 2: map->odom (2, 0, 0) turned 90°, odom->base (0, 2, 0), base->lidar (0, 0, 1)
    # the point (1, 0, 0) in lidar is (1, 2, 1) in odom, (-2, 1, 1) turned, (0, 1, 1) in map
    assert (out.point.x, out.point.y, out.point.z) == pytest.approx((0.0, 1.0, 1.0), abs=1e-12)
    assert out.header.frame_id == "map"
    assert (out.header.stamp.sec, out.header.stamp.nanosec) == (2, 0)


def test_transform_equals_do_transform_of_lookup_transform(tree):
    _store, buf = tree
    for p in (point("lidar", 1, 250_000_000), point("base", 2, 999, (0.3, -4.0, 2.5))):
        fast = buf.transform(p, "map")
        slow = g.do_transform_point(
            p, buf.lookup_transform("map", p.header.frame_id, p.header.stamp)
        )
        assert fast == slow


def test_transform_at_time_zero_uses_the_latest_common_time(tree):
    _store, buf = tree
    out = buf.transform(point("lidar", 0), "map")
    assert (out.header.stamp.sec, out.header.stamp.nanosec) == (3, 0)


def test_transform_pose_stamped_and_vector_and_covariance(tree):
    _store, buf = tree
    ps = PoseStamped()
    ps.header.frame_id, ps.header.stamp = "lidar", Time(sec=2)
    ps.pose.orientation.w = 1.0
    out = buf.transform(ps, "map")
    assert (out.pose.orientation.z, out.pose.orientation.w) == pytest.approx((H, H), abs=1e-12)
    assert out == g.do_transform_pose_stamped(ps, buf.lookup_transform("map", "lidar", Time(sec=2)))

    v = Vector3Stamped()
    v.header.frame_id, v.header.stamp = "lidar", Time(sec=2)
    v.vector.x = 1.0
    vout = buf.transform(v, "map")
    assert (vout.vector.x, vout.vector.y) == pytest.approx((0.0, 1.0), abs=1e-12)

    pc = PoseWithCovarianceStamped()
    pc.header.frame_id, pc.header.stamp = "lidar", Time(sec=2)
    pc.pose.pose.orientation.w = 1.0
    pc.pose.covariance[0] = 4.0  # var(x) in lidar becomes var(y) in map (turned 90°)
    cout = buf.transform(pc, "map")
    assert cout.pose.covariance[7] == pytest.approx(4.0) and abs(cout.pose.covariance[0]) < 1e-12


def test_transform_full_goes_through_the_fixed_frame(tree):
    _store, buf = tree
    # where the point lidar saw at t = 1 is, in base at t = 3, with map held fixed
    out = buf.transform_full(point("lidar", 1), "base", Time(sec=3), "map")
    tf = buf.lookup_transform_full("base", Time(sec=3), "lidar", Time(sec=1), "map")
    assert out == g.do_transform_point(point("lidar", 1), tf)
    assert out.header.frame_id == "base"
    assert (out.header.stamp.sec, out.header.stamp.nanosec) == (3, 0)
    # by hand: at t = 1 the point (1, 0, 0) in lidar is (1, 1, 1) in odom, (0, 1, 1) in map.
    # At t = 3 odom sits at (3, 0, 0) turned 90° (odom (a, b) is map (-b, a)): map (-3, 1)
    # relative to it is odom (1, 3); base sits at (0, 3) in odom, so (1, 0, 1) in base.
    assert (out.point.x, out.point.y, out.point.z) == pytest.approx((1.0, 0.0, 1.0), abs=1e-12)


def test_transform_with_new_type_converts(tree):
    _store, buf = tree
    p = point("lidar", 2)
    out = buf.transform(p, "map", new_type=PointStamped)
    assert isinstance(out, PointStamped)
    assert out == buf.transform(p, "map")

    class AsTuple(tuple):
        pass

    ConvertRegistration().add_convert(
        (PointStamped, AsTuple), lambda m: AsTuple((m.point.x, m.point.y, m.point.z))
    )
    got = buf.transform(p, "map", new_type=AsTuple)
    assert type(got) is AsTuple and got == pytest.approx((0.0, 1.0, 1.0), abs=1e-12)
    full = buf.transform_full(p, "map", Time(sec=2), "map", new_type=AsTuple)
    assert type(full) is AsTuple


def test_transform_waits_its_timeout_then_raises_extrapolation(tree):
    _store, buf = tree
    with pytest.raises(ExtrapolationException):
        buf.transform(point("lidar", 5), "map", timeout=0.05)


def test_unknown_frame_raises_lookup_exception(tree):
    _store, buf = tree
    with pytest.raises(LookupException):
        buf.transform(point("nowhere", 2), "map")


def test_unregistered_type_raises_type_exception_which_is_a_transform_exception(tree):
    _store, buf = tree

    class Opaque:
        header = point("lidar", 2).header

    with pytest.raises(TransformException) as info:
        buf.transform(Opaque(), "map")
    assert type(info.value) is TypeException
    assert str(info.value) == f"Type {Opaque!s} is not loaded or supported"


# ------------------------------------------------------------------ the registries


class Marker:
    """A user type with a header, registered by a test."""

    def __init__(self, frame, sec):
        self.header = point(frame, sec).header
        self.seen = None


def test_user_registered_type_gets_a_transform_stamped(tree):
    _store, buf = tree
    calls = []

    def do_transform_marker(obj, transform):
        calls.append(transform)
        obj.seen = transform.transform.translation.x
        return obj

    TransformRegistration().add(Marker, do_transform_marker)
    out = buf.transform(Marker("lidar", 2), "map")
    assert out.seen == pytest.approx(0.0, abs=1e-12)  # lidar origin at t=2: (2-2, 0...) in map
    assert calls[0].header.frame_id == "map" and calls[0].child_frame_id == "lidar"


def test_registrations_are_class_level():
    marker = object()
    TransformRegistration().add(Marker, lambda o, t: marker)
    assert TransformRegistration().get(Marker)(None, None) is marker


def test_reregistered_point_type_is_called_instead_of_the_fast_path(tree):
    _store, buf = tree
    seen = []

    def custom(obj, transform):
        seen.append(type(transform).__name__)
        return g.do_transform_point(obj, transform)

    TransformRegistration().add(PointStamped, custom)
    try:
        buf.transform(point("lidar", 2), "map")
    finally:
        TransformRegistration().add(PointStamped, g.do_transform_point)
    assert seen == ["TransformStamped"]


def test_convert_deep_copies_same_type_and_uses_registered_conversions():
    p = point("a", 1)
    copy = convert(p, PointStamped)
    assert copy == p and copy is not p

    class Wrapped:
        def __init__(self, msg):
            self.msg = msg

    ConvertRegistration().add_from_msg(Wrapped, Wrapped)
    wrapped = convert(p, Wrapped)  # PointStamped -> its message (itself) -> Wrapped
    assert isinstance(wrapped, Wrapped) and wrapped.msg is p
    with pytest.raises(TypeException):
        convert(wrapped, PointStamped)  # Wrapped has no to_msg


def test_direct_conversion_wins():
    class Target:
        pass

    made = Target()
    ConvertRegistration().add_convert((PointStamped, Target), lambda a: made)
    assert convert(point("a", 1), Target) is made


def test_importing_shmtf_does_not_register_or_import_conversions():
    # the registrations are made by importing shmtf.tf2_geometry_msgs / tf2_sensor_msgs only
    import sys

    from support.children import run_child

    code = (
        "import sys, shmtf\n"
        "from shmtf.registration import TransformRegistration\n"
        "print(sorted(m for m in sys.modules if m.startswith(('geometry_msgs', 'rclpy'))))\n"
    )
    done = run_child([sys.executable, "-c", code], check=True)
    assert done.stdout.strip() == "[]"


# ------------------------------------------------------------------ segment errors at lookup time


def test_segment_errors_met_by_lookups_are_transform_exceptions():
    for cls in (
        shmtf.SegmentCorruptError,
        shmtf.SegmentVersionError,
        shmtf.SegmentNotFoundError,
        shmtf.SegmentContendedError,
        shmtf.errors.SegmentSupersededError,
        shmtf.errors.SegmentStartingError,
    ):
        assert issubclass(cls, TransformException), cls
        assert issubclass(cls, shmtf.SegmentError), cls
    assert not issubclass(shmtf.WriterRunningError, TransformException)


def test_corrupt_segment_under_a_buffer_is_caught_as_transform_exception():
    with open_store_and_buffer() as (store, buf):
        chain(store)
        assert buf.transform(point("lidar", 2), "map").header.frame_id == "map"
        path = "/dev/shm/" + store.name.lstrip("/")
        with open(path, "r+b") as f:  # frame count far past the capacity (docs/format.md §10)
            f.seek(100)
            f.write(struct.pack("<I", 2**20))
        # a name the reader has not seen makes it re-read the frame table, and meet the damage
        for call in (
            lambda: buf.lookup("map", "unseen", 2 * S),
            lambda: buf.lookup_transform("map", "unseen", Time(sec=2)),
            lambda: buf.transform(point("unseen", 2), "map"),
        ):
            with pytest.raises(TransformException) as info:
                call()
            assert isinstance(info.value, SegmentCorruptError)


def test_vanished_writer_is_caught_as_transform_exception():
    with open_store_and_buffer() as (store, buf):
        chain(store)
        store._writer.set_state(shmtf._core.STATE_SUPERSEDED)  # replaced by a writer...
        store.unlink()  # ...that is gone again before the Buffer re-attaches
        with pytest.raises(TransformException) as info:
            buf.transform(point("lidar", 2), "map")
        assert isinstance(info.value, SegmentNotFoundError)
        assert os.path.exists("/dev/shm/" + store.name.lstrip("/")) is False
