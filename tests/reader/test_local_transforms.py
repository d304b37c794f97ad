"""Transforms set on a Buffer belong to it and answer together with the shared segment.

The shared segment is a real store in shared memory; the Buffer reads it through its read-only
mapping. Expected values are the same calls on a Buffer that holds every transform itself
(no writer): that path is the one checked against real tf2 in test_buffer_core_api.py.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from geometry_msgs.msg import TransformStamped
from rclpy.duration import Duration
from shmtf.writer import TransformStore
from support.store import DEFAULT_STORE, S, unique_name

import shmtf


def msg(
    parent: str, child: str, stamp: int, t=(0.0, 0.0, 0.0), yaw: float = 0.0
) -> TransformStamped:
    m = TransformStamped()
    m.header.frame_id, m.child_frame_id = parent, child
    m.header.stamp.sec, m.header.stamp.nanosec = divmod(stamp, S)
    m.transform.translation.x, m.transform.translation.y, m.transform.translation.z = t
    m.transform.rotation.z, m.transform.rotation.w = math.sin(yaw / 2), math.cos(yaw / 2)
    return m


SHARED = [  # the writer's: map -> odom (dynamic), odom -> base (static)
    (msg("map", "odom", 1 * S, (1.0, 0.0, 0.0), 0.1), False),
    (msg("map", "odom", 3 * S, (3.0, 0.5, 0.0), 0.4), False),
    (msg("odom", "base", 0, (0.2, 0.0, 0.1), 0.3), True),
]
LOCAL = [  # the node's own: base -> camera (static), camera -> lens (dynamic), site -> map (static)
    (msg("base", "camera", 0, (0.1, 0.0, 0.5), -0.2), True),
    (msg("camera", "lens", 1 * S, (0.0, 0.01, 0.0), 0.0), False),
    (msg("camera", "lens", 4 * S, (0.0, 0.03, 0.0), 0.2), False),
    (msg("site", "map", 0, (100.0, 0.0, 0.0), 1.0), True),
]


@pytest.fixture
def seg():
    name = unique_name()
    store = TransformStore.create(name=name, **DEFAULT_STORE)
    buffers: list[shmtf.Buffer] = []

    def buffer() -> shmtf.Buffer:
        buffers.append(b := shmtf.Buffer(name=name, timeout=1.0, require_writer=True))
        return b

    try:
        yield store, buffer
    finally:
        for b in buffers:
            b.close()
        store.close()
        store.unlink()


def put_shared(store) -> None:
    for m, static in SHARED:
        (store.set_transform_static if static else store.set_transform)(m, "writer")


def put_local(buf, items=LOCAL) -> None:
    for m, static in items:
        (buf.set_transform_static if static else buf.set_transform)(m, "node")


@pytest.fixture
def alone():
    """A Buffer with no writer holding every transform itself: the expected answers."""
    b = shmtf.Buffer(name=unique_name())
    put_local(b, SHARED + LOCAL)
    yield b
    b.close()


PAIRS = [
    ("map", "lens"),
    ("lens", "map"),
    ("site", "base"),
    ("site", "lens"),
    ("camera", "odom"),
    ("odom", "lens"),
    ("lens", "site"),
]


@pytest.mark.parametrize(("target", "source"), PAIRS)
@pytest.mark.parametrize("stamp", [2 * S, 3 * S, 0])
def test_one_chain_mixes_local_and_shared_frames(seg, alone, target, source, stamp):
    store, buffer = seg
    put_shared(store)
    buf = buffer()
    put_local(buf)
    got, want = buf.lookup(target, source, stamp), alone.lookup(target, source, stamp)
    assert np.array_equal(got.translation, want.translation)
    assert np.array_equal(got.rotation, want.rotation)
    assert got.stamp_ns == want.stamp_ns
    msg_ = buf.lookup_transform(target, source, stamp)
    assert msg_.transform.translation.x == want.translation[0]


def test_local_transforms_stay_private_to_their_buffer_and_the_segment_is_not_written(seg):
    store, buffer = seg
    put_shared(store)
    before = store.header()
    mine, other = buffer(), buffer()
    put_local(mine)
    assert mine.lookup("map", "lens", 2 * S).translation is not None
    with pytest.raises(shmtf.LookupException, match='"lens" passed to lookupTransform'):
        other.lookup("map", "lens", 2 * S)
    after = store.header()
    assert (after["frame_count"], after["stored"]) == (before["frame_count"], before["stored"])
    assert "lens" not in other.frames() and "lens" in mine.frames()


def test_a_local_frame_shadows_the_shared_frame_of_its_name_while_it_holds_data(seg):
    store, buffer = seg
    put_shared(store)
    buf = buffer()
    assert buf.lookup("map", "odom", 2 * S).translation[0] == pytest.approx(2.0)
    buf.set_transform(msg("map", "odom", 1 * S, (10.0, 0.0, 0.0)), "node")
    buf.set_transform(msg("map", "odom", 3 * S, (30.0, 0.0, 0.0)), "node")
    assert buf.lookup("map", "odom", 2 * S).translation[0] == pytest.approx(20.0)
    assert buf.lookup("map", "base", 2 * S).translation[0] == pytest.approx(20.2)
    # the batch kernel too: base's shared parent id now means the local odom
    t, _q = buf.lookup_many("map", "base", np.linspace(S, 3 * S, 16).astype(np.int64))
    assert t[8, 0] == buf.lookup("map", "base", int(np.linspace(S, 3 * S, 16)[8])).translation[0]
    assert t[0, 0] == pytest.approx(10.2)
    buf.clear()  # the local history is gone: the name means the shared frame again
    assert buf.lookup("map", "odom", 2 * S).translation[0] == pytest.approx(2.0)
    buf.set_transform(msg("map", "odom", 2 * S, (40.0, 0.0, 0.0)), "node")  # and local again
    assert buf.lookup("map", "odom", 2 * S).translation[0] == 40.0


def test_clear_drops_local_dynamic_history_keeps_local_statics_and_leaves_the_segment(seg):
    store, buffer = seg
    put_shared(store)
    buf = buffer()
    put_local(buf)
    stored = store.header()["stored"]
    buf.clear()
    with pytest.raises(shmtf.ExtrapolationException):  # tf2: an emptied cache
        buf.lookup("camera", "lens", 2 * S)
    assert buf.lookup("map", "camera", 2 * S).translation is not None  # shared + local static
    assert store.header()["stored"] == stored and store.header()["clears"] == 0


def test_lookup_many_over_a_mixed_chain_equals_the_scalar_lookups_bit_for_bit(seg):
    store, buffer = seg
    put_shared(store)
    buf = buffer()
    put_local(buf)
    stamps = np.linspace(1 * S, 3 * S, 64).astype(np.int64)
    t, q = buf.lookup_many("site", "lens", stamps)
    ot, oq = np.empty((64, 3)), np.empty((64, 4))
    assert buf._current().lookup_many("site", "lens", stamps, ot, oq) is True  # the kernel
    assert np.array_equal(ot, t) and np.array_equal(oq, q)
    for i, s in enumerate(stamps):
        one = buf.lookup("site", "lens", int(s))
        assert np.array_equal(t[i], one.translation) and np.array_equal(q[i], one.rotation)
    pts = np.arange(64 * 3, dtype=np.float64).reshape(64, 3)
    out = buf.transform_points(pts, "site", "lens", stamps)
    for i, s in enumerate(stamps):
        m = buf.lookup("site", "lens", int(s)).as_matrix()
        assert np.allclose(out[i], m[:3, :3] @ pts[i] + m[:3, 3], rtol=0, atol=1e-9)


def test_the_batch_kernel_answers_shared_and_mixed_chains_when_local_transforms_are_set(seg):
    store, buffer = seg
    for k in range(30):
        store.set_transform("map", "odom", (k + 1) * S // 10, (0.1 * k, 0, 0), (0, 0, 0, 1))
    buf = buffer()
    buf.set_transform_static(msg("odom", "camera", 0, (0.1, 0.0, 0.5)), "node")
    reader = buf._current()
    assert reader.shared is not None  # the overlay reader
    stamps = np.linspace(S // 10, 3 * S, 100).astype(np.int64)
    ot, oq = np.empty((100, 3)), np.empty((100, 4))
    assert reader.lookup_many("map", "odom", stamps, ot, oq) is True  # batched
    assert reader.lookup_many("map", "camera", stamps, ot, oq) is True  # local frame on the chain
    for i in (0, 37, 99):
        one = reader.lookup("map", "camera", int(stamps[i]))
        assert np.array_equal(ot[i], one.translation) and np.array_equal(oq[i], one.rotation)


def test_without_local_transforms_the_buffer_reads_the_shared_reader_directly(seg):
    _store, buffer = seg
    buf = buffer()
    assert buf._reader is not None and buf._reader.shared is None  # the C fast path's reader


def test_errors_of_a_mixed_chain_name_frames_of_both_segments(seg):
    store, buffer = seg
    put_shared(store)
    buf = buffer()
    put_local(buf)
    buf.set_transform_static(msg("island", "rock", 0), "node")
    with pytest.raises(shmtf.ConnectivityException) as info:
        buf.lookup("rock", "odom", 2 * S)
    assert str(info.value) == (
        "Could not find a connection between 'rock' and 'odom' because they are not part of "
        "the same tree.Tf has two or more unconnected trees."
    )
    with pytest.raises(shmtf.ExtrapolationException) as info:
        buf.lookup("map", "lens", 5 * S)
    assert str(info.value).endswith("when looking up transform from frame [lens] to frame [map]")
    text = buf.all_frames_as_string()
    for line in (
        "Frame odom exists with parent map.",
        "Frame base exists with parent odom.",
        "Frame lens exists with parent camera.",
        "Frame map exists with parent site.",
    ):
        assert line in text
    yaml = buf.all_frames_as_yaml()
    assert "lens: \n  parent: 'camera'\n  broadcaster: 'node'" in yaml
    assert "odom: \n  parent: 'map'\n  broadcaster: 'writer'" in yaml


def test_a_loop_through_local_and_shared_frames_is_tf2s_loop_error(seg):
    store, buffer = seg
    put_shared(store)
    buf = buffer()
    buf.set_transform_static(msg("base", "map", 0), "node")  # map -> odom -> base -> map
    buf.set_transform_static(msg("island", "rock", 0), "node")
    with pytest.raises(shmtf.LookupException) as info:
        buf.lookup("rock", "base", 2 * S)
    text = str(info.value)
    assert text.startswith("The tf tree is invalid because it contains a loop.\n")
    assert (
        "Frame map exists with parent base." in text
        and "Frame odom exists with parent map." in text
    )


def test_frames_added_to_the_segment_later_join_local_chains(seg):
    store, buffer = seg
    buf = buffer()
    put_local(buf, LOCAL[:1])  # base -> camera, base unknown to the segment yet
    with pytest.raises(shmtf.LookupException):
        buf.lookup("map", "camera", 2 * S)
    put_shared(store)
    assert buf.lookup("map", "camera", 2 * S).translation is not None


def test_local_cache_time_follows_the_buffers_cache_time(seg, caplog):
    _store, _buffer = seg
    buf = shmtf.Buffer(Duration(seconds=1), name=unique_name())
    try:
        buf.set_transform(msg("a", "b", 5 * S, (5.0, 0, 0)), "node")
        with caplog.at_level("WARNING", logger="shmtf.buffer"):
            buf.set_transform(msg("a", "b", 3 * S, (3.0, 0, 0)), "node")  # older than 1 s
        assert "TF_OLD_DATA" in caplog.text
        with pytest.raises(shmtf.ExtrapolationException):
            buf.lookup("a", "b", 3 * S)
    finally:
        buf.close()


def both(store, buf, alone, parent, child, stamp, static, authority):
    """One transform into the segment (store) or the Buffer (buf), and into ``alone``."""
    m = msg(parent, child, stamp, (0.5, 0.0, 0.0))
    if store is not None:
        (store.set_transform_static if static else store.set_transform)(m, authority)
    else:
        (buf.set_transform_static if static else buf.set_transform)(m, authority)
    (alone.set_transform_static if static else alone.set_transform)(m, authority)


# tf2 0.36.4's allFramesAsString after ORDER (checked with tf2_py's BufferCore): frames in the
# order tf2 first heard of each, whichever half of the Buffer holds it.
ORDER_TEXT = (
    "Frame odom exists with parent map.\n"
    "Frame camera exists with parent odom.\n"
    "Frame flag exists with parent mast.\n"
    "Frame mast exists with parent base.\n"
    "Frame base exists with parent odom.\n"
    "Frame lens exists with parent base.\n"
)
ORDER = [  # (shared?, parent, child, stamp, static)
    (True, "map", "odom", 1 * S, False),
    (True, "map", "odom", 2 * S, False),
    (False, "odom", "camera", 0, True),  # local frames between shared ones
    (False, "mast", "flag", 0, True),  # mast first heard of here, as a local parent ...
    (True, "odom", "base", 0, True),
    (True, "base", "mast", 0, True),  # ... and a shared child later: it keeps its first place
    (False, "base", "lens", 1 * S, False),
]


def test_frames_are_listed_in_the_order_the_buffer_learned_of_them_as_tf2_numbers_them(seg):
    store, buffer = seg
    buf = buffer()
    alone = shmtf.Buffer(name=unique_name())  # every transform itself: tf2's order
    try:
        for shared, parent, child, stamp, static in ORDER:
            auth = "writer" if shared else "node"
            both(store if shared else None, buf, alone, parent, child, stamp, static, auth)
        assert alone.all_frames_as_string() == ORDER_TEXT
        assert buf.all_frames_as_string() == ORDER_TEXT
        assert buf.all_frames_as_yaml() == alone.all_frames_as_yaml()
        assert (
            buf.frames()
            == alone.frames()
            == ["odom", "map", "camera", "flag", "mast", "base", "lens"]
        )
        # tf2's loop message lists the frames in that order too
        both(None, buf, alone, "lens", "map", 0, True, "node")  # map -> lens -> base -> odom -> map
        with pytest.raises(shmtf.LookupException) as want:
            alone.lookup("flag", "odom", 0)
        with pytest.raises(shmtf.LookupException) as got:
            buf.lookup("flag", "odom", 0)
        assert str(got.value) == str(want.value)
        assert "Frame odom exists with parent map.\nFrame map exists with parent lens.\n" in str(
            got.value
        )
    finally:
        alone.close()


def test_a_frame_whose_local_history_was_cleared_is_tf2s_empty_cache(seg):
    """tf2: a frame whose history clear() emptied still has its (empty) cache, so a chain
    ending there is an ExtrapolationException with no time in its message; the segment knows
    the name only as a parent, which must not make it a frame without a cache."""
    store, buffer = seg
    buf = buffer()
    alone = shmtf.Buffer(name=unique_name())
    try:
        both(store, buf, alone, "odom", "gps", 0, True, "writer")
        both(None, buf, alone, "odom", "base", 1 * S, False, "node")
        both(None, buf, alone, "odom", "base", 2 * S, False, "node")
        both(store, buf, alone, "base", "arm", 0, True, "writer")  # base: a parent in the segment
        buf.clear()
        alone.clear()
        for target, source, stamp in (("odom", "arm", S + S // 2), ("gps", "base", S + S // 2)):
            with pytest.raises(shmtf.ExtrapolationException) as got:
                buf.lookup(target, source, stamp)
            assert str(got.value) == (
                f", when looking up transform from frame [{source}] to frame [{target}]"
            )
            assert buf.can_transform(target, source, stamp, return_debug_tuple=True) == (
                alone.can_transform(target, source, stamp, return_debug_tuple=True)
            )
        assert buf.lookup("arm", "base", 0).stamp_ns == alone.lookup("arm", "base", 0).stamp_ns
        text = "Frame gps exists with parent odom.\nFrame base exists with parent NO_PARENT.\n"
        assert (
            buf.all_frames_as_string()
            == alone.all_frames_as_string()
            == (text + "Frame arm exists with parent base.\n")
        )
        assert buf.all_frames_as_yaml() == alone.all_frames_as_yaml()
    finally:
        alone.close()


def test_a_cleared_local_frame_answers_with_the_shared_frame_once_the_segment_has_data_for_it(
    seg,
):
    """The documented rule: while the Buffer holds no data for a name, the shared frame answers;
    here the segment gets data for the name after the local history was cleared, with no new
    frame in the segment (nothing makes the Buffer rebuild its tables)."""
    store, buffer = seg
    buf = buffer()
    store.set_transform_static(msg("odom", "gps", 0), "writer")  # odom, gps: in the segment
    buf.set_transform(msg("odom", "base", 1 * S, (1.0, 0.0, 0.0)), "node")
    store.set_transform_static(msg("base", "arm", 0, (0.0, 2.0, 0.0)), "writer")
    buf.clear()
    with pytest.raises(shmtf.ExtrapolationException):
        buf.lookup("odom", "arm", 1 * S)
    frames = store.header()["frame_count"]
    store.set_transform_static(msg("odom", "base", 0, (5.0, 0.0, 0.0)), "writer")
    assert store.header()["frame_count"] == frames
    got = buf.lookup("odom", "arm", 1 * S)
    assert (got.translation[0], got.translation[1]) == (5.0, 2.0)
    assert "Frame base exists with parent odom." in buf.all_frames_as_string()
    assert "base: \n  parent: 'odom'\n  broadcaster: 'writer'" in buf.all_frames_as_yaml()


def test_after_a_writer_restart_local_frames_come_before_the_new_segments_frames():
    """The new incarnation numbers its frames afresh: the frames the Buffer knew of itself
    before it linked the new segment are listed first, then the segment's, in its id order."""
    name = unique_name()
    first = TransformStore.create(name=name, **DEFAULT_STORE)
    buf = shmtf.Buffer(name=name, timeout=1.0, require_writer=True)
    second = None
    try:
        first.set_transform_static(msg("map", "odom", 0), "writer")
        first.set_transform_static(msg("odom", "base", 0), "writer")
        buf.set_transform_static(msg("base", "camera", 0), "node")  # after map, odom, base
        assert buf.frames() == ["odom", "map", "base", "camera"]
        first.close()
        second = TransformStore.create(name=name, **DEFAULT_STORE)
        second.set_transform_static(msg("map", "odom", 0), "writer")
        second.set_transform_static(msg("odom", "base", 0), "writer")
        # base too: the Buffer knew it (camera's parent) before it linked the new segment
        assert buf.all_frames_as_string() == (
            "Frame camera exists with parent base.\n"
            "Frame base exists with parent odom.\n"
            "Frame odom exists with parent map.\n"
        )
        assert buf.frames() == ["camera", "base", "odom", "map"]
    finally:
        buf.close()
        for store in (first, second):
            if store is not None:
                store.close()
        first.unlink()
