"""Write the golden segments ``tests/golden/*.bin`` and their decoded values ``*.json``.

Run ``python tests/golden/make_golden.py [OUTDIR]`` (default: this directory). The output is
deterministic, byte for byte: the segments are formatted with ``_core.format`` on an anonymous
(page-aligned) mapping, with a fixed incarnation, pid and creation time, and filled with the C
``_core.Writer``. Two kinds of fields come from ``CLOCK_MONOTONIC`` and are overwritten after the
writes, explicitly:

* every frame record's ``last_insert_mono_ns`` (offset 32) is set to ``1_000_000_000 + id`` for
  frames that accepted a sample, 0 for the others;
* the header's ``heartbeat_mono_ns`` (offset 80) is set to a fixed value when the case calls the
  heartbeat, and stays 0 otherwise.

Nothing else is touched. The ``.json`` holds what any reader must decode (``header``, ``frames``
with their samples, oldest first), what a reader must answer (``lookups``: expected translation,
rotation and stamp, or the tf2 exception class), and, for humans, the ``writes`` that produced the
segment with the reason code each one returned.

Expected lookups are computed here by a small, independent model of docs/format.md §9 (plain
quaternion algebra, no shmtf, no tf2 code), evaluated on the decoded final state. The retained
samples of each frame are also asserted against values worked out by hand from §9, so a writer
that breaks the insert rules cannot silently produce a new golden file.
"""

from __future__ import annotations

import json
import math
import mmap
import struct
import sys
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

import support.format_decoder as fd  # noqa: E402

S = 1_000_000_000
MS = 1_000_000
CACHE_10S = 10 * S

# Fixed volatile header values (docs/format.md §3).
CREATED_REALTIME_NS = 1_700_000_000_123_456_789
WRITER_PID = 4242
HEARTBEAT_MONO_NS = 77_000_000_000

F_LAST_INSERT = 32
H_HEARTBEAT = 80


# ------------------------------------------------------------------------------ quaternion math


def qmul(a: list[float], b: list[float]) -> list[float]:
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return [
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
        aw * bw - ax * bx - ay * by - az * bz,
    ]


def qnorm(q: list[float]) -> list[float]:
    n = math.sqrt(sum(c * c for c in q))
    return [c / n for c in q]


def qconj(q: list[float]) -> list[float]:
    return [-q[0], -q[1], -q[2], q[3]]


def qrot(q: list[float], v: list[float]) -> list[float]:
    q = qnorm(q)
    r = qmul(qmul(q, [v[0], v[1], v[2], 0.0]), qconj(q))
    return r[:3]


def slerp(a: list[float], b: list[float], ratio: float) -> list[float]:
    a, b = qnorm(a), qnorm(b)
    dot = sum(x * y for x, y in zip(a, b, strict=True))
    if dot < 0:
        b, dot = [-c for c in b], -dot
    theta = math.acos(min(1.0, dot))
    if theta < 1e-12:
        return a
    s0 = math.sin((1 - ratio) * theta) / math.sin(theta)
    s1 = math.sin(ratio * theta) / math.sin(theta)
    return [s0 * x + s1 * y for x, y in zip(a, b, strict=True)]


def axis_angle(axis: tuple[float, float, float], angle: float) -> tuple[float, float, float, float]:
    n = math.sqrt(sum(c * c for c in axis))
    s = math.sin(angle / 2) / n
    return (axis[0] * s, axis[1] * s, axis[2] * s, math.cos(angle / 2))


def yaw(angle: float) -> tuple[float, float, float, float]:
    return axis_angle((0.0, 0.0, 1.0), angle)


def compose(a: tuple[list[float], list[float]], b: tuple[list[float], list[float]]):
    """a * b: apply b, then a. Each is (translation, quaternion) mapping child into parent."""
    ta, qa = a
    tb, qb = b
    r = qrot(qa, tb)
    return [ta[i] + r[i] for i in range(3)], qnorm(qmul(qa, qb))


def inverse(a: tuple[list[float], list[float]]):
    t, q = a
    qi = qconj(qnorm(q))
    r = qrot(qi, t)
    return [-r[0], -r[1], -r[2]], qi


