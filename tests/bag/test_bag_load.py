"""shmtf.bag: a recording's /tf and /tf_static loaded whole, from bags rosbags writes here."""

from __future__ import annotations

import json
import logging
import os

import numpy as np
import pytest

pytest.importorskip("rosbags")

from shmtf.tools.tf2check import bagdiff
from shmtf.tools.tf2check.bags import STORAGES, bag_path, write_bag
from shmtf.tools.tf2check.sides import ReferenceSide
from support.store import unique_name

import shmtf
from shmtf.bag import BagFormatError, BagNotFoundError, NoTransformTopicsError, load_bag
from shmtf.segment import unlink_segment

S = 1_000_000_000
ID = (0.0, 0.0, 0.0, 1.0)


def _drive(n: int, *, topic: str = "/tf", static_topic: str = "/tf_static") -> list:
    """A robot: a static lidar, odom->base_link at 10 Hz for n samples (stamps out of order
    in pairs), map->odom re-parented to a second map half-way."""
    recs = [(static_topic, 1, [("base_link", "lidar", 0, (0.0, 0.0, 1.0), ID)])]
    for i in range(n):
        k = i + 1 if i % 2 == 0 else i - 1  # stamps 1, 0, 3, 2, ...: out of order
        stamp = 100 * S + k * S // 10
        parent = "map" if i < n // 2 else "map2"
        recs.append(
            (
                topic,
                10 + i,
                [
                    (parent, "odom", stamp, (0.0, 0.0, 0.0), ID),
                    ("odom", "base_link", stamp, (k * 0.1, 0.0, 0.0), ID),
                ],
            )
        )
    return recs


