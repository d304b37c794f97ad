"""shmtf.tf2_geometry_msgs: tf2_geometry_msgs' functions and numbers, checked by hand.

Each expected value below is worked out from tf2_geometry_msgs' rules (the quaternion's
matrix with the factor 2/|q|², ``R p + t``, ``R v``, ``q_t q_p`` read back with w >= 0, the
covariance blocks ``R B Rᵀ`` with the unnormalised matrix). tests/tf2/test_conversions_vs_tf2.py
compares the same functions with the real tf2_geometry_msgs where a tf2 build exists.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from builtin_interfaces.msg import Time
from geometry_msgs.msg import (
    Point32,
    PointStamped,
    PolygonStamped,
    Pose,
    PoseStamped,
    PoseWithCovarianceStamped,
    Quaternion,
    TransformStamped,
    Vector3Stamped,
)

import shmtf.tf2_geometry_msgs as g
from shmtf.errors import TransformException

H = math.sqrt(0.5)  # sin 45° = cos 45°
ROT_Z_90 = (0.0, 0.0, H, H)
ROT_X_180 = (1.0, 0.0, 0.0, 0.0)


def transform(xyz=(0.0, 0.0, 0.0), q=(0.0, 0.0, 0.0, 1.0), frame="map", sec=7):
    t = TransformStamped()
    t.header.frame_id = frame
    t.header.stamp = Time(sec=sec, nanosec=5)
    t.child_frame_id = "child"
    t.transform.translation.x, t.transform.translation.y, t.transform.translation.z = xyz
    r = t.transform.rotation
    r.x, r.y, r.z, r.w = q
    return t


def point(x, y, z, frame="child"):
    p = PointStamped()
    p.header.frame_id = frame
    p.point.x, p.point.y, p.point.z = float(x), float(y), float(z)
    return p


def xyz(p):
    return (p.x, p.y, p.z)


def xyzw(q):
    return (q.x, q.y, q.z, q.w)


def test_point_is_rotated_then_translated():
    out = g.do_transform_point(point(1, 0, 0), transform((1, 2, 3), ROT_Z_90))
    assert xyz(out.point) == pytest.approx((1.0, 3.0, 3.0), abs=1e-15)


def test_point_result_carries_the_transforms_header():
    t = transform((1, 2, 3), ROT_Z_90, frame="odom", sec=42)
    out = g.do_transform_point(point(1, 0, 0), t)
    assert out.header.frame_id == "odom"
    assert (out.header.stamp.sec, out.header.stamp.nanosec) == (42, 5)
    assert isinstance(out, PointStamped)


def test_off_norm_quaternion_rotates_as_its_normalised_self():
    # tf2_geometry_msgs divides by |q|² in the matrix: (0, 0, 2h, 2h) is the same 90° turn
    out = g.do_transform_point(point(1, 0, 0), transform((0, 0, 0), (0.0, 0.0, 2 * H, 2 * H)))
    assert xyz(out.point) == pytest.approx((0.0, 1.0, 0.0), abs=1e-15)
    scaled = g.do_transform_point(point(0, 0, 5), transform((1, 1, 1), (0.0, 0.0, 0.0, 3.0)))
    assert xyz(scaled.point) == (1.0, 1.0, 6.0)


def test_quaternion_below_epsilon_is_the_identity():
    # |q|² = 2e-18 < eps: the identity, although q/|q| would be a quarter turn about x
    out = g.do_transform_point(point(4, 5, 6), transform((1, 0, 0), (1e-9, 0.0, 0.0, 1e-9)))
    assert xyz(out.point) == (5.0, 5.0, 6.0)


def test_vector_ignores_translation():
    v = Vector3Stamped()
    v.vector.x = 1.0
    out = g.do_transform_vector3(v, transform((1, 2, 3), (0.0, 1.0, 0.0, 0.0)))  # 180° about y
    assert xyz(out.vector) == pytest.approx((-1.0, 0.0, 0.0), abs=1e-15)
    assert isinstance(out, Vector3Stamped)


def test_vector_leaves_the_given_transform_alone():
    t = transform((1, 2, 3), ROT_Z_90)
    v = Vector3Stamped()
    v.vector.x = 1.0
    g.do_transform_vector3(v, t)
    assert xyz(t.transform.translation) == (1.0, 2.0, 3.0)


def test_pose_orientation_is_the_product_read_back_with_positive_w():
    pose = Pose()
    pose.position.x, pose.position.y, pose.position.z = 1.0, 2.0, 3.0
    pose.orientation = Quaternion(x=1.0, y=0.0, z=0.0, w=0.0)
    out = g.do_transform_pose(pose, transform((1, 2, 3), ROT_X_180))
    # R = diag(1, -1, -1): (1, -2, -3) + (1, 2, 3); x180 · x180 = -1, read back as +1
    assert xyz(out.position) == (2.0, 0.0, 0.0)
    assert xyzw(out.orientation) == (0.0, 0.0, 0.0, 1.0)


def test_pose_orientation_composes_target_side_first():
    pose = Pose()
    pose.orientation = Quaternion(x=H, y=0.0, z=0.0, w=H)  # 90° about x
    out = g.do_transform_pose(pose, transform((0, 0, 0), ROT_Z_90))
    # q_z90 * q_x90 = (h²)(1, 1, 1, 1)... = (0.5, 0.5, 0.5, 0.5); the other order gives y -0.5
    assert xyzw(out.orientation) == pytest.approx((0.5, 0.5, 0.5, 0.5), abs=1e-15)


def test_pose_with_off_norm_orientation_comes_back_unit():
    pose = Pose()
    pose.orientation = Quaternion(x=0.0, y=0.0, z=0.0, w=4.0)
    out = g.do_transform_pose(pose, transform((0, 0, 0), (0.0, 0.0, 2 * H, 2 * H)))
    assert xyzw(out.orientation) == pytest.approx((0.0, 0.0, H, H), abs=1e-15)


def test_pose_stamped_takes_the_transforms_header():
    ps = PoseStamped()
    ps.header.frame_id = "child"
    ps.pose.orientation.w = 1.0
    ps.pose.position.x = 1.0
    out = g.do_transform_pose_stamped(ps, transform((0, 0, 1), ROT_Z_90, frame="odom"))
    assert out.header.frame_id == "odom"
    assert xyz(out.pose.position) == pytest.approx((0.0, 1.0, 1.0), abs=1e-15)


COV = tuple(float(v) for _ in range(6) for v in (1, 2, 3, 4, 5, 6))


def test_covariance_blocks_are_rotated_on_both_sides():
    out = g.transform_covariance(COV, transform((1, 2, 3), ROT_X_180))
    d = np.array([1.0, -1.0, -1.0, 1.0, -1.0, -1.0])  # R = diag(1, -1, -1) per 3x3 block
    expected = (np.outer(d, d) * np.array(COV).reshape(6, 6)).reshape(36)
    assert isinstance(out, np.ndarray) and out.shape == (36,)
    assert np.array_equal(out, expected)


def test_covariance_uses_the_unnormalised_matrix():
    # w = 2: r_ii = 2 (w² + ...) - 1 = 7, off-diagonals 0: every block is scaled by 49
    out = g.transform_covariance(COV, transform((0, 0, 0), (0.0, 0.0, 0.0, 2.0)))
    assert np.array_equal(out, 49.0 * np.array(COV))


def test_pose_with_covariance_maps_pose_and_covariance():
    pc = PoseWithCovarianceStamped()
    pc.pose.covariance = COV
    pc.pose.pose.position.x, pc.pose.pose.position.y, pc.pose.pose.position.z = 1.0, 2.0, 3.0
    pc.pose.pose.orientation = Quaternion(x=1.0, y=0.0, z=0.0, w=0.0)
    out = g.do_transform_pose_with_covariance_stamped(pc, transform((1, 2, 3), ROT_X_180))
    assert xyz(out.pose.pose.position) == (2.0, 0.0, 0.0)
    assert xyzw(out.pose.pose.orientation) == (0.0, 0.0, 0.0, 1.0)
    assert out.pose.covariance[1] == -2.0 and out.pose.covariance[7] == 2.0
    assert out.header.frame_id == "map"


def test_polygon_vertices_are_mapped_as_points():
    poly = PolygonStamped()
    poly.header.frame_id = "child"
    for x, y in ((1, 0), (0, 1), (-1, 0)):
        poly.polygon.points.append(Point32(x=float(x), y=float(y), z=0.0))
    out = g.do_transform_polygon_stamped(poly, transform((10, 0, 0), ROT_Z_90))
    got = np.array([xyz(p) for p in out.polygon.points])
    want = [(10.0, 1.0, 0.0), (9.0, 0.0, 0.0), (10.0, -1.0, 0.0)]
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-15)
    assert all(isinstance(p, Point32) for p in out.polygon.points)
    assert out.header.frame_id == "map"


def test_messages_built_without_init_equal_constructed_ones():
    out = g.do_transform_point(point(1, 2, 3), transform((0, 0, 0)))
    built = PointStamped()
    built.header = out.header
    built.point.x, built.point.y, built.point.z = 1.0, 2.0, 3.0
    assert out == built
    assert "x=1.0" in repr(out)


def test_inputs_are_not_modified():
    p = point(1, 2, 3)
    t = transform((1, 2, 3), ROT_Z_90)
    g.do_transform_point(p, t)
    assert xyz(p.point) == (1.0, 2.0, 3.0)
    assert xyzw(t.transform.rotation) == ROT_Z_90


def test_type_exception_is_a_transform_exception():
    from shmtf.errors import TypeException

    assert issubclass(TypeException, TransformException)
    assert TypeException("x").errstr == "x"