# ------------------------------------------------------------------------------ §9 lookup model


class Extrapolation(Exception):
    pass


class Unknown(Exception):
    pass


class Connectivity(Exception):
    pass


def sample_at(frame: dict[str, Any], time: int):
    """docs/format.md §9 "Reading a frame at time t": (parent id, (t, q)) or None for NONE."""
    samples = frame["samples"]
    if frame["kind"] == "none":
        return None
    if frame["kind"] == "static":
        s = samples[0]
        return s["parent"], (s["translation"], s["rotation"])
    if not samples:
        raise Extrapolation("no data")
    if time == 0:
        s = samples[-1]
        return s["parent"], (s["translation"], s["rotation"])
    stamps = [s["stamp_ns"] for s in samples]
    if len(samples) == 1:
        if stamps[0] != time:
            raise Extrapolation("only time")
        s = samples[0]
        return s["parent"], (s["translation"], s["rotation"])
    # §9: at the newest stamp the last sample (the latest insert there), at the oldest the first
    if time == stamps[-1]:
        s = samples[-1]
        return s["parent"], (s["translation"], s["rotation"])
    if time == stamps[0]:
        s = samples[0]
        return s["parent"], (s["translation"], s["rotation"])
    if time > stamps[-1]:
        raise Extrapolation("future")
    if time < stamps[0]:
        raise Extrapolation("past")
    i = max(k for k, st in enumerate(stamps) if st <= time)
    one, two = samples[i], samples[i + 1]
    if one["parent"] != two["parent"]:
        return one["parent"], (one["translation"], one["rotation"])
    ratio = (time - one["stamp_ns"]) / (two["stamp_ns"] - one["stamp_ns"])
    t = [
        (1 - ratio) * a + ratio * b
        for a, b in zip(one["translation"], two["translation"], strict=True)
    ]
    return one["parent"], (t, slerp(one["rotation"], two["rotation"], ratio))


def chain(frames: dict[int, dict[str, Any]], frame: int, time: int):
    """[(frame id, parent id, transform), ...] from `frame` up to its root, at `time`."""
    out = []
    while True:
        got = sample_at(frames[frame], time)
        if got is None:
            return out, frame
        parent, tf = got
        out.append((frame, parent, tf))
        frame = parent


def latest_common_time(frames: dict[int, dict[str, Any]], target: int, source: int) -> int:
    """Smallest newest stamp of the dynamic frames on the path between the two frames."""

    def path(frame: int) -> list[int]:
        ids = []
        while frames[frame]["kind"] != "none":
            ids.append(frame)
            frame = frames[frame]["samples"][-1]["parent"]
        return [*ids, frame]

    ps, pt = path(source), path(target)
    common = next(f for f in ps if f in pt)
    on_path = ps[: ps.index(common)] + pt[: pt.index(common)]
    newest = [
        frames[f]["samples"][-1]["stamp_ns"] for f in on_path if frames[f]["kind"] == "dynamic"
    ]
    return min(newest) if newest else 0


def lookup(decoded: dict[str, Any], target: str, source: str, time: int) -> dict[str, Any]:
    """The §9 answer for (target, source, time): the transform from source into target.

    The walk is tf2's: up from the source until the target or the root (a frame whose own sample
    cannot be read at ``time`` ends that walk, as in tf2, and only matters if the target walk does
    not reach it), then up from the target until the source or the top the first walk reached.
    """
    by_name = {f["name"]: f for f in decoded["frames"]}
    frames = {f["id"]: f for f in decoded["frames"]}
    if target not in by_name or source not in by_name:
        raise Unknown(target if target not in by_name else source)
    tid, sid = by_name[target]["id"], by_name[source]["id"]
    if time == 0:
        time = latest_common_time(frames, tid, sid)
    identity = ([0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0])

    def product(tfs: list) -> tuple[list[float], list[float]]:
        out = identity
        for tf in reversed(tfs):  # tfs[0] is the lowest frame's own transform
            out = compose(out, tf)
        return out

    def answer(t: list[float], q: list[float]) -> dict[str, Any]:
        if q[3] < 0:
            q = [-c for c in q]
        return {"translation": t, "rotation": q, "stamp_ns": time}

    src: list = []
    frame, src_error = sid, None
    while True:
        if frame == tid:
            return answer(*product(src))
        try:
            got = sample_at(frames[frame], time)
        except Extrapolation as exc:
            src_error = exc
            break
        if got is None:
            break
        parent, tf = got
        src.append(tf)
        frame = parent
    top = frame
    tgt: list = []
    frame = tid
    while frame != top:
        if frame == sid:
            return answer(*inverse(product(tgt)))
        got = sample_at(frames[frame], time)
        if got is None:
            break
        parent, tf = got
        tgt.append(tf)
        frame = parent
    if frame != top:
        if src_error is not None:
            raise src_error
        raise Connectivity(f"{source} and {target}")
    return answer(*compose(inverse(product(tgt)), product(src)))


