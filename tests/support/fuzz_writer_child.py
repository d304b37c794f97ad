"""Fuzz the C writer on damaged segments; a child process of tests/writer/test_writer_fuzz.py.

    python tests/support/fuzz_writer_child.py --seed 7 --seconds 10 --status /tmp/s.txt
    python tests/support/fuzz_writer_child.py --seed 7 --case 1234        # replay one case

Every case copies a golden segment (tests/golden/*.bin) into a writable page-aligned mapping,
damages it as fuzz_segment_child.py does (header fields, frame records, ring slots, names,
authorities, parents; before the writer attaches, or under a writer already attached), often
with the ring indices (start, count) of a frame put out of range, then
drives ``_core.Writer`` through its whole surface: ``set_transform`` with stamps drawn from the
whole int64 range (extremes included), odd names, floats and authorities; ``ingest_cdr`` with
serialized TFMessages whose ``sec``/``nanosec`` span int32/uint32, cut short or with flipped
bytes; ``clear``, ``heartbeat``, ``count_message``, ``header``; a second ``__init__``, on a good
or a damaged buffer, and ``release``. Each call must answer or raise one of the errors its
contract names (``SegmentError``, ``MalformedMessageError``, ``ValueError``, ``TypeError``,
``BufferError``);
anything else is recorded as unexpected, and a crash kills this process (the parent reports the
seed and the case, written to ``--status`` before each case runs). A reader then opens what the
writer left and is driven through its surface (tests/support/fuzz_segment_child.py's ``exercise``).

The last line of stdout is a JSON summary.
"""

from __future__ import annotations

import argparse
import faulthandler
import json
import os
import random
import struct
import sys
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # tests/, for `support`

import support.fuzz_segment_child as fz
from shmtf import _core
from shmtf.errors import MalformedMessageError, SegmentError
from support import cdr

# BufferError: a second __init__ on a read-only buffer (bytes) is refused by the buffer protocol
WRITER_ALLOWED = (SegmentError, MalformedMessageError, ValueError, TypeError, BufferError)
# what a builtin_interfaces/Time carries (the fallbacks let this replay against older builds)
STAMP_MIN = getattr(_core, "STAMP_MIN", -(2**31) * 10**9)
STAMP_MAX = getattr(_core, "STAMP_MAX", 2**31 * 10**9 - 1)
INT64_MIN, INT64_MAX = -(2**63), 2**63 - 1


def any_stamp(rng: random.Random, lay: fz.Layout) -> int:
    """A stamp from the whole int64 range: extremes, the ROS range's ends, near the data, any."""
    pick = rng.random()
    if pick < 0.3:
        return rng.choice(
            [
                INT64_MIN,
                INT64_MIN + 1,
                INT64_MAX,
                INT64_MAX - 1,
                STAMP_MIN,
                STAMP_MIN - 1,
                STAMP_MIN + 1,
                STAMP_MAX,
                STAMP_MAX + 1,
                STAMP_MAX - 1,
                0,
                1,
                -1,
                2**62 + 1,
                -(2**62) - 1,
                2**63,
                -(2**63) - 1,
            ]
        )
    if pick < 0.5:
        return rng.getrandbits(64) - 2**63
    if pick < 0.6:
        return rng.randrange(STAMP_MIN, STAMP_MAX + 1)
    base = rng.choice(lay.stamps) if lay.stamps else 0
    return base + rng.randrange(-3 * 10**9, 3 * 10**9)


