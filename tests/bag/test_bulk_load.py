"""shmtf.bag's one-pass bulk load writes the segment store_set would have written.

The bulk load (shmtf/core/bagload.c) applies tf2's insert rules to each frame's history in
process memory and writes every frame once; the writer's path (``TransformStore.ingest_cdr``,
store_set per transform) is the reference. The same bag goes both ways, into segments of the same
capacities, and the two segments must hold the same frames (names, numbering, kinds, samples,
insert counts, authorities) and the same counters, refusals included.
"""

from __future__ import annotations

import logging
import math
import struct

import pytest

pytest.importorskip("rosbags")

from shmtf.tools.tf2check.bags import _typestore, serialize, write_bag
from support.format_decoder import decode
from support.store import unique_name

from shmtf.bag import load_bag
from shmtf.bag.source import BagSource
from shmtf.ingest.store import TransformStore
from shmtf.segment import open_segment, unlink_segment

S = 1_000_000_000
ID = (0.0, 0.0, 0.0, 1.0)
T0 = 1_000 * S
MS = S // 1000


def _tf(parent, child, stamp, x=0.0, q=ID):
    return (parent, child, stamp, (x, 0.0, 0.0), q)


def _patched(transforms, old: bytes, new: bytes) -> bytes:
    raw = serialize(_typestore("mcap"), transforms, False)
    assert raw.count(old) == 1
    return raw.replace(old, new)


