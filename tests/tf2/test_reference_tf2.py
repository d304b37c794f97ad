"""Self-tests of the tf2 reference model (tools/tf2check/reference.py) on hand-computed cases.

These run without shmtf: they check the oracle itself before it is used to judge shmtf.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import shmtf.tools.tf2check.reference as ref
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose

S = 1_000_000_000
IDENTITY = (0.0, 0.0, 0.0, 1.0)


def yaw(angle: float) -> tuple[float, float, float, float]:
    return (0.0, 0.0, math.sin(angle / 2), math.cos(angle / 2))


def test_reference_interpolates_translation_linearly_and_rotation_by_slerp():
    b = ref.ReferenceBufferCore()
    b.set_transform("world", "base", 1 * S, (1.0, 0.0, 0.0), IDENTITY)
    b.set_transform("world", "base", 3 * S, (3.0, 2.0, 0.0), yaw(math.pi / 2))
    t = b.lookup("world", "base", 2 * S)
    assert_allclose(t.translation, (2.0, 1.0, 0.0), atol=1e-12)
    assert_allclose(t.rotation, yaw(math.pi / 4), atol=1e-12)
    assert t.stamp_ns == 2 * S
    t = b.lookup("world", "base", 1 * S + S // 2)  # ratio 1/4
    assert_allclose(t.translation, (1.5, 0.5, 0.0), atol=1e-12)
    assert_allclose(t.rotation, yaw(math.pi / 8), atol=1e-12)


def test_reference_inverse_lookup_maps_target_points_back():
    b = ref.ReferenceBufferCore()
    b.set_transform("world", "base", 1 * S, (1.0, 2.0, 0.0), yaw(math.pi / 2))
    t = b.lookup("base", "world", 1 * S)
    # Inverse of (R=yaw 90, t=(1,2,0)) is R^T, -R^T t = -(2, -1, 0).
    assert_allclose(t.translation, (-2.0, 1.0, 0.0), atol=1e-12)
    assert_allclose(t.rotation, yaw(-math.pi / 2), atol=1e-12)


def test_reference_composes_a_chain_and_siblings():
    b = ref.ReferenceBufferCore()
    b.set_transform("world", "a", 0, (1.0, 0.0, 0.0), IDENTITY, static=True)
    b.set_transform("a", "b", 0, (0.0, 1.0, 0.0), yaw(math.pi / 2), static=True)
    b.set_transform("world", "c", 0, (0.0, 0.0, 5.0), IDENTITY, static=True)
    t = b.lookup("world", "b", 0)
    assert_allclose(t.translation, (1.0, 1.0, 0.0), atol=1e-12)
    assert_allclose(t.rotation, yaw(math.pi / 2), atol=1e-12)
    t = b.lookup("c", "b", 0)
    assert_allclose(t.translation, (1.0, 1.0, -5.0), atol=1e-12)
    t = b.lookup("b", "c", 0)
    # point (0,0,0) of c is world (0,0,5) = a (-1,0,5) = b: R^T((-1,0,5)-(0,1,0)) = (-1, 1, 5)
    assert_allclose(t.translation, (-1.0, 1.0, 5.0), atol=1e-12)
    assert t.stamp_ns == 0


def test_reference_prunes_before_insert_so_1hz_0_to_20_keeps_9():
    b = ref.ReferenceBufferCore(10 * S)
    for i in range(21):
        assert b.set_transform("world", "base", i * S, (float(i), 0.0, 0.0), IDENTITY)
    cache = b.caches[b.ids["base"]]
    assert [s.stamp // S for s in cache.samples] == list(range(20, 8, -1))


def test_reference_rejects_old_data_strictly_older_than_window():
    b = ref.ReferenceBufferCore(10 * S)
    b.set_transform("world", "base", 20 * S, (0.0, 0.0, 0.0), IDENTITY)
    assert not b.set_transform("world", "base", 10 * S - 1, (0.0, 0.0, 0.0), IDENTITY)
    assert b.last_tags == ["TF_OLD_DATA"]
    assert b.set_transform("world", "base", 10 * S, (0.0, 0.0, 0.0), IDENTITY)


def test_reference_keeps_same_stamp_samples_and_drops_only_exact_copies():
    b = ref.ReferenceBufferCore()
    b.set_transform("world", "base", 1 * S, (1.0, 0.0, 0.0), IDENTITY)
    b.set_transform("world", "base", 2 * S, (2.0, 0.0, 0.0), IDENTITY)
    assert b.set_transform("world", "base", 1 * S, (7.0, 0.0, 0.0), IDENTITY)
    assert b.last_tags == ["stored"]
    # tf2 puts the new sample in front of the old one: at exactly the earliest stamp the old
    # sample is still returned, but interpolation after it uses the new one.
    assert b.lookup("world", "base", 1 * S).translation[0] == 1.0
    assert b.lookup("world", "base", 1 * S + S // 2).translation[0] == 4.5
    assert b.set_transform("world", "base", 1 * S, (7.0, 0.0, 0.0), IDENTITY)
    assert b.last_tags == ["TF_DUPLICATE"]
    assert [s.translation[0] for s in b.caches[b.ids["base"]].samples] == [2.0, 7.0, 1.0]


def test_reference_latest_common_time_stops_at_common_parent_and_ignores_statics():
    b = ref.ReferenceBufferCore()
    for stamp in (0, 5 * S):
        b.set_transform("root", "mid", stamp, (0.0, 0.0, 0.0), IDENTITY)
    for stamp in (0, 10 * S, 20 * S):
        b.set_transform("mid", "a", stamp, (1.0, 0.0, 0.0), IDENTITY)
    for stamp in (10 * S, 15 * S):
        b.set_transform("mid", "b", stamp, (0.0, 1.0, 0.0), IDENTITY)
    b.set_transform("a", "a_static", 0, (0.0, 0.0, 1.0), IDENTITY, static=True)
    assert b.lookup("a", "b", 0).stamp_ns == 15 * S
    assert b.lookup("a_static", "b", 0).stamp_ns == 15 * S
    assert b.lookup("root", "a", 0).stamp_ns == 5 * S
    assert b.lookup("a", "a_static", 0).stamp_ns == 0


def test_reference_error_messages():
    b = ref.ReferenceBufferCore()
    b.set_transform("world", "base", 2 * S, (0.0, 0.0, 0.0), IDENTITY)
    b.set_transform("island", "other", 2 * S, (0.0, 0.0, 0.0), IDENTITY)
    cases = [
        (
            ("", "base", 0),
            ref.InvalidArgumentException,
            'Invalid argument "" passed to lookupTransform argument target_frame - '
            "in tf2 frame_ids cannot be empty",
        ),
        (
            ("world", "/base", 0),
            ref.InvalidArgumentException,
            'Invalid argument "/base" passed to lookupTransform argument source_frame - '
            "in tf2 frame_ids cannot start with a '/'",
        ),
        (
            ("world", "nope", 0),
            ref.LookupException,
            '"nope" passed to lookupTransform argument source_frame does not exist. ',
        ),
        (
            ("world", "base", 1 * S),
            ref.ExtrapolationException,
            "Lookup would require extrapolation at time 1.000000, but only time 2.000000 is in the "
            "buffer, when looking up transform from frame [base] to frame [world]",
        ),
        (
            ("world", "other", 0),
            ref.ConnectivityException,
            "Could not find a connection between 'world' and 'other' because they are not part of "
            "the same tree.Tf has two or more unconnected trees.",
        ),
    ]
    for args, kind, message in cases:
        with pytest.raises(kind) as info:
            b.lookup(*args)
        assert str(info.value) == message


def test_reference_loop_message_has_frames_and_a_trailing_newline():
    b = ref.ReferenceBufferCore()
    b.set_transform("a", "b", 1 * S, (0.0, 0.0, 0.0), IDENTITY)
    b.set_transform("b", "a", 1 * S, (0.0, 0.0, 0.0), IDENTITY)
    b.set_transform("a", "c", 1 * S, (0.0, 0.0, 0.0), IDENTITY)
    b.set_transform("x", "y", 1 * S, (0.0, 0.0, 0.0), IDENTITY)
    frames = (
        "Frame b exists with parent a.\nFrame a exists with parent b.\n"
        "Frame c exists with parent a.\nFrame y exists with parent x.\n"
    )
    assert b.all_frames_as_string() == frames
    for time in (0, 1 * S):
        with pytest.raises(ref.LookupException) as info:
            b.lookup("y", "c", time)
        assert str(info.value) == ref.LOOP_HEADER + "\n" + frames + "\n"


def test_reference_chain_depth_limit_is_1000_edges():
    b = ref.ReferenceBufferCore()
    for i in range(1, 1002):
        b.set_transform(f"f{i - 1}", f"f{i}", 0, (1.0, 0.0, 0.0), IDENTITY, static=True)
    assert b.lookup("f0", "f1000", 0).translation[0] == pytest.approx(1000.0)
    with pytest.raises(ref.LookupException) as info:
        b.lookup("f0", "f1001", 0)
    assert str(info.value).startswith(ref.LOOP_HEADER + "\n")


def test_reference_returned_rotation_carries_the_matrix_sign():
    b = ref.ReferenceBufferCore()
    b.set_transform("world", "flip", 0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, -1.0), static=True)
    assert b.lookup("world", "flip", 0).rotation == (0.0, 0.0, 0.0, 1.0)
    # 200 degrees about z: trace < 0, so the sign comes from the largest diagonal (z > 0).
    q = yaw(math.radians(200.0))
    b.set_transform("world", "big", 0, (0.0, 0.0, 0.0), tuple(-v for v in q), static=True)
    assert_allclose(b.lookup("world", "big", 0).rotation, q, atol=1e-12)


def test_reference_checks_the_quaternion_read_back_from_the_matrix():
    b = ref.ReferenceBufferCore()
    assert not b.set_transform("world", "z", 0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 0.0))
    assert b.last_tags == ["TF_NAN_INPUT", "TF_DENORMALIZED_QUATERNION"]
    assert b.set_transform("world", "ok", 0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.004))
    assert b.lookup("world", "ok", 0).rotation == (0.0, 0.0, 0.0, 1.0)
    assert not b.set_transform("world", "n", 0, (0.0, 0.0, 0.0), (math.nan, 0.0, 0.0, 1.0))
    assert b.last_tags == ["TF_NAN_INPUT", "TF_DENORMALIZED_QUATERNION"]
    assert b.set_transform("world", "two", 0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 2.0))
    assert b.set_transform("world", "huge", 0, (0.0, 0.0, 0.0), (1e200, 0.0, 0.0, 1e200))
    assert b.caches[b.ids["huge"]].samples[0].rotation == (0.0, 0.0, 0.0, 1.0)


def test_reference_time_display_and_yaml():
    assert ref.display_time(0) == "0.000000"
    assert ref.display_time(1_500_000_000) == "1.500000"
    assert ref.display_time(12_345_678_901) == "12.345679"
    # epoch-scale: integer arithmetic, never a second early (a float fmod would say ...622.357348)
    assert ref.display_time(1_700_000_623_357_348_000) == "1700000623.357348"
    b = ref.ReferenceBufferCore()
    assert b.all_frames_as_yaml() == "[]"
    b.set_transform("world", "s", 3 * S, (0.0, 0.0, 0.0), IDENTITY, static=True, authority="me")
    b.set_transform("world", "d", 1 * S, (0.0, 0.0, 0.0), IDENTITY, authority="you")
    b.set_transform("world", "d", 3 * S, (0.0, 0.0, 0.0), IDENTITY, authority="you")
    assert b.all_frames_as_yaml() == (
        "s: \n  parent: 'world'\n  broadcaster: 'me'\n  rate: 10000.000\n"
        "  most_recent_transform: 0.000000\n  oldest_transform: 0.000000\n  buffer_length: 0.000\n"
        "d: \n  parent: 'world'\n  broadcaster: 'you'\n  rate: 1.000\n"
        "  most_recent_transform: 3.000000\n  oldest_transform: 1.000000\n  buffer_length: 2.000\n"
    )
    b.clear()
    assert b.all_frames_as_string() == (
        "Frame s exists with parent world.\nFrame d exists with parent NO_PARENT.\n"
    )
    assert b.all_frames_as_yaml().startswith("s: \n") and "d: " not in b.all_frames_as_yaml()


def test_reference_lookup_after_clear_has_only_the_chain_suffix():
    b = ref.ReferenceBufferCore()
    b.set_transform("world", "base", 1 * S, (0.0, 0.0, 0.0), IDENTITY)
    b.clear()
    with pytest.raises(ref.ExtrapolationException) as info:
        b.lookup("world", "base", 1 * S)
    assert str(info.value) == ", when looking up transform from frame [base] to frame [world]"
    with pytest.raises(ref.ConnectivityException):
        b.lookup("world", "base", 0)


def test_reference_lookup_full_through_fixed_frame():
    b = ref.ReferenceBufferCore()
    b.set_transform("odom", "base", 1 * S, (1.0, 0.0, 0.0), IDENTITY)
    b.set_transform("odom", "base", 2 * S, (3.0, 0.0, 0.0), yaw(math.pi / 2))
    # base@1's origin is odom (1,0,0); seen from base@2 that is R^T((1,0,0) - (3,0,0)).
    t = b.lookup_full("base", 2 * S, "base", 1 * S, "odom")
    assert_allclose(t.translation, (0.0, 2.0, 0.0), atol=1e-12)
    assert_allclose(t.rotation, yaw(-math.pi / 2), atol=1e-12)
    assert t.stamp_ns == 2 * S
    with pytest.raises(ref.LookupException) as info:
        b.lookup_full("base", 0, "base", 0, "map")
    assert (
        str(info.value) == '"map" passed to lookupTransform argument fixed_frame does not exist. '
    )


def test_reference_can_transform_messages():
    b = ref.ReferenceBufferCore()
    b.set_transform("world", "base", 2 * S, (0.0, 0.0, 0.0), IDENTITY)
    assert b.can_transform("x", "x", 0) == (True, "")
    assert b.can_transform("world", "base", 2 * S) == (True, "")
    assert b.can_transform("world", "nope", 0) == (
        False,
        (
            'Invalid frame ID "nope" passed to canTransform argument source_frame - '
            "frame does not exist"
        ),
    )
    ok, err = b.can_transform("world", "base", 3 * S)
    assert not ok
    assert err == (
        "Lookup would require extrapolation at time 3.000000, but only time 2.000000 is in the "
        "buffer, when looking up transform from frame [base] to frame [world]"
    )


# An independent check of the accumulation math: random static trees composed with 4x4 matrices.


def _matrix(translation, rotation) -> np.ndarray:
    x, y, z, w = rotation
    n = math.sqrt(x * x + y * y + z * z + w * w)
    x, y, z, w = x / n, y / n, z / n, w / n
    m = np.eye(4)
    m[:3, :3] = [
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ]
    m[:3, 3] = translation
    return m


unit_quaternion = (
    st.tuples(*[st.floats(-1, 1) for _ in range(4)])
    .filter(lambda q: sum(v * v for v in q) > 0.1)
    .map(lambda q: tuple(v / math.sqrt(sum(u * u for u in q)) for v in q))
)
vector = st.tuples(*[st.floats(-10, 10) for _ in range(3)])


@settings(max_examples=100, deadline=None)
@given(
    parents=st.lists(st.integers(0, 6), min_size=6, max_size=6),
    poses=st.lists(st.tuples(vector, unit_quaternion), min_size=6, max_size=6),
    pair=st.tuples(st.integers(0, 6), st.integers(0, 6)),
)
def test_reference_matches_matrix_composition_on_random_static_trees(parents, poses, pair):
    b = ref.ReferenceBufferCore()
    to_root = {0: np.eye(4)}  # frame i -> pose in frame 0 (root "f0")
    for child in range(1, 7):
        parent = parents[child - 1] % child  # a tree: parent has a smaller index
        translation, rotation = poses[child - 1]
        b.set_transform(f"f{parent}", f"f{child}", 0, translation, rotation, static=True)
        to_root[child] = to_root[parent] @ _matrix(translation, rotation)
    target, source = pair
    t = b.lookup(f"f{target}", f"f{source}", 0)
    expected = np.linalg.inv(to_root[target]) @ to_root[source]
    assert_allclose(_matrix(t.translation, t.rotation), expected, atol=1e-9)


def test_reference_slerp_of_nearly_equal_quaternions_is_finite():
    """dot / (|q1| |q2|) can round above 1; tf2Acos clamps it, so no NaN comes out."""
    q1 = (0.5, 0.5, 0.5, 0.5)
    q2 = (0.5 + 1e-13, 0.5, 0.5, 0.5 - 1e-13)
    for t in (0.0, 0.25, 0.5, 1.0):
        out = ref.slerp(q1, q2, t)
        assert all(math.isfinite(v) for v in out)
        assert_allclose(out, q1, atol=1e-12)