# ------------------------------------------------------------------------------ writing


def _fmt(v: float) -> float | str:
    return v if math.isfinite(v) else repr(v)


class Case:
    """One golden segment being written."""

    def __init__(
        self,
        name: str,
        description: str,
        *,
        max_frames: int,
        ring_capacity: int,
        name_capacity: int,
        cache_time_ns: int,
        incarnation: int,
    ) -> None:
        from shmtf import _core  # only the generator needs shmtf, never the decoder

        self.core = _core
        self.name = name
        self.description = description
        size = _core.segment_size(max_frames, name_capacity, ring_capacity)
        self.mem = mmap.mmap(
            -1, size
        )  # page-aligned, zero-filled: the C core needs 64-byte alignment
        _core.format(
            self.mem,
            max_frames=max_frames,
            ring_capacity=ring_capacity,
            name_capacity=name_capacity,
            cache_time_ns=cache_time_ns,
            incarnation=incarnation,
            pid=WRITER_PID,
            created_ns=CREATED_REALTIME_NS,
        )
        self.writer = _core.Writer(self.mem)
        self.writes: list[dict[str, Any]] = []
        self.lookups: list[tuple[str, str, int, str | None]] = []
        self.heartbeat = False

    def set(
        self,
        parent: str,
        child: str,
        stamp: int,
        t,
        q,
        *,
        static: bool = False,
        authority: str = "",
        expect: int = 0,
    ) -> None:
        reason, _all = self.writer.set_transform(
            parent, child, stamp, *map(float, t), *map(float, q), static, authority
        )
        tag = fd.REASON_TAGS.get(reason, "stored")
        assert reason == expect, (
            f"{self.name}: {parent}->{child}@{stamp}: got {tag}, expected {expect}"
        )
        self.writes.append(
            {
                "parent": parent,
                "child": child,
                "stamp_ns": stamp,
                "translation": [_fmt(float(v)) for v in t],
                "rotation": [_fmt(float(v)) for v in q],
                "static": static,
                "authority": authority,
                "result": tag,
            }
        )

    def ask(self, target: str, source: str, time: int, error: str | None = None) -> None:
        self.lookups.append((target, source, time, error))

    def finish(self) -> tuple[bytes, dict[str, Any]]:
        if self.heartbeat:
            struct.pack_into("<Q", self.mem, H_HEARTBEAT, HEARTBEAT_MONO_NS)
        head = fd.decode_header(bytes(self.mem))
        for i in range(head["frame_count"]):
            base = head["frames_offset"] + i * head["frame_stride"]
            inserts = struct.unpack_from("<Q", self.mem, base + 24)[0]
            struct.pack_into(
                "<Q", self.mem, base + F_LAST_INSERT, 1_000_000_000 + i + 1 if inserts else 0
            )
        data = bytes(self.mem)
        self.writer.release()
        self.mem.close()
        decoded = fd.decode(data)
        lookups = []
        for target, source, time, error in self.lookups:
            entry: dict[str, Any] = {"target": target, "source": source, "time_ns": time}
            try:
                got = lookup(decoded, target, source, time)
            except Extrapolation:
                got = {"error": "ExtrapolationException"}
            except Unknown:
                got = {"error": "LookupException"}
            except Connectivity:
                got = {"error": "ConnectivityException"}
            assert got.get("error") == error, f"{self.name}: lookup {entry}: model says {got}"
            entry.update(got)
            lookups.append(entry)
        doc = {
            "description": self.description,
            "segment": f"{self.name}.bin",
            "volatile_fields_fixed": {
                "created_realtime_ns": CREATED_REALTIME_NS,
                "writer_pid": WRITER_PID,
                "heartbeat_mono_ns": HEARTBEAT_MONO_NS if self.heartbeat else 0,
                "last_insert_mono_ns": "1e9 + frame id if the frame accepted a sample, else 0",
            },
            "header": decoded["header"],
            "frames": decoded["frames"],
            "lookups": lookups,
            "writes": self.writes,
        }
        return data, doc


