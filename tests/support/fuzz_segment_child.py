"""Fuzz the C reader with damaged segments; a child process of tests/core/test_segment_fuzz.py.

    python tests/support/fuzz_segment_child.py --seed 7 --seconds 10 --status /tmp/s.txt
    python tests/support/fuzz_segment_child.py --seed 7 --case 1234        # replay one case

Every case starts from a golden segment (tests/golden/*.bin) copied into a page-aligned anonymous
mapping and damages it in one of these ways:

* ``header``: typed or raw random values written into header fields, before the reader opens it;
* ``frames``: the same for frame record fields, names, authorities and ring slots;
* ``live``: a reader is opened and used first, then the header and frame records are damaged
  under it, as a broken or hostile writer could do to a live mapping (seq words are bumped by 2
  so the reader's cached copies are invalidated, as a writer's seqlock would);
* ``truncated``: every prefix length class (empty, inside the header, the header alone, inside a
  frame record, inside a ring slot, one byte short);
* ``foreign``: random bytes, zeros, another magic, another format version, a misaligned copy.

The reader is then driven through its whole surface. Each call must either answer or raise a
``SegmentError`` or ``TransformException``; anything else is recorded as unexpected, and a crash
kills this process (the parent reports the seed and the case, written to ``--status`` before each
case runs). For ``header`` cases the C reader's accept/refuse decision is also compared with the
spec decoder's (tests/format_decoder.py).

The last line of stdout is a JSON summary.
"""

from __future__ import annotations

import argparse
import faulthandler
import json
import mmap
import os
import random
import struct
import sys
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # tests/, for `support`

import numpy as np

import support.format_decoder as fd
from shmtf import _core
from shmtf.errors import SegmentError, TransformException
from support.paths import GOLDEN

ALLOWED = (SegmentError, TransformException)
# what a builtin_interfaces/Time carries (the fallbacks let this replay against older builds)
STAMP_MIN = getattr(_core, "STAMP_MIN", -(2**31) * 10**9)
STAMP_MAX = getattr(_core, "STAMP_MAX", 2**31 * 10**9 - 1)
BASES = {name: (GOLDEN / f"{name}.bin").read_bytes() for name in ("tree", "wrapped")}
_LAYOUTS: dict[str, Any] = {}
KINDS = ("header", "frames", "live", "truncated", "foreign")

# (offset, struct code) of every header field (docs/format.md §3) and frame field (§4).
HEADER_FIELDS = (
    [
        (8, "I"),
        (12, "I"),
        (16, "Q"),
        (24, "I"),
        (28, "I"),
        (32, "I"),
        (36, "I"),
        (40, "Q"),
        (48, "q"),
        (56, "Q"),
        (64, "I"),
        (68, "I"),
        (72, "Q"),
        (80, "Q"),
        (88, "q"),
        (96, "I"),
        (100, "I"),
        (104, "Q"),
        (112, "Q"),
        (120, "Q"),
        (128, "Q"),
    ]
    + [(136 + 8 * i, "Q") for i in range(16)]
    + [(264, "I"), (272, "Q")]
)
FRAME_FIELDS = [
    (8, "I"),
    (12, "I"),
    (16, "I"),
    (20, "I"),
    (24, "Q"),
    (32, "Q"),
    (40, "I"),
    (44, "I"),
    (176, "Q"),
]
SAMPLE_FIELDS = [(0, "q"), (8, "I"), (12, "I")] + [(16 + 8 * i, "d") for i in range(7)]
BITS = {"I": 32, "Q": 64, "q": 64}


class Layout:
    def __init__(self, data: bytes) -> None:
        h = fd.decode_header(data)
        self.size = len(data)
        self.f, self.r, self.n = h["max_frames"], h["ring_capacity"], h["name_capacity"]
        self.fc = h["frame_count"]
        self.stride = h["frame_stride"]
        self.samples = fd.samples_offset(self.n)
        frames = fd.decode(data)["frames"]
        self.stamps = sorted({s["stamp_ns"] for f in frames for s in f["samples"]})
        self.names = [f["name"] for f in frames]
        # (parent, child, first stamp, last stamp) of each frame with two samples or more:
        # a sweep over that span is what the batch kernel answers
        self.spans = [
            (
                frames[f["samples"][0]["parent"] - 1]["name"],
                f["name"],
                f["samples"][0]["stamp_ns"],
                f["samples"][-1]["stamp_ns"],
            )
            for f in frames
            if len(f["samples"]) >= 2 and 0 < f["samples"][0]["parent"] <= len(frames)
        ]

    def frame(self, i: int) -> int:
        return 4096 + i * self.stride


