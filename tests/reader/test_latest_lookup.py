"""Time-0 (latest) lookups repeated on one Buffer follow every change of the chain, bit for bit.

A reader keeps, per frame, what it last read (the bracket around a time, the latest stamp and,
for the latest path, the sample interpolated at the latest common time), reused while the
frame's seqlock counter is unchanged. These tests change the chain between repeated latest
lookups in the ways that must invalidate what was kept, and compare every answer with the
lookup at the stamp it reports (tf2's latest lookup is the lookup at the latest common time;
that one never uses the latest path's kept sample), on real shm. (A second Buffer on the same
segment is no independent oracle: Buffers in one process share a reader.)
"""

from __future__ import annotations

import math

from support.store import S, open_store_and_buffer


def yaw(angle: float) -> tuple[float, float, float, float]:
    return (0.0, 0.0, math.sin(angle / 2), math.cos(angle / 2))


def answer(buf, target: str, source: str) -> tuple:
    t = buf.lookup(target, source, 0)
    return (tuple(float(v) for v in t.translation), tuple(float(v) for v in t.rotation), t.stamp_ns)


def checked_answer(buf, target: str, source: str) -> tuple:
    """The latest answer, checked against the lookup at its own stamp."""
    latest = answer(buf, target, source)
    t = buf.lookup(target, source, latest[2])
    rotation = tuple(float(v) for v in t.rotation)
    assert latest == (tuple(float(v) for v in t.translation), rotation, t.stamp_ns)
    return latest


def test_repeated_latest_lookups_follow_a_new_common_time_and_a_changed_bracket():
    with open_store_and_buffer() as (store, buf):

        def put(parent: str, child: str, stamp: int, x: float, angle: float) -> None:
            assert store.set_transform(
                parent, child, stamp, (x, 0.1 * x, 0.0), yaw(angle), authority="test"
            )

        # map -> odom at 0, 1 and 2 s; odom -> base at 0 and 1.5 s: the latest common time is
        # 1.5 s, where odom is interpolated between its samples at 1 and 2 s
        put("map", "odom", 0, 0.0, 0.0)
        put("map", "odom", S, 1.0, 0.3)
        put("map", "odom", 2 * S, 3.0, 0.9)
        put("odom", "base", 0, 0.5, 0.1)
        put("odom", "base", 3 * S // 2, 0.7, 0.2)
        first = checked_answer(buf, "map", "base")
        assert first[2] == 3 * S // 2
        assert checked_answer(buf, "map", "base") == first

        # base moves on to 1.8 s: a new common time, odom's samples unchanged
        put("odom", "base", 9 * S // 5, 0.9, 0.4)
        for _ in range(2):
            moved = checked_answer(buf, "map", "base")
        assert moved[2] == 9 * S // 5 and moved[:2] != first[:2]

        # odom gets a sample at 1.6 s (older than its newest): the common time stays 1.8 s but
        # odom's bracket there is now (1.6 s, 2 s)
        put("map", "odom", 8 * S // 5, 2.5, 0.6)
        for _ in range(2):
            rebracketed = checked_answer(buf, "map", "base")
        assert rebracketed[2] == 9 * S // 5 and rebracketed[:2] != moved[:2]


def test_latest_lookups_of_two_chains_sharing_a_frame_do_not_mix():
    """The same frame interpolated at two latest common times, one per pair, alternately."""
    with open_store_and_buffer() as (store, buf):
        for k, stamp in enumerate((0, S, 2 * S)):
            assert store.set_transform(
                "map", "odom", stamp, (k, 0.0, 0.0), yaw(0.2 * k), authority="test"
            )
        for child, newest in (("a", S // 4), ("b", 3 * S // 4)):
            for stamp in (0, newest):
                assert store.set_transform(
                    "odom", child, stamp, (0.0, 1.0, 0.0), yaw(0.1 + stamp / S), authority="test"
                )
        expected = {c: checked_answer(buf, "map", c) for c in ("a", "b")}
        assert expected["a"][2] == S // 4 and expected["b"][2] == 3 * S // 4
        for _ in range(3):
            for c in ("a", "b"):
                assert checked_answer(buf, "map", c) == expected[c]