def stamps_of(doc: dict[str, Any], name: str) -> list[int]:
    frame = next(f for f in doc["frames"] if f["name"] == name)
    return [s["stamp_ns"] for s in frame["samples"]]


def case_empty() -> tuple[str, bytes, dict[str, Any]]:
    c = Case(
        "empty",
        "A freshly formatted segment at the smallest capacities: F=1, R=2, N=8, "
        "cache time 1 ns; no frame, every counter zero, state OPEN.",
        max_frames=1,
        ring_capacity=2,
        name_capacity=8,
        cache_time_ns=1,
        incarnation=1,
    )
    c.ask("map", "odom", 0, "LookupException")
    data, doc = c.finish()
    assert doc["header"]["frame_count"] == 0 and doc["header"]["segment_size"] == 8192
    return c.name, data, doc


def case_tree() -> tuple[str, bytes, dict[str, Any]]:
    c = Case(
        "tree",
        "A small robot: static and dynamic frames, out-of-order inserts, a frame "
        "re-parented between samples, a frame switched from dynamic to static, a truncated "
        "authority, one free frame record, and a rejection of every reason the writer counts "
        "(1-10) except 5, which only comes with 4 (a zero quaternion); writer heartbeat with "
        "simulated time.",
        max_frames=10,
        ring_capacity=8,
        name_capacity=16,
        cache_time_ns=CACHE_10S,
        incarnation=0x5348_4D54_4600_0002,
    )
    tilt = (0.1, 0.2, 0.97)
    c.set("world", "map", 0, (1.0, 2.0, 0.0), yaw(0.5), static=True, authority="static_tf")
    for k, s in enumerate((1, 2, 3)):
        c.set("map", "odom", s * S, (0.5 * s, 0.2 * k, 0.0), yaw(0.1 * s), authority="localizer")
    # odom -> base_link out of order: 1.0, 1.4, 1.2, 2.0, 1.6, 1.8 s
    for ms in (1000, 1400, 1200, 2000, 1600, 1800):
        sec = ms / 1000
        c.set(
            "odom",
            "base_link",
            ms * MS,
            (sec, 0.1 * sec * sec, 0.1),
            axis_angle(tilt, sec / 2),
            authority="odometry",
        )
    c.set(
        "/base_link",
        "laser",
        0,
        (0.2, 0.0, 0.3),
        (0.0, 0.0, 0.0, 1.0),
        static=True,
        authority="urdf",
    )
    for s in (1, 2, 3):
        c.set(
            "base_link",
            "arm",
            s * S,
            (0.0, 0.1 * s, 0.5),
            axis_angle((1.0, 0.0, 0.0), 0.2 * s),
            authority="arm_driver",
        )
    c.set("base_link", "cam", 1 * S, (0.3, 0.0, 0.2), yaw(-0.1), authority="calib")
    c.set("arm", "cam", 2 * S, (0.0, 0.0, 0.1), axis_angle((0.0, 1.0, 0.0), 0.3), authority="calib")
    c.set(
        "arm", "cam", 3 * S, (0.0, 0.05, 0.1), axis_angle((0.0, 1.0, 0.0), 0.4), authority="calib"
    )
    long_authority = "a" * 60 + "\u00e9\u00e9\u00e9"  # 66 bytes: cut to 62, not inside the é
    c.set("base_link", "tool", 1 * S, (0.1, 0.0, 0.0), yaw(0.0), authority="x")
    c.set("base_link", "tool", 2 * S, (0.2, 0.0, 0.0), yaw(0.1), authority="x")
    c.set(
        "base_link",
        "tool",
        5 * S,
        (0.0, 0.0, 0.25),
        yaw(1.0),
        static=True,
        authority=long_authority,
    )
    c.set("world", "gps", 20 * S, (100.0, 50.0, 0.0), yaw(0.0), authority="gnss")
    c.set("world", "gps", 5 * S, (1.0, 1.0, 0.0), yaw(0.0), authority="gnss", expect=6)  # OLD_DATA
    c.set(
        "world", "gps", 20 * S, (100.0, 50.0, 0.0), yaw(0.0), authority="gnss", expect=9
    )  # DUPLICATE: an exact copy
    nan = float("nan")
    c.set("a", "a", S, (nan, 0.0, 0.0), yaw(0.0), expect=1)  # self transform first, NaN too
    c.set("map", "", S, (0.0, 0.0, 0.0), yaw(0.0), expect=2)
    c.set("", "x", S, (0.0, 0.0, 0.0), yaw(0.0), expect=3)
    c.set("map", "x", S, (0.0, nan, 0.0), yaw(0.0), expect=4)
    # zero reads back from tf2's matrix as NaN: TF_NAN_INPUT and TF_DENORMALIZED_QUATERNION, counted
    # under the first (a finite non-zero quaternion always reads back as a unit one)
    c.set("map", "x", S, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 0.0), expect=4)
    c.set("map", "frame_name_too_long", S, (0.0, 0.0, 0.0), yaw(0.0), expect=8)
    c.set("new_parent", "new_child", S, (0.0, 0.0, 0.0), yaw(0.0), expect=7)  # 9 of 10 frames used
    c.writer.count_message()
    c.writer.count_message()
    try:
        c.writer.ingest_cdr(b"\x00\x01\x00\x00\xff", False, "", [])
    except ValueError:  # MalformedMessageError: counted as TF_MALFORMED_MESSAGE and as a message
        pass
    else:
        raise AssertionError("a 5-byte TFMessage must be malformed")
    c.writer.heartbeat(3_500_000_000, 1)
    c.heartbeat = True

    c.ask("map", "odom", 2 * S)  # an exact sample
    c.ask("map", "odom", 2500 * MS)  # interpolated
    c.ask("world", "base_link", 1300 * MS)  # three hops, the last interpolated between 1.2 and 1.4
    c.ask("odom", "laser", 1500 * MS)  # dynamic then static
    c.ask("laser", "map", 2 * S)  # the other direction
    c.ask("base_link", "cam", 1500 * MS)  # samples with different parents: the older one is used
    c.ask("base_link", "cam", 2500 * MS)  # through arm, both interpolated
    c.ask("base_link", "tool", 123 * S)  # static: any time
    c.ask("map", "gps", 20 * S)  # across the root
    c.ask("map", "odom", 0)  # latest: 3 s
    c.ask("world", "base_link", 0)  # latest common time: 2 s
    c.ask("map", "odom", 4 * S, "ExtrapolationException")  # future
    c.ask("map", "odom", 500 * MS, "ExtrapolationException")  # past
    c.ask("world", "gps", 10 * S, "ExtrapolationException")  # only one sample, at 20 s
    c.ask("world", "nope", 0, "LookupException")
    data, doc = c.finish()
    h = doc["header"]
    assert stamps_of(doc, "base_link") == [ms * MS for ms in (1000, 1200, 1400, 1600, 1800, 2000)]
    assert stamps_of(doc, "tool") == [5 * S] and stamps_of(doc, "gps") == [20 * S]
    assert [f["name"] for f in doc["frames"]] == [
        "map",
        "world",
        "odom",
        "base_link",
        "laser",
        "arm",
        "cam",
        "tool",
        "gps",
    ]
    assert h["rejected"][1:11] == [1, 1, 1, 2, 0, 1, 1, 1, 1, 1] and h["messages"] == 3
    assert h["stored"] == 21 and h["overwritten"] == 0
    tool = next(f for f in doc["frames"] if f["name"] == "tool")
    assert tool["kind"] == "static" and tool["authority"] == "a" * 60 + "\u00e9"
    return c.name, data, doc


