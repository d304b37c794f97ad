"""tf2's storage and lookup rules (TF2-FACTS.md), one test per rule, against real shared memory.

Each test writes with ``TransformStore.set_transform`` and reads with ``Buffer``; expected values
are worked out by hand. Where a test pins a behaviour read from tf2's source that TF2-FACTS.md
does not state, its docstring says so.
"""

from __future__ import annotations

import logging
import math

import numpy as np
import pytest
from numpy.testing import assert_allclose
from store_support import S, open_store_and_buffer, unique_name

shmtf = pytest.importorskip("shmtf")
writer = pytest.importorskip("shmtf.writer")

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


def test_duplicate_stamp_is_dropped(shm):
    """TF2-FACTS.md: a second sample with an existing stamp is dropped, even with other values.

    (tf2's source since ros2/geometry2#636/#680 drops only exact copies; see the report.)
    """
    store, buf = shm
    assert put(store, "world", "base", 1 * S, (1.0, 0.0, 0.0))
    assert put(store, "world", "base", 2 * S, (2.0, 0.0, 0.0))
    before = store.counters()["TF_DUPLICATE"]
    put(store, "world", "base", 1 * S, (7.0, 0.0, 0.0))
    assert store.counters()["TF_DUPLICATE"] == before + 1
    assert_allclose(buf.lookup("world", "base", 1 * S).translation, (1, 0, 0), atol=ATOL)
    assert_allclose(buf.lookup("world", "base", S + S // 2).translation, (1.5, 0, 0), atol=ATOL)


def test_duplicate_stamp_set_transform_reports_success_like_tf2(shm):
    """tf2's insertData returns true for a dropped duplicate, so setTransform returns true."""
    store, _ = shm
    assert put(store, "world", "base", 1 * S, (1.0, 0.0, 0.0))
    assert put(store, "world", "base", 1 * S, (1.0, 0.0, 0.0)) is True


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


@pytest.mark.parametrize("q", [(0.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 2.0), (0.5, 0.5, 0.5, 0.51)])
def test_denormalized_quaternion_is_rejected(shm, q):
    """TF2-FACTS.md: |x²+y²+z²+w² - 1| >= 0.01 is rejected.

    (tf2's source checks the quaternion read back from the rotation matrix, which only a zero,
    infinite or NaN quaternion fails; see the report.)
    """
    store, buf = shm
    before = store.counters()["TF_DENORMALIZED_QUATERNION"]
    assert put(store, "world", "base", 1 * S, q=q) is False
    assert store.counters()["TF_DENORMALIZED_QUATERNION"] == before + 1
    with pytest.raises(shmtf.LookupException):
        buf.lookup("world", "base", 1 * S)


def test_quaternion_within_tolerance_is_accepted_and_returned_normalized(shm):
    """tf2 stores the rotation of a tf2::Transform, whose quaternion comes back normalised."""
    store, buf = shm
    assert put(store, "world", "base", 1 * S, q=(0.0, 0.0, 0.0, 1.004))
    assert_allclose(buf.lookup("world", "base", 1 * S).rotation, (0, 0, 0, 1), atol=ATOL)
    assert put(store, "world", "edge", 1 * S, q=(0.5, 0.5, 0.5, 0.5099))  # |n² - 1| = 0.009998
    q = np.array((0.5, 0.5, 0.5, 0.5099))
    assert_allclose(buf.lookup("world", "edge", 1 * S).rotation, q / np.linalg.norm(q), atol=ATOL)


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
