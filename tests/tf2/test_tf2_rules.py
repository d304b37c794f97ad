"""tf2's storage and lookup rules (tf2 0.36.4, ROS 2 Jazzy), one test per rule, on real shm.

Each test writes with ``TransformStore.set_transform`` and reads with ``Buffer``. Expected values
are worked out by hand from tf2's source or, where a docstring says "real tf2", were taken from a
build of tf2 0.36.4 (tf2_py ``BufferCore.set_transform`` / ``lookup_transform_core`` on the same
inputs; the script that asked it is tools/tf2check's differential, see README).
"""

from __future__ import annotations

import logging
import math

import numpy as np
import pytest
from numpy.testing import assert_allclose
from support.store import S, open_store_and_buffer, unique_name

import shmtf
from shmtf import writer

IDENTITY = (0.0, 0.0, 0.0, 1.0)
ATOL = 1e-12


def yaw(angle: float) -> tuple[float, float, float, float]:
    return (0.0, 0.0, math.sin(angle / 2), math.cos(angle / 2))


def put(store, parent, child, stamp_ns, xyz=(0.0, 0.0, 0.0), q=IDENTITY, static=False):
    return store.set_transform(parent, child, stamp_ns, xyz, q, static=static, authority="test")


def same_rotation(actual, expected, atol=ATOL):
    """Quaternions equal up to sign (q and -q are one rotation)."""
    actual = np.asarray(actual, dtype=float)
    expected = np.asarray(expected, dtype=float)
    if np.dot(actual, expected) < 0:
        actual = -actual
    assert_allclose(actual, expected, atol=atol)


# ---------------------------------------------------------------------------------------------
# Storage


def test_default_cache_time_is_ten_seconds():
    name = unique_name()
    store = writer.TransformStore.create(
        name=name, max_frames=64, ring_capacity=1024, name_capacity=128
    )
    try:
        buf = shmtf.Buffer(name=name, timeout=1.0)
        assert put(store, "world", "base", 20 * S)
        assert not put(store, "world", "base", 10 * S - 1)  # older than newest - 10 s
        assert put(store, "world", "base", 10 * S)
        assert buf.lookup("world", "base", 10 * S).stamp_ns == 10 * S
    finally:
        store.close()
        store.unlink()