def any_name(rng: random.Random, lay: fz.Layout) -> Any:
    pick = rng.random()
    if pick < 0.6 and lay.names:
        return rng.choice(lay.names)
    return rng.choice(
        [
            "",
            "/",
            "/map",
            "n" * lay.n,
            "n" * (lay.n + 1),
            "é" * (lay.n // 2 + 1),
            "x\0y",
            "\udcff",
            f"new{rng.randrange(40)}",
            b"map",
            7,
        ]
    )


def any_authority(rng: random.Random) -> Any:
    return rng.choice(
        ["", "node", "é" * 40, "a" * 63, "a" * 64, "a" * 200, "x\0y", "\udcff", b"\xff", None]
    )


def any_float(rng: random.Random) -> float:
    return fz.interesting_float(rng) if rng.random() < 0.3 else rng.uniform(-1.0, 1.0)


def tfmessage(rng: random.Random, lay: fz.Layout) -> bytes:
    """A serialized TFMessage (little- or big-endian CDR, ``support.cdr``), sometimes damaged."""
    big = rng.random() < 0.2
    transforms = []
    for _ in range(rng.randrange(6)):
        sec = rng.choice([-(2**31), 2**31 - 1, 0, 1, rng.randrange(-(2**31), 2**31)])
        nsec = rng.choice([0, 999_999_999, 10**9, 2**32 - 1, rng.randrange(2**32)])
        names = [rng.choice(lay.names or ["a"]), f"c{rng.randrange(30)}"]
        rng.shuffle(names)
        parent, child = (
            s if rng.random() < 0.9 else rng.choice(["", "\udcff", "n" * 300]) for s in names
        )
        q = [any_float(rng) for _ in range(4)] if rng.random() < 0.2 else [0, 0, 0, 1]
        xyz = [any_float(rng) for _ in range(3)]
        transforms.append((sec, nsec, parent, child, xyz, q))
    data = bytearray(cdr.tfmessage(transforms, big_endian=big))
    what = rng.random()
    if what < 0.15 and data:
        data = data[: rng.randrange(len(data))]
    elif what < 0.3 and len(data) > 4:
        for _ in range(rng.choice((1, 2, 4))):
            data[rng.randrange(len(data))] = rng.randrange(256)
    return bytes(data)


def damage_ring_indices(mem: Any, rng: random.Random, lay: fz.Layout, touched: set[int]) -> None:
    """start/count of a frame the writer inserts into: the words it indexes its ring with."""
    i = rng.randrange(max(lay.fc, 1))
    touched.add(i)
    off = rng.choice((12, 16))  # F_START, F_COUNT
    value = rng.choice((lay.r, lay.r + 1, 2 * lay.r, 2**20, 2**31, 2**32 - 1, rng.getrandbits(32)))
    struct.pack_into("<I", mem, lay.frame(i) + off, value)


def writer_ops(run: fz.Run, w: Any, rng: random.Random, lay: fz.Layout, other: Any) -> None:
    for _ in range(rng.randrange(5, 40)):
        op = rng.random()
        if op < 0.55:
            args = (
                any_name(rng, lay),
                any_name(rng, lay),
                any_stamp(rng, lay),
                *[any_float(rng) for _ in range(3)],
                *([0.0, 0.0, 0.0, 1.0] if rng.random() < 0.7 else [any_float(rng)] * 4),
                rng.random() < 0.2,
                any_authority(rng),
            )
            call(run, "set_transform", w.set_transform, *args)
        elif op < 0.8:
            call(
                run,
                "ingest_cdr",
                w.ingest_cdr,
                tfmessage(rng, lay),
                rng.random() < 0.2,
                any_authority(rng),
                [],
            )
        elif op < 0.85:
            call(run, "clear", w.clear)
        elif op < 0.9:
            call(run, "heartbeat", w.heartbeat, any_stamp(rng, lay), rng.randrange(3))
        elif op < 0.93:
            call(run, "count_message", w.count_message)
        elif op < 0.96:
            call(run, "header", w.header)
        elif op < 0.98:
            call(run, "__init__", w.__init__, rng.choice((other, bytearray(4096), b"")))
        else:
            call(run, "release", w.release)


def call(run: fz.Run, what: str, fn: Any, *args: Any) -> Any:
    run.calls += 1
    try:
        out = fn(*args)
    except WRITER_ALLOWED as exc:
        run.errors[type(exc).__name__] = run.errors.get(type(exc).__name__, 0) + 1
        return None
    except Exception as exc:  # what the fuzz is looking for
        if len(run.unexpected) < 50:
            run.unexpected.append({"case": run.case, "call": what, "error": repr(exc)[:300]})
        return None
    run.answers += 1
    return out


def one_case(run: fz.Run, seed: int, i: int, stats: dict[str, Any]) -> None:
    rng = random.Random(f"w{seed}-{i}")
    base_name = rng.choice(sorted(fz.BASES))
    data = fz.BASES[base_name]
    if base_name not in fz._LAYOUTS:
        fz._LAYOUTS[base_name] = fz.Layout(data)
    lay = fz._LAYOUTS[base_name]
    mem, other = fz.aligned(data), fz.aligned(data)
    kind = rng.choice(("before", "before", "under", "clean"))
    stats["kinds"][kind] = stats["kinds"].get(kind, 0) + 1
    touched: set[int] = set()
    if kind == "before":
        if rng.random() < 0.3:
            fz.damage_header(mem, rng, lay)
        if rng.random() < 0.4:
            fz.damage_parents(mem, rng, lay, touched)
        fz.damage_frames(mem, rng, lay, touched)
        if rng.random() < 0.5:
            damage_ring_indices(mem, rng, lay, touched)
    if rng.random() < 0.3:  # the second buffer a re-__init__ may move to is damaged too
        fz.damage_frames(other, rng, lay, set())
    run.calls += 1
    try:
        w = _core.Writer(mem)
    except SegmentError:
        stats["refused"] += 1
        return
    stats["attached"] += 1
    writer_ops(run, w, rng, lay, other)
    if kind == "under":
        fz.damage_frames(mem, rng, lay, touched)
        if rng.random() < 0.5:
            damage_ring_indices(mem, rng, lay, touched)
        fz.bump_seqs(mem, lay, touched)
        writer_ops(run, w, rng, lay, other)
    w.release()
    for buf in (mem, other):
        reader, _err = fz.open_reader(run, buf, "after the writer")
        if reader is not None:
            fz.exercise(run, reader, rng, lay)
            reader.release()


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seed", type=int, required=True)
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--case", type=int, default=None, help="replay this one case")
    ap.add_argument("--status", default=None, help="file that holds the case being run")
    args = ap.parse_args()
    faulthandler.enable()
    status = os.open(args.status, os.O_WRONLY | os.O_CREAT | os.O_TRUNC) if args.status else -1
    run = fz.Run()
    stats: dict[str, Any] = {"kinds": {}, "attached": 0, "refused": 0}
    cases = [args.case] if args.case is not None else range(10**9)
    deadline = time.monotonic() + args.seconds
    done = 0
    for i in cases:
        if args.case is None and time.monotonic() > deadline:
            break
        run.case = i
        if status >= 0:
            os.pwrite(status, f"{i:12d}\n".encode(), 0)
        one_case(run, args.seed, i, stats)
        done += 1
    print(
        json.dumps(
            {
                "seed": args.seed,
                "cases": done,
                "calls": run.calls,
                "answers": run.answers,
                "errors": run.errors,
                "unexpected": run.unexpected,
                **stats,
            }
        )
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