def case_wrapped() -> tuple[str, bytes, dict[str, Any]]:
    c = Case(
        "wrapped",
        "A ring of 4 samples that wrapped: history cleared once, then more inserts "
        "than the ring holds, one out of order (shifting the ring), one older than the whole "
        "ring (dropped, counted as overwritten), one duplicate; a frame with a single sample; "
        "the writer closed cleanly (state CLOSED). Names at the minimum capacity of 8 bytes.",
        max_frames=4,
        ring_capacity=4,
        name_capacity=8,
        cache_time_ns=CACHE_10S,
        incarnation=0xFFFF_FFFF_FFFF_FFFE,
    )

    def base(ms: int, expect: int = 0) -> None:
        sec = ms / 1000
        c.set(
            "odom",
            "base",
            ms * MS,
            (sec, 2 * sec, 3 * sec),
            yaw(sec),
            authority="odo",
            expect=expect,
        )

    for ms in (1000, 1100, 1200):
        base(ms)
    c.writer.clear()
    for ms in (1000, 1100, 1200, 1300, 1400, 1500):
        base(ms)  # ring full at 1.3 s; 1.4 and 1.5 s overwrite the two oldest
    base(1450)  # out of order: drops 1.2 s, shifts 1.5 s up
    base(1250, expect=11)  # older than every sample of a full ring: it is the one dropped
    base(1500, expect=9)
    base(1600)  # drops 1.3 s
    base(1700)  # drops 1.4 s: the ring now starts at position 1 and wraps
    c.set("base", "arm", 2 * S, (0.0, 0.0, 1.0), yaw(0.5), authority="arm")
    c.writer.set_state(c.core.STATE_CLOSED)

    c.ask("odom", "base", 1475 * MS)
    c.ask("odom", "base", 1500 * MS)
    c.ask("odom", "base", 1600 * MS)
    c.ask("odom", "base", 1650 * MS)  # interpolated across the end of the ring
    c.ask("odom", "base", 1300 * MS, "ExtrapolationException")  # overwritten: now in the past
    c.ask("base", "arm", 2 * S)
    c.ask("base", "arm", 1 * S, "ExtrapolationException")  # only one sample
    c.ask("odom", "arm", 2 * S, "ExtrapolationException")  # base ends at 1.7 s
    data, doc = c.finish()
    h = doc["header"]
    assert stamps_of(doc, "base") == [ms * MS for ms in (1450, 1500, 1600, 1700)]
    base_frame = next(f for f in doc["frames"] if f["name"] == "base")
    assert base_frame["start"] + base_frame["count"] > 4, "the ring must wrap around its end"
    assert h["overwritten"] == 6 and h["clears"] == 1 and h["stored"] == 13
    assert h["rejected"][9] == 1 and h["rejected"][11] == 0 and h["state"] == 2
    return c.name, data, doc


