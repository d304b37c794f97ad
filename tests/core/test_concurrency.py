"""The seqlock under a real writer and real readers in separate processes.

First a paced writer (1 kHz, one frame) and a reader checking each value against its own stamp,
about 1.5 s.

Then one writer process rewrites a self-checking chain as fast as it can (small ring, shuffled
stamps) while reader processes check every answer against the stamp it carries
(tests/seqlock_stress.py explains the derivation). ``SHMTF_STRESS_SECONDS`` sets the length
(default 6 s; ``SHMTF_STRESS_READERS``, default 2, the reader processes; bench/concurrency.py
runs the same for minutes). Then the failure cases of the
protocol, each by itself: a frame whose seq is stuck odd (a writer that died mid-write) and a
writer that is only paused mid-write.
"""

from __future__ import annotations

import math
import mmap
import multiprocessing
import os
import struct
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
import support.seqlock_stress as stress
from shmtf.writer import TransformStore
from support.children import Child
from support.store import S, unique_name

import shmtf
from shmtf import _core

STRESS_SECONDS = float(os.environ.get("SHMTF_STRESS_SECONDS", "6"))
STRESS_READERS = int(os.environ.get("SHMTF_STRESS_READERS", "2"))  # 2 cores: 1 writer + 2 readers


# ------------------------------------------------------------------------------ a paced writer

RUN_SECONDS = 1.5
RATE_HZ = 1000


def _pose(stamp_ns: int):
    t = stamp_ns / 1e9
    return (t, -t, 1.0), (0.0, 0.0, math.sin(t / 2), math.cos(t / 2))


def _writer(name, ready, stop):
    from shmtf.writer import TransformStore

    store = TransformStore.create(
        name=name, max_frames=16, ring_capacity=4096, name_capacity=64, cache_time_ns=2 * S
    )
    try:
        store.set_transform(
            "world", "odom", 0, (5.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0), static=True, authority="w"
        )
        stamp = 1 * S
        xyz, q = _pose(stamp)
        store.set_transform("odom", "base", stamp, xyz, q, static=False, authority="w")
        ready.set()
        period = 1.0 / RATE_HZ
        while not stop.is_set():
            stamp += S // RATE_HZ
            xyz, q = _pose(stamp)
            store.set_transform("odom", "base", stamp, xyz, q, static=False, authority="w")
            time.sleep(period)
    finally:
        store.close()
        store.unlink()


def test_lookups_during_concurrent_writes_are_never_torn():
    import shmtf

    ctx = multiprocessing.get_context("spawn")
    ready, stop = ctx.Event(), ctx.Event()
    name = unique_name()
    proc = ctx.Process(target=_writer, args=(name, ready, stop))
    proc.start()
    try:
        assert ready.wait(30), "writer did not start"
        buf = shmtf.Buffer(name=name, timeout=1.0)
        rng = np.random.default_rng(0)
        checked = extrapolated = 0
        deadline = time.monotonic() + RUN_SECONDS
        while time.monotonic() < deadline:
            latest = buf.lookup("world", "base", 0)
            stamps = [latest.stamp_ns, latest.stamp_ns - int(rng.integers(0, S))]
            for stamp in stamps:
                try:
                    got = buf.lookup("world", "base", int(stamp))
                except shmtf.ExtrapolationException:
                    extrapolated += 1  # pruned meanwhile: a legitimate answer
                    continue
                xyz, q = _pose(got.stamp_ns)
                np.testing.assert_allclose(
                    got.translation, (xyz[0] + 5.0, xyz[1], xyz[2]), rtol=0, atol=1e-9
                )
                r = np.asarray(got.rotation)
                if np.dot(r, q) < 0:
                    r = -r
                np.testing.assert_allclose(r, q, rtol=0, atol=1e-9)
                checked += 1
        assert checked > 100
        assert extrapolated < checked
    finally:
        stop.set()
        proc.join(timeout=30)
    assert proc.exitcode == 0


# ------------------------------------------------------------------------------ a full-speed writer


@pytest.fixture(scope="module")
def stress_run():
    summary = stress.run(STRESS_SECONDS, readers=STRESS_READERS)
    print(
        {k: summary[k] for k in ("checked", "bad", "unavailable", "contended")}, summary["writer"]
    )
    return summary


def test_readers_never_see_a_torn_or_mixed_transform_while_the_writer_rewrites(stress_run):
    s = stress_run
    examples = [e for r in s["readers"] for e in r["examples"] if not e.startswith("contended")]
    assert s["bad"] == 0, f"{s['bad']} torn or mixed results, e.g.:\n" + "\n".join(examples)
    # the writer really raced the readers: the ring wrapped over and over
    assert s["writer"]["stored"] >= 5_000 and s["writer"]["overwritten"] >= 4_000
    assert s["writer"]["refused"] == 0
    # and the readers really checked something of every kind
    for kind in (
        "ring copy",
        "exact one hop",
        "exact chain",
        "interpolated one hop",
        "interpolated chain",
        "latest",
        "lookup_many row",
    ):
        assert s["checked"].get(kind, 0) >= 50, (kind, s["checked"])
    assert s["checked_total"] >= 1_000


