"""A refused transform is logged with tf2's line, the same from the writer's store and a Buffer.

tf2 (``BufferCore::setTransformImpl``, geometry2 jazzy) logs one line per reason, with its own
words and argument order; both of shmtf's stores refuse through one reporter
(``shmtf/refusals.py``), so they log the same lines, rate-limited the same way.
"""

from __future__ import annotations

import logging
import math

import pytest
from geometry_msgs.msg import TransformStamped
from shmtf.writer import TransformStore
from support.store import DEFAULT_STORE, S, unique_name

import shmtf
from shmtf.refusals import REPORT_PERIOD_S

NAN = math.nan


def msg(parent: str, child: str, stamp: int, t=(0.0, 0.0, 0.0), q=(0.0, 0.0, 0.0, 1.0)):
    m = TransformStamped()
    m.header.frame_id, m.child_frame_id = parent, child
    m.header.stamp.sec, m.header.stamp.nanosec = divmod(stamp, S)
    m.transform.translation.x, m.transform.translation.y, m.transform.translation.z = t
    r = m.transform.rotation
    r.x, r.y, r.z, r.w = q
    return m


#: What tf2 logs for each refusal, byte for byte (its format strings, its argument order).
CASES = [
    (
        msg("odom", "/odom", 2 * S),
        [
            'TF_SELF_TRANSFORM: Ignoring transform from authority "node" with frame_id and  '
            'child_frame_id "odom" because they are the same'
        ],
    ),
    (
        msg("odom", "", 2 * S),
        [
            'TF_NO_CHILD_FRAME_ID: Ignoring transform from authority "node" because child_frame_id '
            "not set "
        ],
    ),
    (
        msg("", "base", 2 * S),
        [
            'TF_NO_FRAME_ID: Ignoring transform with child_frame_id "base"  from authority "node" '
            "because frame_id not set"
        ],
    ),
    (
        msg("map", "base", 2 * S, (1.0, NAN, 3.0), (0.0, 0.0, 0.0, -2.0)),
        [
            'TF_NAN_INPUT: Ignoring transform for child_frame_id "base" from authority "node" '
            "because of a nan value in the transform (1.000000 nan 3.000000) "
            "(0.000000 0.000000 0.000000 1.000000)"
        ],
    ),
    (
        msg("map", "base", 2 * S, (1.0, 2.0, 3.0), (0.0, 0.0, 0.0, 0.0)),
        [
            'TF_NAN_INPUT: Ignoring transform for child_frame_id "base" from authority "node" '
            "because of a nan value in the transform (1.000000 2.000000 3.000000) "
            "(nan nan nan nan)",
            'TF_DENORMALIZED_QUATERNION: Ignoring transform for child_frame_id "base" from '
            'authority "node" because of an invalid quaternion in the transform '
            "(nan nan nan nan)",
        ],
    ),
    (
        msg("map", "odom", 1 * S),  # older than the cache time before the newest (12 s)
        [
            "TF_OLD_DATA ignoring data from the past for frame odom at time 1.000000 according "
            "to authority node\nPossible reasons are listed at "
            "http://wiki.ros.org/tf/Errors%20explained"
        ],
    ),
]


@pytest.fixture
def sinks():
    """The writer's store and a Buffer (its own store), each holding map -> odom at 12 s."""
    store = TransformStore.create(name=unique_name(), **DEFAULT_STORE)
    buf = shmtf.Buffer(name=unique_name())
    store.set_transform(msg("map", "odom", 12 * S), "node")
    buf.set_transform(msg("map", "odom", 12 * S), "node")
    try:
        yield {"writer": (store, "shmtf.writer"), "buffer": (buf, "shmtf.buffer")}
    finally:
        buf.close()
        store.close()
        store.unlink()


@pytest.mark.parametrize("side", ["writer", "buffer"])
@pytest.mark.parametrize(("transform", "lines"), CASES, ids=[c[1][0].split()[0] for c in CASES])
def test_refusals_are_logged_with_tf2s_line_by_writer_and_buffer_alike(
    sinks, caplog, side, transform, lines
):
    sink, logger = sinks[side]
    with caplog.at_level(logging.WARNING, logger=logger):
        sink.set_transform(transform, "node")
    assert [r.getMessage() for r in caplog.records if r.name == logger] == lines


@pytest.mark.parametrize("side", ["writer", "buffer"])
def test_a_repeated_refusal_is_held_back_and_counted_in_the_next_line(
    sinks, caplog, monkeypatch, side
):
    import shmtf.throttle

    sink, logger = sinks[side]
    now = [1000.0]
    monkeypatch.setattr(shmtf.throttle.time, "monotonic", lambda: now[0])
    with caplog.at_level(logging.WARNING, logger=logger):
        for _ in range(3):
            sink.set_transform(msg("odom", "odom", 2 * S), "node")
        now[0] += REPORT_PERIOD_S  # the period has passed
        sink.set_transform(msg("odom", "odom", 2 * S), "node")
    texts = [r.getMessage() for r in caplog.records if r.name == logger]
    assert len(texts) == 2
    assert texts[1].endswith("because they are the same (2 more since the last report)")