@pytest.mark.parametrize("storage", STORAGES)
def test_each_storage_loads_every_sample_and_answers_lookups(tmp_path, storage):
    path = write_bag(bag_path(tmp_path, "drive", storage), _drive(3000), storage, extra_topics=True)
    buf = shmtf.Buffer.from_bag(path)
    try:
        rep = buf.report
        assert rep.stored == 1 + 2 * 3000 and rep.overwritten == 0 and not rep.refused
        # 300 s of history, far past a live writer's 10 s and 1024 samples: the first is there
        t = buf.lookup("odom", "lidar", 100 * S)
        np.testing.assert_allclose(t.translation, (0.0, 0.0, 1.0))
        t = buf.lookup("odom", "lidar", 100 * S + 12345 * S // 100)
        np.testing.assert_allclose(t.translation, (123.45, 0.0, 1.0))
        assert buf.lookup("map2", "lidar", 0).stamp_ns == 100 * S + 2999 * S // 10
        assert "Frame odom exists with parent map2." in buf.all_frames_as_string()
    finally:
        buf.close()


@pytest.mark.parametrize("storage", STORAGES)
def test_answers_equal_the_reference_model_fed_in_bag_order(storage):
    from shmtf.tools.tf2check import reference

    tally = bagdiff.run(
        seed=3,
        queries=600,
        oracle=lambda cache: ReferenceSide(reference, cache),
        others=[],
        storages=(storage,),
    )
    assert tally.queries >= 600 and tally.transforms > 100
    assert not tally.diffs, "\n".join(tally.shown)


def test_the_whole_buffer_api_works_on_a_bag(tmp_path):
    from geometry_msgs.msg import PointStamped
    from rclpy.time import Time

    import shmtf.tf2_geometry_msgs

    buf = shmtf.Buffer.from_bag(write_bag(tmp_path / "b", _drive(200)))
    try:
        stamps = np.arange(101 * S, 110 * S, S // 3, dtype=np.int64)
        tr, _rot = buf.lookup_many("odom", "lidar", stamps)
        np.testing.assert_allclose(tr[:, 0], (stamps - 100 * S) / 1e9, atol=1e-9)
        pts = np.zeros((len(stamps), 3))
        out = buf.transform_points(pts, "odom", "lidar", stamps)
        np.testing.assert_allclose(out[:, 0], (stamps - 100 * S) / 1e9, atol=1e-9)
        msg = buf.lookup_transform("odom", "lidar", Time(nanoseconds=105 * S))
        assert msg.transform.translation.x == pytest.approx(5.0)
        p = PointStamped()
        p.header.frame_id = "lidar"
        p.header.stamp.sec = 104
        assert buf.transform(p, "odom").point.x == pytest.approx(4.0)
        assert buf.can_transform("map", "lidar", 105 * S)
        assert "broadcaster: 'bag'" in buf.all_frames_as_yaml()
        assert buf.get_latest_common_time("map2", "lidar").nanoseconds == 100 * S + 199 * S // 10
    finally:
        buf.close()


def test_topic_names_can_be_chosen(tmp_path):
    recs = _drive(20, topic="/robot1/tf", static_topic="/robot1/tf_static")
    path = write_bag(tmp_path / "ns", recs)
    with pytest.raises(NoTransformTopicsError, match="/robot1/tf"):
        load_bag(path)
    buf = shmtf.Buffer.from_bag(path, tf_topic="/robot1/tf", static_topic="/robot1/tf_static")
    try:
        assert buf.report.stored == 41
    finally:
        buf.close()


@pytest.mark.parametrize("storage", STORAGES)
def test_messages_that_do_not_parse_are_counted_and_the_rest_loads(tmp_path, storage, caplog):
    recs = _drive(50)
    recs.insert(10, ("/tf", 5, b"\x00\x01\x00\x00\xff\xff\xff\x7f"))  # a sequence too long
    recs.append(("/tf", 10_000, b"\x00\x01\x00\x00\x02\x00\x00\x00garbage"))  # a corrupt tail
    path = write_bag(bag_path(tmp_path, "bad", storage), recs, storage)
    with caplog.at_level(logging.WARNING, logger="shmtf"):
        buf = shmtf.Buffer.from_bag(path)
    try:
        rep = buf.report
        assert rep.refused == {"TF_MALFORMED_MESSAGE": 2}
        assert rep.stored == 101
        assert len(rep.problems) == 2 and "TF_MALFORMED_MESSAGE" in rep.problems[0]
        assert "refused: 2 TF_MALFORMED_MESSAGE" in rep.summary()
        assert buf.lookup("map2", "lidar", 0).stamp_ns == 100 * S + 49 * S // 10
        assert "TF_MALFORMED_MESSAGE" in caplog.text
    finally:
        buf.close()


@pytest.mark.parametrize("storage", STORAGES)
def test_a_truncated_bag_is_one_clear_error(tmp_path, storage):
    path = write_bag(bag_path(tmp_path, "cut", storage), _drive(500), storage)
    files = [path] if path.is_file() else [p for p in path.iterdir() if p.suffix != ".yaml"]
    os.truncate(files[0], files[0].stat().st_size * 6 // 10)
    with pytest.raises(BagFormatError, match=r"cannot read bag .*cut"):
        load_bag(path)


def test_a_bag_without_transforms_or_a_missing_one_is_a_clear_error(tmp_path):
    from rosbags.rosbag2 import Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_JAZZY)
    with Writer(tmp_path / "chat", version=9) as w:
        c = w.add_connection("/chatter", "std_msgs/msg/String", typestore=ts)
        w.write(c, 1, ts.serialize_cdr(ts.types["std_msgs/msg/String"](data="x"), c.msgtype))
    with pytest.raises(
        NoTransformTopicsError, match=r"no /tf or /tf_static .*its topics: /chatter"
    ):
        shmtf.Buffer.from_bag(tmp_path / "chat")
    with pytest.raises(BagNotFoundError, match="no bag at"):
        shmtf.Buffer.from_bag(tmp_path / "nothing")


def test_a_kept_segment_is_read_by_another_buffer_by_name(tmp_path):
    name = "/" + unique_name()
    buf = shmtf.Buffer.from_bag(write_bag(tmp_path / "k", _drive(40)), segment=name)
    try:
        other = shmtf.Buffer(name=name, require_writer=True)
        assert other.all_frames_as_yaml() == buf.all_frames_as_yaml()
        assert other.now_ns() == buf.report.last_bag_time_ns  # the recording's clock
        other.close()
    finally:
        buf.close()
        unlink_segment(name)


@pytest.mark.parametrize(
    ("view", "expect"),
    [
        ([], "odom       map2"),
        (["tree"], "lidar  (static, from bag)"),
        (["echo", "odom", "lidar", "--time", "105.5"], "Translation: [5.500, 0.000, 1.000]"),
        (["--yaml"], "broadcaster: 'bag'"),
        (["--json"], '"name": "base_link"'),
        (["--dot"], '"base_link" -> "lidar"'),
    ],
)
def test_dump_shows_a_bag_with_no_writer(tmp_path, view, expect):
    import io

    from shmtf.tools.dump import cli

    path = write_bag(tmp_path / "d", _drive(200))
    parser = cli.build_parser()
    args = parser.parse_args(["--bag", str(path), *view])
    args.explicit = False
    cli._validate(parser, args)
    out, err = io.StringIO(), io.StringIO()
    assert cli.run(args, out, err) == 0, err.getvalue()
    assert expect in out.getvalue()
    assert "401 of 401 transforms stored" in err.getvalue()
    if "--json" in view:  # the document's exit code is the process's
        assert json.loads(out.getvalue())["exit_code"] == 0


@pytest.mark.parametrize("storage", ["mcap", "ros1"])
def test_damage_in_the_middle_keeps_what_precedes_it_and_says_so(tmp_path, storage):
    recs = [
        ("/tf", 10 + i, [("map", "odom", (i + 1) * S, (0.0, 0.0, 0.0), ID)]) for i in range(20000)
    ]
    path = write_bag(bag_path(tmp_path, "mid", storage), recs, storage)
    f = path if path.is_file() else next(p for p in path.iterdir() if p.suffix == ".mcap")
    with open(f, "r+b") as fh:
        fh.seek(f.stat().st_size // 2)
        fh.write(b"\xff" * 64)
    buf = shmtf.Buffer.from_bag(path)
    try:
        rep = buf.report
        assert 0 < rep.stored < 20000 or rep.refused == {"TF_MALFORMED_MESSAGE": 1}
        assert len(rep.problems) == 1
        assert (
            "bag ends early after" in rep.problems[0] or "TF_MALFORMED_MESSAGE" in rep.problems[0]
        )
        assert buf.lookup("map", "odom", 5 * S).stamp_ns == 5 * S  # the part before the damage
    finally:
        buf.close()


def test_a_kept_segment_is_a_shared_memory_name_not_a_file_elsewhere(tmp_path):
    path = write_bag(tmp_path / "k", _drive(5))
    with pytest.raises(ValueError, match="shared-memory name"):
        load_bag(path, segment=str(tmp_path / "seg.bin"))
    name = unique_name()
    loaded = load_bag(path, segment=f"/dev/shm/{name}")
    try:
        assert loaded.name == "/" + name and os.path.exists(f"/dev/shm/{name}")
    finally:
        unlink_segment(loaded.name)


def test_a_cache_time_given_prunes_as_tf2_does(tmp_path):
    buf = shmtf.Buffer.from_bag(write_bag(tmp_path / "c", _drive(3000)), cache_time_ns=10 * S)
    try:
        assert buf.report.capacities.cache_time_ns == 10 * S
        with pytest.raises(shmtf.ExtrapolationException, match="extrapolation into the past"):
            buf.lookup("odom", "lidar", 100 * S)
        buf.lookup("odom", "lidar", 395 * S)  # the last 10 s are there
    finally:
        buf.close()