def test_a_live_writer_is_never_reported_as_contended(stress_run):
    """SegmentContendedError means "the writer died mid-write" (docs/format.md §8); a writer that
    is alive but was descheduled inside a write must not be reported so."""
    examples = [
        e for r in stress_run["readers"] for e in r["examples"] if e.startswith("contended")
    ]
    assert stress_run["contended"] == 0, "\n".join(examples)


# ------------------------------------------------------------------------------ the checks can fail


class _CoreAsBuffer:
    """The part of the Buffer surface the stress reader uses, over a bare core Reader."""

    def __init__(self, reader) -> None:
        self.reader = reader

    def lookup(self, target, source, time):
        return self.reader.lookup(target, source, time)

    def lookup_many(self, target, source, stamps):
        out_t, out_q = np.empty((len(stamps), 3)), np.empty((len(stamps), 4))
        self.reader.lookup_many(target, source, stamps, out_t, out_q)
        return out_t, out_q


def aligned_bytearray(size: int) -> tuple[bytearray, memoryview]:
    """A bytearray and a 64-byte-aligned view of ``size`` bytes inside it (the core needs it)."""
    raw = bytearray(size + 64)
    address = np.frombuffer(raw, dtype=np.uint8).ctypes.data
    offset = -address % 64
    return raw, memoryview(raw)[offset : offset + size]


def stress_segment(tamper=None) -> tuple[bytearray, memoryview]:
    """The stress writer's chain, 8 blocks in, in a bytearray; ``tamper(view)`` may damage it."""
    size = _core.segment_size(8, 16, stress.RING)
    raw, view = aligned_bytearray(size)
    _core.format(
        view,
        max_frames=8,
        ring_capacity=stress.RING,
        name_capacity=16,
        cache_time_ns=10 * S,
        incarnation=1,
        pid=1,
        created_ns=1,
    )
    writer = _core.Writer(view)
    for block in range(8):
        for i in stress.BLOCK_ORDER:
            stamp = stress.START_NS + (block * 8 + i) * stress.STEP_NS
            for k, (parent, child) in enumerate(zip(stress.PARENTS, stress.FRAMES, strict=True)):
                t, q = stress.derive(k, stamp)
                writer.set_transform(parent, child, stamp, *t, *q, False, "")
    writer.release()
    if tamper:
        tamper(view)
    return raw, view


def record_of(view, name: str) -> int:
    """Offset of the frame record named ``name`` (docs/format.md §4)."""
    stride, count = struct.unpack_from("<I", view, 36)[0], struct.unpack_from("<I", view, 100)[0]
    for i in range(count):
        record = 4096 + i * stride
        length = struct.unpack_from("<I", view, record + 20)[0]
        if bytes(view[record + 192 : record + 192 + length]) == name.encode():
            return record
    raise KeyError(name)


def run_rounds(view) -> stress.Tally:
    reader = _core.Reader(view)
    tally = stress.Tally()
    rng = stress.random.Random(0)
    for loop in range(40):
        stress.one_round(_CoreAsBuffer(reader), reader, rng, tally, loop)
    reader.release()
    return tally


def test_stress_checks_pass_on_an_intact_segment():
    _raw, view = stress_segment()
    tally = run_rounds(view)
    assert tally.bad == 0, tally.examples
    assert tally.checked["exact one hop"] == 40 and tally.checked["lookup_many row"] > 0