def test_out_of_order_samples_are_inserted_at_their_sorted_place(shm):
    store, buf = shm
    for t in (3, 1, 2):
        assert put(store, "world", "base", t * S, (float(t), 0.0, 0.0))
    for t in (1, 2, 3):
        assert_allclose(buf.lookup("world", "base", t * S).translation, (t, 0, 0), atol=ATOL)
    assert_allclose(buf.lookup("world", "base", S + S // 2).translation, (1.5, 0, 0), atol=ATOL)


def test_old_data_is_rejected_and_counted_as_tf_old_data(shm):
    store, buf = shm
    assert put(store, "world", "base", 20 * S, (20.0, 0.0, 0.0))
    before = store.counters()["TF_OLD_DATA"]
    assert put(store, "world", "base", 10 * S - 1, (9.0, 0.0, 0.0)) is False
    assert store.counters()["TF_OLD_DATA"] == before + 1
    with pytest.raises(shmtf.ExtrapolationException):
        buf.lookup("world", "base", 10 * S - 1)


def test_sample_exactly_cache_time_older_than_newest_is_accepted(shm):
    store, buf = shm
    assert put(store, "world", "base", 20 * S, (20.0, 0.0, 0.0))
    assert put(store, "world", "base", 10 * S, (10.0, 0.0, 0.0))
    assert_allclose(buf.lookup("world", "base", 15 * S).translation, (15, 0, 0), atol=ATOL)


def test_pruning_at_1hz_from_0_to_20_leaves_9_as_oldest(shm):
    store, buf = shm
    for t in range(21):
        assert put(store, "world", "base", t * S, (float(t), 0.0, 0.0))
    assert_allclose(buf.lookup("world", "base", 9 * S).translation, (9, 0, 0), atol=ATOL)
    with pytest.raises(shmtf.ExtrapolationException) as info:
        buf.lookup("world", "base", 9 * S - 1)
    # 9 s - 1 ns prints as 9.000000 with tf2's six decimals.
    assert str(info.value) == (
        "Lookup would require extrapolation into the past.  Requested time 9.000000 but the "
        "earliest data is at time 9.000000, when looking up transform from frame [base] to "
        "frame [world]"
    )


def test_static_lookup_returns_the_requested_time_as_stamp(shm):
    store, buf = shm
    assert put(store, "world", "map", 5 * S, (1.0, 2.0, 3.0), static=True)
    for t in (1, 123 * S + 7, 10**18):
        got = buf.lookup("world", "map", t)
        assert got.stamp_ns == t
        assert_allclose(got.translation, (1, 2, 3), atol=ATOL)


def test_static_frame_counts_as_stamp_zero_for_latest_common_time(shm):
    store, buf = shm
    assert put(store, "world", "map", 50 * S, (1.0, 0.0, 0.0), static=True)
    assert put(store, "map", "base", 3 * S, (0.0, 1.0, 0.0))
    assert put(store, "map", "base", 4 * S, (0.0, 2.0, 0.0))
    got = buf.lookup("world", "base", 0)
    assert got.stamp_ns == 4 * S
    assert_allclose(got.translation, (1, 2, 0), atol=ATOL)


def test_chain_of_static_frames_at_time_zero_has_stamp_zero(shm):
    store, buf = shm
    assert put(store, "world", "a", 5 * S, (1.0, 0.0, 0.0), static=True)
    assert put(store, "a", "b", 6 * S, (0.0, 1.0, 0.0), static=True)
    got = buf.lookup("world", "b", 0)
    assert got.stamp_ns == 0
    assert_allclose(got.translation, (1, 1, 0), atol=ATOL)


def test_time_zero_is_the_minimum_newest_stamp_over_both_branches(shm):
    store, buf = shm
    for t in (1, 2, 3):
        assert put(store, "world", "a", t * S, (float(t), 0.0, 0.0))
    for t in (1, 2):
        assert put(store, "world", "b", t * S, (0.0, float(t), 0.0))
    got = buf.lookup("a", "b", 0)
    assert got.stamp_ns == 2 * S
    assert_allclose(got.translation, (-2, 2, 0), atol=ATOL)


def test_time_zero_ignores_frames_above_the_common_parent(shm):
    store, buf = shm
    for t in (0, 5):
        assert put(store, "root", "mid", t * S)
    for t in (0, 10, 20):
        assert put(store, "mid", "a", t * S, (float(t), 0.0, 0.0))
    for t in (10, 15):
        assert put(store, "mid", "b", t * S, (0.0, float(t), 0.0))
    assert buf.lookup("a", "b", 0).stamp_ns == 15 * S  # "mid" (newest 5 s) is not on the path
    assert buf.lookup("root", "a", 0).stamp_ns == 5 * S


def test_time_zero_when_target_is_the_direct_parent(shm):
    store, buf = shm
    for t in (1, 2):
        assert put(store, "world", "base", t * S, (float(t), 0.0, 0.0))
    assert buf.lookup("world", "base", 0).stamp_ns == 2 * S
    assert buf.lookup("base", "world", 0).stamp_ns == 2 * S


def test_each_sample_records_its_parent(shm):
    store, buf = shm
    assert put(store, "world", "odom", 0, (100.0, 0.0, 0.0), static=True)
    assert put(store, "world", "map", 0, (0.0, 100.0, 0.0), static=True)
    assert put(store, "odom", "base", 1 * S, (1.0, 0.0, 0.0))
    assert put(store, "map", "base", 3 * S, (3.0, 0.0, 0.0))
    assert_allclose(buf.lookup("world", "base", 1 * S).translation, (101, 0, 0), atol=ATOL)
    assert_allclose(buf.lookup("world", "base", 3 * S).translation, (3, 100, 0), atol=ATOL)


def test_no_interpolation_across_a_parent_change_uses_the_older_sample(shm):
    store, buf = shm
    assert put(store, "world", "odom", 0, (100.0, 0.0, 0.0), static=True)
    assert put(store, "world", "map", 0, (0.0, 100.0, 0.0), static=True)
    assert put(store, "odom", "base", 1 * S, (1.0, 0.0, 0.0))
    assert put(store, "map", "base", 3 * S, (3.0, 0.0, 0.0))
    got = buf.lookup("world", "base", 2 * S)
    assert_allclose(got.translation, (101, 0, 0), atol=ATOL)  # odom -> base at 1 s, unchanged
    assert got.stamp_ns == 2 * S


def test_switching_dynamic_to_static_drops_history(shm):
    store, buf = shm
    for t in (1, 2):
        assert put(store, "world", "base", t * S, (float(t), 0.0, 0.0))
    assert put(store, "world", "base", 7 * S, (7.0, 0.0, 0.0), static=True)
    for t in (1 * S, 2 * S, 99 * S):
        assert_allclose(buf.lookup("world", "base", t).translation, (7, 0, 0), atol=ATOL)
    assert buf.lookup("world", "base", 0).stamp_ns == 0


def test_switching_static_to_dynamic_drops_history(shm):
    store, buf = shm
    assert put(store, "world", "base", 0, (7.0, 0.0, 0.0), static=True)
    assert put(store, "world", "base", 5 * S, (5.0, 0.0, 0.0))
    assert_allclose(buf.lookup("world", "base", 5 * S).translation, (5, 0, 0), atol=ATOL)
    with pytest.raises(shmtf.ExtrapolationException) as info:
        buf.lookup("world", "base", 4 * S)
    assert str(info.value).startswith(
        "Lookup would require extrapolation at time 4.000000, but only time 5.000000 is in the "
        "buffer"
    )


def test_clear_drops_dynamic_history_and_keeps_static(shm):
    store, buf = shm
    assert put(store, "world", "map", 0, (1.0, 0.0, 0.0), static=True)
    assert put(store, "map", "base", 1 * S, (0.0, 1.0, 0.0))
    clears = store.counters()["clears"]
    store.clear()
    assert store.counters()["clears"] == clears + 1
    assert_allclose(buf.lookup("world", "map", 3 * S).translation, (1, 0, 0), atol=ATOL)
    with pytest.raises(shmtf.ExtrapolationException):
        buf.lookup("map", "base", 1 * S)
    assert put(store, "map", "base", 2 * S, (0.0, 2.0, 0.0))
    assert_allclose(buf.lookup("world", "base", 0).translation, (1, 2, 0), atol=ATOL)


def test_clear_accepts_data_older_than_the_cleared_history(shm):
    store, buf = shm
    assert put(store, "world", "base", 100 * S, (1.0, 0.0, 0.0))
    store.clear()
    assert put(store, "world", "base", 1 * S, (2.0, 0.0, 0.0))  # no TF_OLD_DATA after clear
    assert_allclose(buf.lookup("world", "base", 1 * S).translation, (2, 0, 0), atol=ATOL)


# ---------------------------------------------------------------------------------------------
# What set_transform rejects


@pytest.mark.parametrize(
    ("parent", "child", "tags"),
    [
        ("a", "a", ["TF_SELF_TRANSFORM"]),
        ("/a", "a", ["TF_SELF_TRANSFORM"]),
        ("world", "", ["TF_NO_CHILD_FRAME_ID"]),
        ("world", "/", ["TF_NO_CHILD_FRAME_ID"]),
        ("", "base", ["TF_NO_FRAME_ID"]),
        ("", "", ["TF_SELF_TRANSFORM", "TF_NO_CHILD_FRAME_ID", "TF_NO_FRAME_ID"]),
    ],
)
def test_bad_frame_ids_are_rejected_with_their_tags(shm, caplog, parent, child, tags):
    """tf2 logs every check that fails; the first one (in tf2's order) is counted."""
    store, _ = shm
    before = store.counters()
    with caplog.at_level(logging.DEBUG):
        assert put(store, parent, child, 1 * S) is False
    after = store.counters()
    assert after[tags[0]] == before[tags[0]] + 1
    assert after["stored"] == before["stored"]
    for tag in tags:
        assert tag in caplog.text, tag


def test_leading_slash_is_stripped_on_set_transform(shm):
    store, buf = shm
    assert put(store, "/world", "/base", 1 * S, (1.0, 0.0, 0.0))
    assert_allclose(buf.lookup("world", "base", 1 * S).translation, (1, 0, 0), atol=ATOL)
    assert buf.all_frames_as_string() == "Frame base exists with parent world.\n"


@pytest.mark.parametrize("index", [0, 1, 2])
def test_nan_translation_is_rejected_as_tf_nan_input(shm, index):
    store, buf = shm
    xyz = [0.0, 0.0, 0.0]
    xyz[index] = math.nan
    before = store.counters()
    assert put(store, "world", "base", 1 * S, tuple(xyz)) is False
    after = store.counters()
    assert after["TF_NAN_INPUT"] == before["TF_NAN_INPUT"] + 1
    assert after["TF_DENORMALIZED_QUATERNION"] == before["TF_DENORMALIZED_QUATERNION"]
    with pytest.raises(shmtf.LookupException):
        buf.lookup("world", "base", 1 * S)


@pytest.mark.parametrize("index", [0, 1, 2, 3])
def test_nan_rotation_is_rejected_as_nan_input_and_denormalized(shm, caplog, index):
    """|NaN - 1| < 0.01 is false, so tf2 logs TF_DENORMALIZED_QUATERNION too."""
    store, _ = shm
    q = [0.0, 0.0, 0.0, 1.0]
    q[index] = math.nan
    before = store.counters()
    with caplog.at_level(logging.DEBUG):
        assert put(store, "world", "base", 1 * S, q=tuple(q)) is False
    after = store.counters()
    assert after["TF_NAN_INPUT"] == before["TF_NAN_INPUT"] + 1
    assert "TF_NAN_INPUT" in caplog.text
    assert "TF_DENORMALIZED_QUATERNION" in caplog.text


def test_rejected_transform_allocates_no_frame(shm):
    store, buf = shm
    assert put(store, "world", "base", 1 * S, (math.nan, 0.0, 0.0)) is False
    with pytest.raises(shmtf.LookupException) as info:
        buf.lookup("world", "base", 0)
    assert str(info.value) == (
        '"world" passed to lookupTransform argument target_frame does not exist. '
    )


def test_old_data_rejection_still_allocates_the_parent_frame(shm):
    """From tf2's source: frame ids are allocated before insertData can refuse old data."""
    store, buf = shm
    assert put(store, "world", "base", 100 * S, (1.0, 0.0, 0.0))
    assert put(store, "elsewhere", "base", 1 * S, (2.0, 0.0, 0.0)) is False  # TF_OLD_DATA
    with pytest.raises(shmtf.ConnectivityException) as info:
        buf.lookup("elsewhere", "base", 0)
    assert str(info.value) == (
        "Could not find a connection between 'elsewhere' and 'base' because they are not part of "
        "the same tree.Tf has two or more unconnected trees."
    )


def test_frame_ids_are_allocated_child_first_then_parent(shm):
    """allFramesAsString lists frames in id order: 'b' (child, id 1) before 'a' (parent, id 2)."""
    store, buf = shm
    assert put(store, "a", "b", 1 * S)
    assert put(store, "x", "a", 1 * S)
    assert buf.all_frames_as_string() == (
        "Frame b exists with parent a.\nFrame a exists with parent x.\n"
    )


def test_float_stamp_is_refused_by_set_transform(shm):
    store, _ = shm
    with pytest.raises(TypeError):
        store.set_transform(
            "world", "base", 1.5, (0.0, 0.0, 0.0), IDENTITY, static=False, authority="t"
        )


def test_accepted_sample_is_counted_as_stored(shm):
    store, _ = shm
    before = store.counters()["stored"]
    assert put(store, "world", "base", 1 * S)
    assert put(store, "world", "base", 2 * S)
    assert store.counters()["stored"] == before + 2


# ---------------------------------------------------------------------------------------------
# Lookups


def test_same_source_and_target_is_identity_even_for_unknown_frame(shm):
    _, buf = shm
    for name in ("nope", "", "/slash"):
        got = buf.lookup(name, name, 5 * S)
        assert_allclose(got.translation, (0, 0, 0), atol=0)
        assert_allclose(got.rotation, (0, 0, 0, 1), atol=0)
        assert got.stamp_ns == 5 * S
    assert buf.lookup("nope", "nope", 0).stamp_ns == 0


def test_identity_lookup_at_time_zero_has_the_frames_latest_stamp(shm):
    store, buf = shm
    assert put(store, "world", "base", 4 * S)
    assert put(store, "world", "map", 9 * S, static=True)
    assert buf.lookup("base", "base", 0).stamp_ns == 4 * S
    assert buf.lookup("map", "map", 0).stamp_ns == 0
    assert buf.lookup("world", "world", 0).stamp_ns == 0  # parent only: no cache


def test_frame_known_only_as_parent_exists(shm):
    store, buf = shm
    assert put(store, "world", "base", 1 * S)
    assert put(store, "island", "rock", 1 * S)
    with pytest.raises(shmtf.ConnectivityException):
        buf.lookup("world", "island", 0)


def test_lookup_maps_source_points_into_target(shm):
    store, buf = shm
    assert put(store, "world", "base", 1 * S, (1.0, 2.0, 0.0), yaw(math.pi / 2))
    got = buf.lookup("world", "base", 1 * S)
    assert got.frame_id == "world"
    assert got.child_frame_id == "base"
    m = got.as_matrix()
    assert m.shape == (4, 4)
    assert_allclose(m @ np.array([1.0, 0.0, 0.0, 1.0]), (1, 3, 0, 1), atol=ATOL)
    inv = buf.lookup("base", "world", 1 * S)
    assert_allclose(inv.translation, (-2, 1, 0), atol=ATOL)
    same_rotation(inv.rotation, yaw(-math.pi / 2))


def test_lookup_composes_chains_and_siblings(shm):
    store, buf = shm
    assert put(store, "world", "a", 0, (1.0, 0.0, 0.0), static=True)
    assert put(store, "a", "b", 0, (0.0, 1.0, 0.0), yaw(math.pi / 2), static=True)
    assert put(store, "world", "c", 0, (0.0, 0.0, 5.0), static=True)
    got = buf.lookup("world", "b", 0)
    assert_allclose(got.translation, (1, 1, 0), atol=ATOL)
    same_rotation(got.rotation, yaw(math.pi / 2))
    assert_allclose(buf.lookup("b", "c", 0).translation, (-1, 1, 5), atol=ATOL)
    assert_allclose(buf.lookup("c", "b", 0).translation, (1, 1, -5), atol=ATOL)


def test_translation_interpolates_linearly(shm):
    store, buf = shm
    assert put(store, "world", "base", 1 * S, (1.0, 0.0, -4.0))
    assert put(store, "world", "base", 3 * S, (3.0, 2.0, 0.0))
    assert_allclose(buf.lookup("world", "base", 2 * S).translation, (2, 1, -2), atol=ATOL)
    assert_allclose(buf.lookup("world", "base", S + S // 2).translation, (1.5, 0.5, -3), atol=ATOL)


def test_rotation_slerps_along_the_shortest_arc(shm):
    store, buf = shm
    assert put(store, "world", "base", 1 * S, q=yaw(0.0))
    # 100 degrees, given with the sign that points the "long way": slerp must still go 0 -> 100.
    q = yaw(math.radians(100.0))
    assert put(store, "world", "base", 3 * S, q=tuple(-v for v in q))
    same_rotation(buf.lookup("world", "base", 2 * S).rotation, yaw(math.radians(50.0)))
    same_rotation(buf.lookup("world", "base", S + S // 2).rotation, yaw(math.radians(25.0)))


def test_slerp_is_accurate_to_rounding_at_every_angle_between_samples(shm):
    """tf2 slerps with libm's acos and sin; shmtf uses its own series for the narrow angles
    between neighbouring samples (tfmath.h) and libm beyond. Either way the interpolated
    rotation must be the exact one to within a few ulps: rotating by phi about one axis and
    interpolating at ratio r is rotating by r * phi."""
    store, buf = shm
    axis = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])

    def about_axis(angle: float) -> tuple[float, ...]:
        return (*(axis * math.sin(angle / 2)), math.cos(angle / 2))

    worst = 0.0
    for i, phi in enumerate(np.geomspace(1e-6, 3.0, 48)):
        child = f"f{i}"
        assert put(store, "world", child, 1 * S, q=about_axis(0.0))
        assert put(store, "world", child, 2 * S, q=about_axis(float(phi)))
        for r in (0.1, 0.37, 0.5, 0.9):
            got = np.asarray(buf.lookup("world", child, S + int(r * S)).rotation)
            worst = max(worst, float(np.max(np.abs(got - about_axis(r * float(phi))))))
    assert worst <= 4.5e-16, worst  # two ulps of 1


def test_returned_rotation_has_tf2s_matrix_round_trip_sign(shm):
    """From tf2's source: the returned quaternion is read back from a rotation matrix, so its
    sign is tf2's (w > 0 when the trace is positive), not the sign that was written."""
    store, buf = shm
    assert put(store, "world", "flip", 0, q=(0.0, 0.0, 0.0, -1.0), static=True)
    assert_allclose(buf.lookup("world", "flip", 0).rotation, (0, 0, 0, 1), atol=ATOL)
    q = yaw(math.radians(30.0))
    assert put(store, "world", "small", 0, q=tuple(-v for v in q), static=True)
    assert_allclose(buf.lookup("world", "small", 0).rotation, q, atol=ATOL)
    q = yaw(math.radians(200.0))  # trace < 0: sign from the largest diagonal element (z > 0)
    assert put(store, "world", "big", 0, q=tuple(-v for v in q), static=True)
    assert_allclose(buf.lookup("world", "big", 0).rotation, q, atol=ATOL)


def test_float_time_is_refused_with_type_error(shm):
    store, buf = shm
    assert put(store, "world", "base", 1 * S)
    with pytest.raises(TypeError):
        buf.lookup("world", "base", 1.0)
    with pytest.raises(TypeError):
        buf.lookup("world", "base", 1e9)


def test_lookup_full_goes_from_source_time_to_fixed_frame_to_target_time(shm):
    store, buf = shm
    assert put(store, "odom", "base", 1 * S, (1.0, 0.0, 0.0))
    assert put(store, "odom", "base", 2 * S, (3.0, 0.0, 0.0), yaw(math.pi / 2))
    got = buf.lookup_full("base", 2 * S, "base", 1 * S, "odom")
    # base@1 origin = odom (1,0,0); in base@2: R^T((1,0,0) - (3,0,0)) = (0, 2, 0)
    assert_allclose(got.translation, (0, 2, 0), atol=ATOL)
    same_rotation(got.rotation, yaw(-math.pi / 2))
    assert got.stamp_ns == 2 * S
    assert got.frame_id == "base"
    assert got.child_frame_id == "base"


def test_lookup_full_with_time_zero_uses_each_leg_latest_time(shm):
    store, buf = shm
    for t in (1, 2):
        assert put(store, "odom", "base", t * S, (float(t), 0.0, 0.0))
    for t in (1, 5):
        assert put(store, "odom", "arm", t * S, (0.0, float(t), 0.0))
    got = buf.lookup_full("arm", 0, "base", 0, "odom")
    assert_allclose(got.translation, (2, -5, 0), atol=ATOL)
    assert got.stamp_ns == 5 * S


def test_lookup_full_identity_leg_at_time_zero_has_the_frames_latest_stamp(shm):
    """Each leg is a lookupTransform; an identity leg at time 0 stamps the frame's latest data."""
    store, buf = shm
    for t in (1, 4):
        assert put(store, "odom", "base", t * S, (float(t), 0.0, 0.0))
    got = buf.lookup_full("base", 0, "odom", 0, "base")
    assert got.stamp_ns == 4 * S
    assert_allclose(got.translation, (-4, 0, 0), atol=ATOL)


def test_chain_of_1000_edges_works_and_1001_edges_is_reported_as_a_loop():
    with open_store_and_buffer(max_frames=1100, ring_capacity=2048) as (store, buf):
        for i in range(1, 1002):
            assert put(store, f"f{i - 1}", f"f{i}", 0, (1.0, 0.0, 0.0), static=True), i
        assert_allclose(buf.lookup("f0", "f1000", 0).translation, (1000, 0, 0), atol=1e-9)
        with pytest.raises(shmtf.LookupException) as info:
            buf.lookup("f0", "f1001", 0)
        frames = "".join(f"Frame f{i} exists with parent f{i - 1}.\n" for i in range(1, 1002))
        assert str(info.value).startswith(
            "The tf tree is invalid because it contains a loop.\n" + frames
        )


# ---------------------------------------------------------------------------------------------
# tf2 0.36.4's storage rules (format v2): rotations through tf2's matrix, exact-copy duplicates,
# several samples at one stamp. Numbers marked "real tf2" were read from a build of tf2 0.36.4.

EPOCH = 1_700_000_000 * S  # stamps as real robots send them
BASES = pytest.mark.parametrize("base", [0, EPOCH], ids=["small", "epoch"])


def xs(transform) -> float:
    return float(transform.translation[0])


def test_rotation_is_stored_as_tf2_reads_it_back_so_an_inverse_is_exact(shm):
    """real tf2: f0->f1 t=(1,0,0) q=(0,0,0,1.004); f1->f0 is exactly (-1,0,0), not -1.00802."""
    store, buf = shm
    assert put(store, "f0", "f1", S, (1.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.004))
    t = buf.lookup("f1", "f0", S)
    assert list(t.translation) == [-1.0, 0.0, 0.0]
    assert list(t.rotation) == [0.0, 0.0, 0.0, 1.0]
    assert buf._reader.samples("f1")[0][3] == (0.0, 0.0, 0.0, 1.0)


def test_off_norm_rotation_is_normalised_before_it_is_composed(shm):
    """real tf2: q=(0.1,0.2,0.3,0.93) (|q|^2 = 0.9049) is accepted; these are tf2's numbers."""
    store, buf = shm
    assert put(store, "f0", "f1", S, (1.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.004))
    assert put(store, "f0", "f2", S, (1.0, 2.0, 3.0), (0.1, 0.2, 0.3, 0.93))
    q = [-0.09975589671416263, -0.19951179342832528, -0.299267690142488, 0.927729839441713]
    t = buf.lookup("f2", "f0", S)
    assert_allclose(t.translation, [-1.0, -2.0, -3.0], atol=1e-15, rtol=0)
    assert_allclose(t.rotation, q, atol=1e-16, rtol=0)
    t = buf.lookup("f2", "f1", S)
    want = [-0.258732212160414, -2.515474176534979, -2.570106478256543]
    assert_allclose(t.translation, want, atol=2e-15, rtol=0)
    assert_allclose(t.rotation, q, atol=1e-16, rtol=0)


@pytest.mark.parametrize("q", [(0.0, 0.0, 0.0, 2.0), (0.0, 0.0, 0.0, 1.2), (0.5, 0.5, 0.5, 0.51)])
def test_finite_non_zero_quaternion_far_from_unit_is_accepted_normalised(shm, q):
    """real tf2: (0,0,0,1.2) is stored as (0,0,0,1): the norm check sees the read-back one."""
    store, buf = shm
    assert put(store, "world", "base", 1 * S, (1.0, 0.0, 0.0), q)
    n = np.asarray(q) / np.linalg.norm(q)
    same_rotation(buf.lookup("world", "base", 1 * S).rotation, n, atol=1e-15)
    assert store.counters()["TF_DENORMALIZED_QUATERNION"] == 0


def test_zero_quaternion_gets_both_nan_input_and_denormalized_tags(shm, caplog):
    """tf2: 2/|q|^2 is infinite, the matrix NaN, so both checks fail (real tf2: frame not made)."""
    store, buf = shm
    with caplog.at_level(logging.DEBUG):
        assert put(store, "world", "base", 1 * S, q=(0.0, 0.0, 0.0, 0.0)) is False
    assert "TF_NAN_INPUT" in caplog.text and "TF_DENORMALIZED_QUATERNION" in caplog.text
    assert store.counters()["TF_NAN_INPUT"] == 1  # counted under the first tag
    assert buf.can_transform("world", "base", 1 * S) is False


def test_infinite_quaternion_reads_back_as_nan_and_is_rejected(shm):
    """real tf2: (inf,0,0,1) is refused (inf * 0 in the matrix is NaN)."""
    store, _ = shm
    assert put(store, "world", "base", 1 * S, q=(math.inf, 0.0, 0.0, 1.0)) is False
    assert store.counters()["TF_NAN_INPUT"] == 1


def test_quaternion_whose_squared_norm_overflows_is_the_identity(shm):
    """real tf2: (1e200,0,0,1e200): |q|^2 overflows, 2/|q|^2 is 0, the matrix the identity."""
    store, buf = shm
    assert put(store, "world", "base", 1 * S, (1.0, 0.0, 0.0), (1e200, 0.0, 0.0, 1e200))
    t = buf.lookup("world", "base", 1 * S)
    assert list(t.translation) == [1.0, 0.0, 0.0] and list(t.rotation) == [0.0, 0.0, 0.0, 1.0]


def test_exact_copy_is_dropped_counted_and_reported_as_success(shm):
    """tf2 insertData: an exact copy is not inserted, and setTransform still returns true."""
    store, buf = shm
    assert put(store, "world", "base", 1 * S, (1.0, 0.0, 0.0))
    assert put(store, "world", "base", 2 * S, (2.0, 0.0, 0.0))
    assert put(store, "world", "base", 1 * S, (1.0, 0.0, 0.0)) is True
    assert store.counters()["TF_DUPLICATE"] == 1 and store.counters()["stored"] == 2
    assert len(buf._reader.samples("base")) == 2


def test_exact_copy_is_judged_after_the_rotation_round_trip(shm):
    """(0,0,0,1.004) and (0,0,0,1) read back alike, so the second is an exact copy of the first."""
    store, buf = shm
    assert put(store, "world", "base", 1 * S, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.004))
    assert put(store, "world", "base", 1 * S, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0))
    assert store.counters()["TF_DUPLICATE"] == 1
    assert put(store, "world", "base", 1 * S, (-0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0))  # == 0.0
    assert store.counters()["TF_DUPLICATE"] == 2 and len(buf._reader.samples("base")) == 1


def test_sample_differing_only_in_its_parent_is_not_a_copy(shm):
    store, buf = shm
    assert put(store, "world", "base", 1 * S, (1.0, 0.0, 0.0))
    assert put(store, "odom", "base", 1 * S, (1.0, 0.0, 0.0))
    assert store.counters()["TF_DUPLICATE"] == 0
    assert [s[1] for s in buf._reader.samples("base")] == ["world", "odom"]


@BASES
def test_samples_at_an_existing_stamp_are_kept_and_looked_up_as_tf2(shm, base):
    """real tf2: the answers at, around and between shared stamps, and at time 0."""
    store, buf = shm
    for stamp, x in ((1, 1.0), (2, 2.0), (1, 7.0), (2, 5.0), (2, 2.0), (3, 3.0), (2, 9.0)):
        assert put(store, "w", "c", base + stamp * S, (x, 0.0, 0.0))
    assert store.counters()["TF_DUPLICATE"] == 1  # the second (2 s, 2.0)
    assert [s[2][0] for s in buf._reader.samples("c")] == [1.0, 7.0, 2.0, 5.0, 9.0, 3.0]
    expect = {S: 1.0, S + S // 2: 4.5, 2 * S: 9.0, 2 * S + S // 2: 6.0, 3 * S: 3.0}
    for dt, x in expect.items():
        t = buf.lookup("w", "c", base + dt)
        assert (xs(t), t.stamp_ns) == (x, base + dt), dt
    t = buf.lookup("w", "c", 0)
    assert (xs(t), t.stamp_ns) == (3.0, base + 3 * S)


@BASES
def test_several_samples_at_the_newest_stamp_answer_with_the_latest_insert(shm, base):
    """real tf2: at the newest stamp and at time 0, the most recent insert there."""
    store, buf = shm
    assert put(store, "w", "c", base + S, (1.0, 0.0, 0.0))
    assert put(store, "w", "c", base + S, (4.0, 0.0, 0.0))
    assert xs(buf.lookup("w", "c", base + S)) == 4.0
    t = buf.lookup("w", "c", 0)
    assert (xs(t), t.stamp_ns) == (4.0, base + S)


def test_lookup_at_a_shared_oldest_stamp_takes_the_first_insert_there(shm):
    """tf2 findClosest: the oldest stamp returns the list's last element, the first inserted."""
    store, buf = shm
    for x in (1.0, 2.0, 3.0):
        assert put(store, "w", "c", S, (x, 0.0, 0.0))
    assert put(store, "w", "c", 2 * S, (10.0, 0.0, 0.0))
    assert xs(buf.lookup("w", "c", S + S // 2)) == 6.5  # (3 + 10) / 2: the last at 1 s
    assert xs(buf.lookup("w", "c", S)) == 1.0  # again after a cached bracket starting at 1 s
    assert xs(buf.lookup("w", "c", S + S // 4)) == 4.75


def test_rotation_at_an_inner_shared_stamp_comes_from_the_latest_insert(shm):
    """real tf2: yaw 1 then yaw 0.5 at 2 s; at 2 s and around it the 0.5 one is used."""
    store, buf = shm
    assert put(store, "w", "r", 1 * S)
    assert put(store, "w", "r", 2 * S, q=(0.0, 0.0, math.sin(0.5), math.cos(0.5)))
    assert put(store, "w", "r", 2 * S, q=(0.0, 0.0, math.sin(0.25), math.cos(0.25)))
    assert put(store, "w", "r", 3 * S, q=(0.0, 0.0, math.sin(0.75), math.cos(0.75)))
    real = {
        S + S // 2: [0.0, 0.0, 0.24740395925452285, 0.9689124217106448],
        2 * S: [0.0, 0.0, 0.2474039592545229, 0.9689124217106448],
        2 * S + S // 2: [0.0, 0.0, 0.47942553860420295, 0.8775825618903728],
    }
    for stamp, q in real.items():
        assert_allclose(buf.lookup("w", "r", stamp).rotation, q, atol=2e-16, rtol=0)


def test_same_stamp_sample_with_another_parent_decides_the_bracket(shm):
    """real tf2: the latest insert at 1 s has parent v, so 1.5 s is not interpolated and walks v."""
    store, buf = shm
    assert put(store, "w", "c", 1 * S, (1.0, 0.0, 0.0))
    assert put(store, "v", "c", 1 * S, (1.0, 0.0, 0.0))
    assert put(store, "w", "v", 0, (10.0, 0.0, 0.0))
    assert put(store, "w", "c", 2 * S, (2.0, 0.0, 0.0))
    assert xs(buf.lookup("w", "c", 1 * S)) == 1.0
    with pytest.raises(shmtf.ExtrapolationException) as info:
        buf.lookup("w", "c", S + S // 2)
    assert str(info.value) == (
        "Lookup would require extrapolation at time 1.500000, but only time 0.000000 is in the "
        "buffer, when looking up transform from frame [c] to frame [w]"
    )
    assert xs(buf.lookup("w", "c", 0)) == 2.0


def test_pruning_and_old_data_at_epoch_scale_stamps(shm):
    """real tf2: 1 Hz for 20 s keeps 9 s; a too-old sample still prunes first (9 s goes)."""
    store, buf = shm
    for i in range(21):
        assert put(store, "w", "p", EPOCH + i * S, (float(i), 0.0, 0.0))
    assert xs(buf.lookup("w", "p", EPOCH + 9 * S)) == 9.0
    with pytest.raises(
        shmtf.ExtrapolationException, match=r"earliest data is at time 1700000009\.0"
    ):
        buf.lookup("w", "p", EPOCH + 9 * S - 1)
    assert put(store, "w", "p", EPOCH + 10 * S - 1, (99.0, 0.0, 0.0)) is False
    assert store.counters()["TF_OLD_DATA"] == 1
    assert put(store, "w", "p", EPOCH + 10 * S, (98.0, 0.0, 0.0))  # kept beside the 10 s sample
    assert xs(buf.lookup("w", "p", EPOCH + 10 * S)) == 10.0  # the oldest stamp: the first there
    with pytest.raises(
        shmtf.ExtrapolationException, match=r"earliest data is at time 1700000010\.0"
    ):
        buf.lookup("w", "p", EPOCH + 10 * S - 1)


def test_full_ring_drops_its_oldest_sample_and_counts_it(shm_small_ring):
    store, buf = shm_small_ring
    for i in range(5):
        assert put(store, "w", "c", i * S, (float(i), 0.0, 0.0))
    assert store.counters()["overwritten"] == 1
    assert [s[0] for s in buf._reader.samples("c")] == [S, 2 * S, 3 * S, 4 * S]
    assert put(store, "w", "c", S // 2, (9.0, 0.0, 0.0)) is False  # older than a full ring
    assert store.counters()["overwritten"] == 2


@pytest.fixture
def shm_small_ring():
    with open_store_and_buffer(ring_capacity=4) as pair:
        yield pair


def lookup_many_both_ways(buf, target, source, stamps):
    """(batch rows, per-stamp rows, whether the batch kernel answered)."""
    stamps = np.asarray(stamps, dtype=np.int64)
    out_t, out_q = np.empty((len(stamps), 3)), np.empty((len(stamps), 4))
    batched = buf._reader.lookup_many(target, source, stamps, out_t, out_q)
    one_t = np.array([buf.lookup(target, source, int(s)).translation for s in stamps])
    one_q = np.array([buf.lookup(target, source, int(s)).rotation for s in stamps])
    return (out_t, out_q), (one_t, one_q), batched


@BASES
@pytest.mark.parametrize("sorted_stamps", [True, False], ids=["sweep", "shuffled"])
def test_batch_over_shared_stamps_is_the_single_lookup_bit_for_bit(base, sorted_stamps):
    """The kernel takes spans with shared stamps itself (no per-stamp fallback), exactly."""
    with open_store_and_buffer(cache_time_ns=60 * S) as (store, buf):
        _check_batch_over_shared_stamps(store, buf, base, sorted_stamps)


def _check_batch_over_shared_stamps(store, buf, base, sorted_stamps):
    base += S  # a stamp 0 in a batch would mean "latest" (and take the per-stamp path)
    rng = np.random.default_rng(7)
    for k in range(12):
        for j in range(1 + k % 3):  # 1, 2 or 3 samples per stamp, the oldest stamp shared too
            yaw_ = 0.05 * k + 0.01 * j
            x = (float(k), float(j), 0.5 * k)
            q = (0.0, 0.0, math.sin(yaw_ / 2), math.cos(yaw_ / 2) * (1.0 + 0.003 * j))
            assert put(store, "w", "c", base + k * S, x, q)
        assert put(store, "c", "d", base + k * S, (0.0, 1.0, 0.0), q=yaw(0.1 * k))
    assert put(store, "w", "c", base, (-5.0, 0.0, 0.0))  # the oldest stamp now holds three
    stamps = base + np.array(
        [
            0,
            0,
            S // 2,
            S,
            S,
            2 * S,
            2 * S + 1,
            5 * S + S // 3,
            11 * S,
            11 * S,
            10 * S + 7,
            *rng.integers(0, 11 * S, 40),
        ],
        dtype=np.int64,
    )
    stamps = np.sort(stamps) if sorted_stamps else rng.permutation(stamps)
    (bt, bq), (ot, oq), batched = lookup_many_both_ways(buf, "w", "d", stamps)
    assert batched, "the batch kernel must answer spans with shared stamps itself"
    assert np.array_equal(bt, ot) and np.array_equal(bq, oq)
    assert ot[list(stamps).index(base)][0] != bt[list(stamps).index(base + S // 2)][0]


def test_authority_change_keeps_the_other_authority_and_counts_changes(shm):
    """Format v2: a frame written by two publishers shows both, and how often it changed hands."""
    store, buf = shm
    assert store.set_transform("w", "c", 21 * S, (0, 0, 0), IDENTITY, authority="alice")
    assert store.set_transform("w", "c", 22 * S, (0, 0, 0), IDENTITY, authority="alice")
    info = next(f for f in buf._reader.frames() if f["name"] == "c")
    assert (info["authority"], info["other_authority"], info["authority_changes"]) == (
        "alice",
        "",
        0,
    )
    assert store.set_transform("w", "c", 23 * S, (0, 0, 0), IDENTITY, authority="bob")
    assert store.set_transform("w", "c", 23 * S, (0, 0, 0), IDENTITY, authority="alice")  # a copy
    info = next(f for f in buf._reader.frames() if f["name"] == "c")
    assert (info["authority"], info["other_authority"], info["authority_changes"]) == (
        "alice",
        "bob",
        2,
    )
    assert buf._reader.header()["authority_changes"] == 2
    assert (
        store.set_transform("w", "c", 5 * S, (0, 0, 0), IDENTITY, authority="bob") is False
    )  # old
    assert buf._reader.header()["authority_changes"] == 2


def test_notify_word_grows_after_every_change_and_clear_only(shm):
    """Format v2: H_NOTIFY is raised after each store call that wrote a frame, and on clear."""
    store, buf = shm
    n0 = buf._reader.header()["notify"]
    assert put(store, "w", "c", 1 * S)
    n1 = buf._reader.header()["notify"]
    assert n1 == n0 + 1
    assert put(store, "w", "w", 1 * S) is False  # refused before any frame is written
    assert buf._reader.header()["notify"] == n1
    store.clear()
    assert buf._reader.header()["notify"] == n1 + 1