def interesting_int(rng: random.Random, code: str, lay: Layout) -> int:
    bits = BITS[code]
    pool = [
        0,
        1,
        2,
        3,
        7,
        8,
        63,
        64,
        4095,
        4096,
        lay.f,
        lay.f + 1,
        lay.fc,
        lay.fc + 1,
        lay.r,
        lay.r - 1,
        lay.r + 1,
        lay.n,
        lay.n + 1,
        lay.stride,
        lay.size,
        2**20,
        2**20 + 1,
        2**31 - 1,
        2**31,
        2**32 - 1,
    ]
    if bits == 64:
        pool += [2**63 - 1, 2**63, 2**64 - 1, *lay.stamps[:3]]
        pool += [
            STAMP_MAX,
            STAMP_MAX + 1,
            STAMP_MIN % 2**64,
            (STAMP_MIN - 1) % 2**64,
            2**62 + 1,
            (-(2**62) - 1) % 2**64,
        ]
    choice = rng.random()
    if choice < 0.6:
        v = rng.choice(pool)
    elif choice < 0.8:
        v = rng.getrandbits(bits)
    else:
        v = rng.randrange(0, 2 * max(lay.f, lay.r, 16))
    v %= 2**bits
    if code == "q" and v >= 2**63:
        v -= 2**64
    return v


def interesting_float(rng: random.Random) -> float:
    return rng.choice(
        [
            0.0,
            -0.0,
            1.0,
            -1.0,
            0.5,
            1e-310,
            1e308,
            -1e308,
            float("inf"),
            float("-inf"),
            float("nan"),
            rng.uniform(-10, 10),
            rng.uniform(-1e6, 1e6),
        ]
    )


def put(mem: mmap.mmap, off: int, code: str, rng: random.Random, lay: Layout) -> None:
    if code == "d":
        struct.pack_into("<d", mem, off, interesting_float(rng))
    elif code == "q" and rng.random() < 0.5 and lay.stamps:
        struct.pack_into("<q", mem, off, rng.choice(lay.stamps) + rng.choice((-1, 0, 1)))
    else:
        struct.pack_into("<" + code, mem, off, interesting_int(rng, code, lay))


def raw(mem: mmap.mmap, lo: int, hi: int, rng: random.Random) -> None:
    off = rng.randrange(lo, hi)
    n = min(rng.choice((1, 1, 2, 4, 8, 16)), hi - off)
    mem[off : off + n] = rng.randbytes(n)


def damage_header(mem: mmap.mmap, rng: random.Random, lay: Layout) -> None:
    for _ in range(rng.choice((1, 1, 1, 2, 3))):
        if rng.random() < 0.8:
            off, code = rng.choice(HEADER_FIELDS)
            put(mem, off, code, rng, lay)
        else:
            raw(mem, 0, 4096, rng)


def damage_live_header(mem: mmap.mmap, rng: random.Random, lay: Layout) -> None:
    """The header words a reader re-reads after opening: frame_count and state."""
    off = rng.choice((68, 100, 100))
    put(mem, off, "I", rng, lay)


def damage_parents(mem: mmap.mmap, rng: random.Random, lay: Layout, touched: set[int]) -> None:
    """Parent ids of the samples of a frame: the reader follows them to other records."""
    i = rng.randrange(max(lay.fc, 1))
    touched.add(i)
    base = lay.frame(i) + lay.samples
    for pos in range(lay.r):
        if rng.random() < 0.7:
            put(mem, base + 72 * pos + 8, "I", rng, lay)


def damage_frames(mem: mmap.mmap, rng: random.Random, lay: Layout, touched: set[int]) -> None:
    for _ in range(rng.choice((1, 1, 2, 3, 5))):
        i = rng.randrange(lay.fc) if lay.fc and rng.random() < 0.9 else rng.randrange(lay.f)
        touched.add(i)
        base = lay.frame(i)
        what = rng.random()
        if what < 0.35:
            off, code = rng.choice(FRAME_FIELDS)
            put(mem, base + off, code, rng, lay)
        elif what < 0.75:
            off, code = rng.choice(SAMPLE_FIELDS)
            put(mem, base + lay.samples + 72 * rng.randrange(lay.r) + off, code, rng, lay)
        elif what < 0.82:
            raw(mem, base + 48, base + 176, rng)  # authority, other authority
        elif what < 0.9:
            raw(mem, base + 192, base + 192 + lay.n, rng)  # name
        elif what < 0.99:
            raw(mem, base, base + lay.stride, rng)
        else:  # an odd seq: the frame looks mid-write forever (contended)
            seq = struct.unpack_from("<Q", mem, base)[0]
            struct.pack_into("<Q", mem, base, seq | 1)