def case_same_stamp() -> tuple[str, bytes, dict[str, Any]]:
    c = Case(
        "same_stamp",
        "Format v2's storage rules at epoch-scale stamps: several samples at one stamp (at the "
        "oldest, an inner and the newest stamp), kept in insert order; an exact copy dropped "
        "(TF_DUPLICATE) while a sample differing only in its parent is kept; off-norm "
        "quaternions stored as tf2 reads them back from its rotation matrix (normalised; one "
        "whose squared norm overflows as the identity); a frame written by two publishers "
        "(other_authority, authority_changes).",
        max_frames=4,
        ring_capacity=16,
        name_capacity=8,
        cache_time_ns=CACHE_10S,
        incarnation=0x0000_0000_0000_0963,
    )
    e = 1_700_000_000 * S  # an epoch-scale base, as robots stamp

    def put(ms: int, x: float, q=(0.0, 0.0, 0.0, 1.0), parent: str = "odom", **kw: Any) -> None:
        c.set(
            parent, "base", e + ms * MS, (x, 0.0, 0.0), q, authority=kw.pop("authority", "a"), **kw
        )

    put(1000, 1.0)
    put(1000, 2.0)  # same stamp, other values: kept after the first
    put(2000, 3.0, (0.0, 0.0, 0.0, 1.004))  # inside tf2's tolerance before the round trip
    put(2000, 4.0, (0.1, 0.2, 0.3, 0.93))  # |q|^2 = 0.9049: accepted, stored normalised
    put(2000, 3.0, (0.0, 0.0, 0.0, 1.004), expect=9)  # an exact copy after the round trip
    put(2000, 3.0, (0.0, 0.0, 0.0, 1.004), parent="map", authority="b")  # other parent: kept
    put(3000, 5.0, (0.0, 0.0, 0.0, 1.2))
    put(3000, 6.0, (1e200, 0.0, 0.0, 1e200), authority="a")  # |q|^2 overflows: the identity
    c.set("map", "odom", 0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0), static=True, authority="s")

    c.ask("odom", "base", e + 1000 * MS)  # the oldest stamp: the first sample there
    c.ask("odom", "base", e + 1500 * MS)  # between: the last at 1 s and the first at 2 s
    c.ask("odom", "base", e + 2000 * MS)  # an inner stamp: the last there (parent map) alone
    c.ask("odom", "base", e + 2500 * MS)  # parents differ (map, odom): the older end as it is
    c.ask("odom", "base", e + 3000 * MS)  # the newest stamp: the last sample there
    c.ask("odom", "base", 0)  # time 0: the newest sample
    c.ask("map", "base", e + 2000 * MS)
    c.ask("odom", "base", e + 999 * MS, "ExtrapolationException")
    data, doc = c.finish()
    frame = next(f for f in doc["frames"] if f["name"] == "base")
    xs = [s["translation"][0] for s in frame["samples"]]
    assert xs == [1.0, 2.0, 3.0, 4.0, 3.0, 5.0, 6.0], xs
    rot = [s["rotation"] for s in frame["samples"]]
    assert rot[2] == rot[4] == rot[5] == [0.0, 0.0, 0.0, 1.0] and rot[6] == [0.0, 0.0, 0.0, 1.0]
    n = math.sqrt(0.1**2 + 0.2**2 + 0.3**2 + 0.93**2)
    assert all(abs(a - b / n) < 1e-15 for a, b in zip(rot[3], (0.1, 0.2, 0.3, 0.93), strict=True))
    assert frame["authority"] == "a" and frame["other_authority"] == "b"
    assert frame["authority_changes"] == 2 and doc["header"]["authority_changes"] == 2
    assert doc["header"]["rejected"][9] == 1 and doc["header"]["stored"] == 8
    return c.name, data, doc