def _nasty() -> list:
    """Everything the insert rules distinguish, in one bag, in bag order."""
    recs: list = [("/tf_static", 1, [_tf("base_link", "lidar", 0, 1.0)])]
    t = 2
    # a refused transform names new frames first: they must not be numbered
    recs.append(("/tf", t, [_tf("ghost_parent", "ghost", T0, q=(0.0, 0.0, 0.0, 0.0))]))
    for i in range(200):
        t += 1
        k = i + 1 if i % 2 == 0 else i - 1  # out of order in pairs
        stamp = T0 + k * S // 10
        parent = "map" if i < 100 else "/map2"  # re-parented half-way, once with a slash
        recs.append(
            (
                "/tf",
                t,
                [
                    _tf(parent, "odom", stamp, 0.01 * k),
                    _tf("/odom", "base_link", stamp, 0.1 * k),
                    _tf("base_link", "arm", T0 + (i // 3) * S // 10, float(i)),  # same stamps
                ],
            )
        )
        if i % 7 == 0:  # an exact copy of a stored sample: dropped, counted as a duplicate
            recs.append(("/tf", t, [_tf("/odom", "base_link", stamp, 0.1 * k)]))
        if i in (50, 120):  # dynamic -> static -> dynamic: each switch drops the history
            recs.append(("/tf_static", t, [_tf("base_link", "arm", 0, 9.0)]))
        if i == 60:  # an older sample, far before everything else
            recs.append(("/tf", t, [_tf("map", "odom", T0 - 100 * S, 5.0)]))
    t += 1
    recs.append(
        (
            "/tf",
            t,
            [
                _tf("a", "a", T0),  # self transform
                _tf("", "b", T0),  # no frame id
                _tf("a", "", T0),  # no child frame id
                _tf("a", "c", T0, math.nan),  # NaN
                _tf("a", "d", T0, q=(0.0, 0.0, 0.0, 0.0)),  # zero quaternion: NaN and denormalized
                _tf("a", "e", T0, q=(0.0, 0.0, 0.5, 0.5)),  # off-norm: tf2 normalizes it
                _tf("a", "f" * 5000, T0),  # longer than a segment's names
            ],
        )
    )
    recs.append(("/tf", t + 1, _patched([_tf("a", "Zq", T0)], b"Zq", b"\xffq")))  # not UTF-8
    big = (2**31 - 1) * S + 999_999_999  # nanosec past 10^9 at the last second: malformed stamp
    recs.append(
        (
            "/tf",
            t + 2,
            _patched(
                [_tf("a", "g", big)],
                struct.pack("<iI", 2**31 - 1, 999_999_999),
                struct.pack("<iI", 2**31 - 1, 1_500_000_000),
            ),
        )
    )
    recs.append(("/tf", t + 3, b"\x00\x01\x00\x00\xff"))  # a message that does not parse
    return recs


def _frames_and_counters(name: str) -> tuple[list, dict]:
    m = open_segment(name)
    try:
        seg = decode(bytes(m.map))
    finally:
        m.close()
    frames = []
    for f in seg["frames"]:
        keep = {k: f[k] for k in ("id", "name", "kind", "count", "inserts", "authority")}
        keep |= {k: f[k] for k in ("other_authority", "authority_changes")}
        keep["samples"] = [
            {k: v for k, v in s.items() if k != "ring_position"} for s in f["samples"]
        ]
        frames.append(keep)
    head = seg["header"]
    counters = {k: head[k] for k in head if k in ("stored", "overwritten", "messages", "rejected")}
    counters |= {k: v for k, v in head.items() if "authority" in k or k == "frame_count"}
    return frames, counters


def _ingest_one_by_one(path, caps, authority: str) -> str:
    name = "/" + unique_name()
    store = TransformStore.create(
        name,
        max_frames=caps.max_frames,
        ring_capacity=caps.ring_capacity,
        name_capacity=caps.name_capacity,
        cache_time_ns=caps.cache_time_ns,
        heartbeat_hz=0,
    )
    try:
        with BagSource.open(path) as src:
            for rec in src.records():
                assert rec.cdr is not None
                store.ingest_cdr(rec.cdr, static=rec.static, authority=authority)
    finally:
        store.close()
    return name


@pytest.mark.parametrize("cache_time_ns", [None, 3 * S], ids=["keep-everything", "prune-3s"])
def test_the_bulk_load_writes_the_segment_store_set_writes(tmp_path, cache_time_ns):
    path = write_bag(tmp_path / "nasty", _nasty(), "mcap")
    bulk = "/" + unique_name()
    loaded = load_bag(path, segment=bulk, cache_time_ns=cache_time_ns)
    slow = _ingest_one_by_one(path, loaded.report.capacities, "bag")
    try:
        frames, counters = _frames_and_counters(bulk)
        slow_frames, slow_counters = _frames_and_counters(slow)
        assert [f["name"] for f in frames] == [f["name"] for f in slow_frames]
        for mine, theirs in zip(frames, slow_frames, strict=True):
            assert mine == theirs, mine["name"]
        assert counters == slow_counters
        refused = loaded.report.refused
        for reason in (
            "TF_SELF_TRANSFORM",
            "TF_NO_FRAME_ID",
            "TF_NO_CHILD_FRAME_ID",
            "TF_NAN_INPUT",
            "TF_NAME_TOO_LONG",
            "TF_INVALID_NAME",
            "TF_MALFORMED_MESSAGE",
            "TF_DUPLICATE",
        ):
            assert refused.get(reason), (reason, refused)
        if cache_time_ns is not None:
            assert refused.get("TF_OLD_DATA"), refused
    finally:
        unlink_segment(bulk)
        unlink_segment(slow)


def test_each_reason_refused_is_logged_once_as_the_writer_words_it(tmp_path, caplog):
    recs = [("/tf", 1 + i, [_tf("a", "a", T0 + i)]) for i in range(5)]
    recs.append(("/tf", 9, [_tf("a", "b", T0, math.nan)]))
    path = write_bag(tmp_path / "refusals", recs, "mcap")
    with caplog.at_level(logging.ERROR, logger="shmtf.writer"):
        loaded = load_bag(path, authority="rec")
        loaded.forget()
    lines = [r.getMessage() for r in caplog.records if r.name == "shmtf.writer"]
    assert lines == [
        "TF_SELF_TRANSFORM: ignoring transform from 'a' to 'a' (authority 'rec') "
        "(4 more like it in this bag)",
        "TF_NAN_INPUT: ignoring transform from 'a' to 'b' (authority 'rec')",
    ]
    assert loaded.report.refused == {"TF_SELF_TRANSFORM": 5, "TF_NAN_INPUT": 1}


def test_a_loader_written_to_a_segment_takes_nothing_more(tmp_path):
    from shmtf import _bagscan

    path = write_bag(tmp_path / "one", [("/tf", 1, [_tf("a", "b", T0)])], "mcap")
    loader = _bagscan.Loader()
    with BagSource.open(path) as src:
        src.feed(loader)
    store = TransformStore.create("/" + unique_name(), max_frames=4, heartbeat_hz=0)
    try:
        assert loader.write(store.core_writer, "bag") == []
        with pytest.raises(ValueError, match="has been written"):
            loader.write(store.core_writer, "bag")
        with pytest.raises(ValueError, match="has been written"):
            loader.add(b"", False, 0)
        assert store.counters()["stored"] == 1
    finally:
        store.close()
        store.unlink()


def test_a_long_bag_read_in_many_batches_keeps_bag_order_and_lists_refusals_in_it(tmp_path):
    """Loader.feed hands batches of messages to a worker thread: order and listing hold across."""
    recs: list = []
    for i in range(5000):  # several of feed's batches
        if i % 97 == 5:
            recs.append(("/tf", (1 + i) * MS, b"\x00\x01\x00\x00\xff\xff\xff\x7f"))  # bad
        else:  # the same stamp twice with other values: the later one must win a lookup
            recs.append(("/tf", (1 + i) * MS, [_tf("map", "odom", T0 + (i // 2) * S, float(i))]))
    path = write_bag(tmp_path / "long", recs, "mcap")
    loaded = load_bag(path)
    try:
        rep = loaded.report
        bad = [i for i in range(5000) if i % 97 == 5]
        assert rep.refused == {"TF_MALFORMED_MESSAGE": len(bad)}
        assert rep.stored == 5000 - len(bad)
        assert rep.last_bag_time_ns == 5000 * MS
        listed = [p for p in rep.problems if p.startswith("message on /tf")]
        assert len(listed) == 20
        for line, i in zip(listed, bad, strict=False):
            assert f"at bag time {(1 + i) / 1000:.6f} refused" in line, (line, i)
        assert rep.problems[-1] == f"{len(bad) - 20} more messages refused (TF_MALFORMED_MESSAGE)"
        frames, _ = _frames_and_counters(loaded.name)
        odom = next(f for f in frames if f["name"] == "odom")
        xs = [s["translation"][0] for s in odom["samples"]]
        assert xs == [float(i) for i in range(5000) if i % 97 != 5]  # bag order within a stamp
    finally:
        unlink_segment(loaded.name)


def test_stamps_spanning_more_than_the_longest_cache_are_read_again_with_it(tmp_path):
    """The default cache is the stamps' span plus 1 s, at most the longest a segment takes: past
    that, tf2 would prune, so the load reads the bag again with that cache applied."""
    lo, hi = -(2**31) * S + S, (2**31 - 10) * S
    recs = [
        ("/tf", 1, [_tf("map", "odom", lo, 1.0), _tf("map", "base", lo, 1.0)]),
        ("/tf", 2, [_tf("map", "odom", hi, 2.0)]),
        ("/tf", 3, [_tf("map", "odom", lo + S, 3.0)]),  # older than the window: refused
    ]
    path = write_bag(tmp_path / "span", recs, "mcap")
    bulk = "/" + unique_name()
    loaded = load_bag(path, segment=bulk)
    slow = _ingest_one_by_one(path, loaded.report.capacities, "bag")
    try:
        assert loaded.report.passes == 2
        assert loaded.report.refused == {"TF_OLD_DATA": 1}
        assert _frames_and_counters(bulk) == _frames_and_counters(slow)
        frames, _ = _frames_and_counters(bulk)
        odom = next(f for f in frames if f["name"] == "odom")
        assert [s["stamp_ns"] for s in odom["samples"]] == [hi]  # the first one pruned
    finally:
        unlink_segment(bulk)
        unlink_segment(slow)