def bump_seqs(mem: mmap.mmap, lay: Layout, touched: set[int]) -> None:
    for i in touched:
        base = lay.frame(i)
        seq = struct.unpack_from("<Q", mem, base)[0]
        struct.pack_into("<Q", mem, base, (seq + 2) % 2**64)


class Run:
    def __init__(self) -> None:
        self.calls = 0
        self.answers = 0
        self.errors: dict[str, int] = {}
        self.unexpected: list[dict[str, Any]] = []
        self.case = -1

    def call(self, what: str, fn, *args):
        self.calls += 1
        try:
            out = fn(*args)
        except ALLOWED as exc:
            name = type(exc).__name__
            self.errors[name] = self.errors.get(name, 0) + 1
            return None
        except Exception as exc:  # this is what the fuzz is looking for
            if len(self.unexpected) < 50:
                self.unexpected.append({"case": self.case, "call": what, "error": repr(exc)[:300]})
            return None
        self.answers += 1
        return out


def exercise(run: Run, reader: Any, rng: random.Random, lay: Layout) -> None:
    run.call("header", reader.header)
    run.call("state", reader.state)
    run.call("clock", reader.clock)
    # the reader may refuse to list names after damage; the undamaged names still reach its cache
    names = run.call("frame_names", reader.frame_names)
    if names is None:
        names = lay.names
    run.call("frames", reader.frames)
    run.call("all_frames_as_string", reader.all_frames_as_string)
    for name in names[:12]:
        run.call(f"samples({name!r})", reader.samples, name)
    pool = [*names, "", "/map", "nope"]
    # the whole int64 range, extremes and the ends of a ROS stamp's range included
    times = [
        0,
        1,
        -1,
        2**63 - 1,
        -(2**63),
        rng.getrandbits(64) - 2**63,
        STAMP_MAX,
        STAMP_MAX + 1,
        STAMP_MIN,
        STAMP_MIN - 1,
        *rng.sample(lay.stamps, min(4, len(lay.stamps))),
    ]
    if len(lay.stamps) >= 2:
        times.append(rng.randrange(lay.stamps[0], lay.stamps[-1]))
    for _ in range(8):
        a, b = rng.choice(pool), rng.choice(pool)
        t = rng.choice(times)
        run.call(f"lookup({a!r}, {b!r}, {t})", reader.lookup, a, b, t)
        run.call("can_transform", reader.can_transform, a, b, t)
    if names:
        a, b = rng.choice(names), rng.choice(names)
        # a few odd times, or a sweep over one frame's span, which the batch kernel answers
        picks = [rng.choice(times) for _ in range(4)]
        if lay.spans and rng.random() < 0.8:
            a, b, lo, hi = rng.choice(lay.spans)
            picks = [lo + (hi - lo) * i // 15 for i in range(16)] + picks[: rng.randrange(2)]
        stamps = np.array(picks, dtype=np.int64)
        out_t, out_q = np.empty((len(stamps), 3)), np.empty((len(stamps), 4))
        run.call("lookup_many", reader.lookup_many, a, b, stamps, out_t, out_q)
        pts, out = np.ones((len(stamps), 3)), np.empty((len(stamps), 3))
        run.call("transform_points", reader.transform_points, a, b, stamps, pts, out)
        c = rng.choice(names)
        run.call("lookup_full", reader.lookup_full, a, rng.choice(times), b, rng.choice(times), c)


def spec_accepts(data: bytes) -> bool:
    """What docs/format.md §10 says a reader accepts when opening (header, frame count, names)."""
    try:
        h = fd.decode_header(data)
        for i in range(h["frame_count"]):
            base = 4096 + i * h["frame_stride"]
            n = struct.unpack_from("<I", data, base + 20)[0]
            if n > h["name_capacity"]:
                return False
            data[base + 192 : base + 192 + n].decode("utf-8")
    except (fd.FormatError, UnicodeDecodeError):
        return False
    return True


def aligned(data: bytes, length: int | None = None) -> mmap.mmap | bytes:
    length = len(data) if length is None else length
    if length == 0:
        return b""
    mem = mmap.mmap(-1, length)
    mem[:] = data[:length]
    return mem


def open_reader(run: Run, buf: Any, label: str):
    run.calls += 1
    try:
        return _core.Reader(buf), None
    except ALLOWED as exc:
        run.errors[type(exc).__name__] = run.errors.get(type(exc).__name__, 0) + 1
        return None, exc
    except Exception as exc:  # anything else is a finding
        run.unexpected.append(
            {"case": run.case, "call": f"Reader({label})", "error": repr(exc)[:300]}
        )
        return None, exc


def one_case(run: Run, seed: int, i: int, stats: dict[str, Any]) -> None:
    rng = random.Random(f"{seed}-{i}")
    kind = KINDS[i % len(KINDS)]
    base_name = rng.choice(sorted(BASES))
    data = BASES[base_name]
    if base_name not in _LAYOUTS:
        _LAYOUTS[base_name] = Layout(data)
    lay = _LAYOUTS[base_name]
    stats["kinds"][kind] = stats["kinds"].get(kind, 0) + 1
    if kind in ("header", "frames"):
        mem = aligned(data)
        touched: set[int] = set()
        if kind == "header":
            damage_header(mem, rng, lay)
        else:
            damage_frames(mem, rng, lay, touched)
        reader, _err = open_reader(run, mem, kind)
        if kind == "header" and (reader is not None) != spec_accepts(bytes(mem)):
            stats["parity"].append({"case": i, "c_accepts": reader is not None})
        if reader is not None:
            stats["opened"] += 1
            exercise(run, reader, rng, lay)
    elif kind == "live":
        mem = aligned(data)
        reader, _err = open_reader(run, mem, kind)
        assert reader is not None, "a golden segment must open"
        exercise(run, reader, rng, lay)  # warm the name cache and the cursors
        touched = set()
        if rng.random() < 0.5:
            damage_live_header(mem, rng, lay)
        elif rng.random() < 0.5:
            damage_header(mem, rng, lay)
        if rng.random() < 0.4:
            damage_parents(mem, rng, lay, touched)
        if rng.random() < 0.8:
            damage_frames(mem, rng, lay, touched)
        if rng.random() < 0.9:
            bump_seqs(mem, lay, touched)
        exercise(run, reader, rng, lay)
        stats["opened"] += 1
    elif kind == "truncated":
        cut = rng.choice(
            (
                0,
                rng.randrange(1, 4096),
                4096,
                rng.randrange(4097, lay.size),
                lay.frame(rng.randrange(lay.f)) + rng.randrange(1, lay.stride),
                lay.frame(0) + lay.samples + rng.randrange(1, 72),
                lay.size - 1,
            )
        )
        reader, err = open_reader(run, aligned(data, cut), f"truncated to {cut}")
        key = "accepted" if reader is not None else type(err).__name__
        stats["truncated"][key] = stats["truncated"].get(key, 0) + 1
    else:
        choice = rng.randrange(6)
        if choice == 0:
            blob = rng.randbytes(rng.choice((0, 8, 100, 4096, lay.size, lay.size * 2)))
        elif choice == 1:
            blob = bytes(rng.choice((8, 4096, lay.size)))
        elif choice == 2:
            blob = rng.choice((b"SHMTFSEH", b"shmtfseg", b"\x7fELF\x02\x01\x01\x00")) + data[8:]
        elif choice == 3:
            blob = data[:8] + struct.pack("<I", rng.choice((0, 1, 3, 2**32 - 1))) + data[12:]
        elif choice == 4:
            blob = b"SHMTFSEG" + rng.randbytes(lay.size - 8)
        else:
            blob = None
        if blob is None:  # the golden bytes, 8 bytes off alignment
            mem = mmap.mmap(-1, lay.size + 8)
            mem[8:] = data
            buf = memoryview(mem)[8:]
            reader, err = open_reader(run, buf, "misaligned")
            key = "misaligned:" + ("accepted" if reader is not None else type(err).__name__)
            if reader is not None:
                exercise(run, reader, rng, lay)
                reader.release()
            buf.release()
        else:
            reader, err = open_reader(run, aligned(blob), "foreign")
            key = f"foreign{choice}:" + ("accepted" if reader is not None else type(err).__name__)
            if reader is not None:
                exercise(run, reader, rng, lay)
        stats["foreign"][key] = stats["foreign"].get(key, 0) + 1


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seed", type=int, required=True)
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--max-cases", type=int, default=10**9)
    ap.add_argument("--case", type=int, default=None, help="replay this one case")
    ap.add_argument("--status", default=None, help="file that holds the case being run")
    args = ap.parse_args()
    faulthandler.enable()
    status = os.open(args.status, os.O_WRONLY | os.O_CREAT | os.O_TRUNC) if args.status else -1
    run = Run()
    stats: dict[str, Any] = {"kinds": {}, "opened": 0, "parity": [], "truncated": {}, "foreign": {}}
    cases = [args.case] if args.case is not None else range(args.max_cases)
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
    summary = {
        "seed": args.seed,
        "cases": done,
        "calls": run.calls,
        "answers": run.answers,
        "errors": run.errors,
        "unexpected": run.unexpected,
        **stats,
    }
    print(json.dumps(summary))
    return 0


if __name__ == "__main__":
    sys.exit(main())