CASES = (case_empty, case_tree, case_wrapped, case_same_stamp)


def dump_json(obj: Any, indent: int = 0) -> str:
    """JSON with one key per line but lists of scalars on one line (diffs stay readable)."""
    pad = " " * (indent + 1)
    if isinstance(obj, dict):
        items = [f"{pad}{json.dumps(k)}: {dump_json(v, indent + 1)}" for k, v in obj.items()]
        return "{\n" + ",\n".join(items) + "\n" + " " * indent + "}" if items else "{}"
    if isinstance(obj, list) and any(isinstance(v, (dict, list)) for v in obj):
        items = [pad + dump_json(v, indent + 1) for v in obj]
        return "[\n" + ",\n".join(items) + "\n" + " " * indent + "]"
    return json.dumps(obj, ensure_ascii=False, allow_nan=False)


def generate(outdir: Path) -> list[Path]:
    """Write every case into ``outdir``; return the paths written."""
    outdir.mkdir(parents=True, exist_ok=True)
    written = []
    for make in CASES:
        name, data, doc = make()
        (outdir / f"{name}.bin").write_bytes(data)
        (outdir / f"{name}.json").write_text(dump_json(doc) + "\n", encoding="utf-8")
        written += [outdir / f"{name}.bin", outdir / f"{name}.json"]
    return written


if __name__ == "__main__":
    for path in generate(Path(sys.argv[1]) if len(sys.argv) > 1 else HERE):
        print(path)