@pytest.mark.parametrize("field", ["translation", "rotation", "stamp"])
def test_stress_checks_catch_a_sample_mixed_from_two_stamps(field):
    """A sample of f3 whose stamp and values come from different writes must be counted bad."""

    def tamper(view):
        record = record_of(view, "f3")
        start, count = struct.unpack_from("<II", view, record + 12)
        ring = record + 256  # samples_offset for N = 16 (docs/format.md §6)
        for k in range(count):
            slot = ring + 72 * ((start + k) % stress.RING)
            stamp = struct.unpack_from("<q", view, slot)[0]
            other_t, other_q = stress.derive(2, stamp + stress.STEP_NS)
            if field == "translation":
                struct.pack_into("<d", view, slot + 16, other_t[0])
            elif field == "rotation":
                struct.pack_into("<4d", view, slot + 40, *other_q)
            else:
                struct.pack_into("<q", view, slot, stamp - stress.STEP_NS // 2)

    _raw, view = stress_segment(tamper)
    tally = run_rounds(view)
    assert tally.bad > 0


# ------------------------------------------------------------------------------ a writer that died


def test_reader_raises_contended_within_a_bound_when_a_frame_seq_is_stuck_odd():
    """A writer that died between seq = s + 1 and seq = s + 2 (a bytearray segment)."""

    def die_mid_write(view):
        record = record_of(view, "f3")
        struct.pack_into("<Q", view, record, struct.unpack_from("<Q", view, record)[0] + 1)

    _raw, view = stress_segment(die_mid_write)
    reader = _core.Reader(view)
    stamp = stress.START_NS + 60 * stress.STEP_NS  # in the ring (it holds stamps 48..63)
    calls = {
        "lookup": lambda: reader.lookup("root", "f3", stamp),
        "lookup latest": lambda: reader.lookup("root", "f3", 0),
        "lookup_many": lambda: reader.lookup_many(
            "root", "f3", np.array([stamp], dtype=np.int64), np.empty((1, 3)), np.empty((1, 4))
        ),
        "samples": lambda: reader.samples("f3"),
        "frames": reader.frames,
    }
    for what, call in calls.items():
        t0 = time.monotonic()
        with pytest.raises(shmtf.SegmentContendedError, match="f3"):
            call()
        assert time.monotonic() - t0 < 2.0, f"{what} took {time.monotonic() - t0:.2f} s"
    # canTransform answers what it cannot answer with False and the reason (issue #16)
    t0 = time.monotonic()
    ok, why = reader.can_transform("root", "f3", stamp)
    assert not ok and "f3" in why
    assert time.monotonic() - t0 < 2.0
    # the other frames stay readable
    assert tuple(reader.lookup("f1", "f2", stamp).translation) == stress.derive(1, stamp)[0]


def test_buffer_raises_contended_for_a_frame_stuck_mid_write_in_dev_shm():
    name = unique_name()
    store = TransformStore.create(name, max_frames=8, ring_capacity=8, heartbeat_hz=0)
    try:
        for k in range(1, 4):
            store.set_transform("map", "base", k * S, (k, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0))
        store.close()  # the writer is gone; its last write never finished:
        path = Path("/dev/shm") / name
        with open(path, "r+b") as f, mmap.mmap(f.fileno(), 0) as mem:
            seq = struct.unpack_from("<Q", mem, 4096)[0]  # "base" is frame id 1
            struct.pack_into("<Q", mem, 4096, seq + 1)
        with shmtf.Buffer(name=name, timeout=0.5) as buf:
            t0 = time.monotonic()
            with pytest.raises(shmtf.SegmentContendedError, match="base"):
                buf.lookup("map", "base", 2 * S)
            with pytest.raises(shmtf.SegmentContendedError):  # with a timeout: retried, bounded
                buf.lookup("map", "base", 2 * S, 0.3)
            assert time.monotonic() - t0 < 3.0
            assert isinstance(shmtf.SegmentContendedError("x"), shmtf.TransformException)
    finally:
        store.unlink()


def test_reader_waits_out_a_writer_paused_in_the_middle_of_a_write():
    """A live writer preempted between seq = s + 1 and s + 2 for 50 ms is not a dead writer.

    On a loaded host a writer can lose the CPU inside its write section for a scheduler slice or
    more; the reader must not turn that into SegmentContendedError (docs/format.md §8 reserves it
    for a writer that died).
    """
    name = unique_name()
    store = TransformStore.create(name, max_frames=8, ring_capacity=8, heartbeat_hz=0)
    holder = None
    try:
        for k in range(1, 4):
            store.set_transform("map", "base", k * S, (k, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0))
        buf = shmtf.Buffer(name=name, timeout=0.5)
        assert buf.lookup("map", "base", 2 * S).translation[0] == 2.0
        holder = Child(
            [
                sys.executable,
                "-c",
                textwrap.dedent(f"""
            import mmap, struct, sys, time
            with open('/dev/shm/{name}', 'r+b') as f, mmap.mmap(f.fileno(), 0) as mem:
                seq = struct.unpack_from('<Q', mem, 4096)[0]
                struct.pack_into('<Q', mem, 4096, seq + 1)      # enter the write section
                print('odd', flush=True)
                time.sleep(0.05)                                 # preempted
                struct.pack_into('<Q', mem, 4096, seq + 2)      # leave it, nothing changed
            """),
            ],
            events=False,
        )
        holder.wait_line("odd", timeout=30.0)
        t = buf.lookup("map", "base", 2500 * S // 1000)
        assert t.translation[0] == pytest.approx(2.5)
        buf.close()
    finally:
        if holder is not None:
            holder.stop(None, grace_s=10.0)  # it ends by itself; killed and reaped if it does not
        store.close()
        store.unlink()
