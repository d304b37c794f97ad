"""A writer and readers hammering one segment, each result checked against its own stamp.

Used by tests/core/test_concurrency.py (seconds) and bench/concurrency.py (minutes)::

    python tests/seqlock_stress.py --seconds 60 --readers 2

The writer process stores, as fast as it can, a chain ``root -> f1 -> f2 -> f3`` whose every
transform is a function of its stamp alone (:func:`derive`): translation ``(a, 2a, 3a) * s`` and a
rotation about z by ``w * s`` (``s`` the stamp in seconds, ``a`` and ``w`` per frame). Stamps step
by 1 ms and are inserted in blocks of 8 in a shuffled order, so a late stamp lands in the middle of
the ring and shifts the newer samples up; the ring holds 16 samples, so it wraps all the time.

Each reader process looks up continuously and checks every answer:

* at a stamp it saw in the ring (``Reader.samples``): a one-hop lookup must return exactly the
  stored translation (and the rotation to 1e-15: the core re-derives the quaternion from a
  matrix), and the three-hop chain must equal the composition of the derived transforms;
* half-way between two stamps: every bracket of a linear function interpolates to the same
  value, so the answer must equal ``derive`` at that time, within rounding;
* at time 0 (the latest common time) and in ``lookup_many`` batches of both kinds.

A stamp that left the ring before the lookup is an ``ExtrapolationException``: counted as
unavailable, not as an error. Anything else that does not match is a torn or mixed read.
"""

from __future__ import annotations

import argparse
import contextlib
import itertools
import json
import math
import random
import sys
import time
import uuid
from pathlib import Path
from typing import Any

import numpy as np
from shmtf.tools.tf2check.reference import through_matrix

HERE = Path(__file__).resolve()
FRAMES = ("f1", "f2", "f3")
PARENTS = ("root", "f1", "f2")
STEP_NS = 1_000_000
START_NS = 1_000_000_000
RING = 16
BLOCK_ORDER = (0, 3, 7, 1, 5, 2, 6, 4)
EXACT_ROT_TOL = 1e-15
INTERP_TOL = 1e-9


def derive(k: int, stamp_ns: int | float) -> tuple[tuple[float, float, float], tuple[float, ...]]:
    """Frame k's transform at ``stamp_ns``: a function of the stamp alone."""
    s = stamp_ns / 1e9
    a = 0.5 * (k + 1) * s
    angle = 0.2 * (k + 1) * s
    return (a, 2 * a, 3 * a), (0.0, 0.0, math.sin(angle / 2), math.cos(angle / 2))


def chain_expected(stamp_ns: int | float, hops: int = 3) -> tuple[np.ndarray, float]:
    """Translation and yaw of root <- f3 (three hops) or of f(3 - hops) <- f3, composed."""
    t = np.zeros(3)
    angle = 0.0
    for k in range(len(FRAMES) - hops, len(FRAMES)):  # compose from the top: T = T1 * T2 * T3
        tk, _q = derive(k, stamp_ns)
        c, s = math.cos(angle), math.sin(angle)
        t = t + np.array([c * tk[0] - s * tk[1], s * tk[0] + c * tk[1], tk[2]])
        angle += 0.2 * (k + 1) * stamp_ns / 1e9
    return t, angle


def yaw_of(q: np.ndarray) -> float:
    return 2.0 * math.atan2(q[2], q[3])


def angle_diff(a: float, b: float) -> float:
    return abs((a - b + math.pi) % (2 * math.pi) - math.pi)


# ------------------------------------------------------------------------------ writer


def writer_main(name: str, seconds: float) -> int:
    from shmtf.writer import TransformStore

    store = TransformStore.create(name, max_frames=8, ring_capacity=RING, name_capacity=16)
    stored = refused = 0
    try:
        # one full block first, so readers find every frame and a full ring when they start
        block = 0
        deadline = time.monotonic() + seconds
        print("ready", flush=True)
        while True:
            base = START_NS + block * 8 * STEP_NS
            for i in BLOCK_ORDER:
                stamp = base + i * STEP_NS
                for k, (parent, child) in enumerate(zip(PARENTS, FRAMES, strict=True)):
                    t, q = derive(k, stamp)
                    if store.set_transform(parent, child, stamp, t, q, authority="stress"):
                        stored += 1
                    else:
                        refused += 1
            block += 1
            if block % 16 == 0 and time.monotonic() > deadline:
                break
        counters = store.counters()
    finally:
        store.close()
    print(
        json.dumps(
            {
                "role": "writer",
                "stored": stored,
                "refused": refused,
                "blocks": block,
                "overwritten": counters["overwritten"],
            }
        ),
        flush=True,
    )
    return 0


# ------------------------------------------------------------------------------ reader


class Tally:
    def __init__(self) -> None:
        self.checked: dict[str, int] = {}
        self.unavailable = 0
        self.contended = 0  # SegmentContendedError while the writer is alive
        self.bad = 0
        self.examples: list[str] = []

    def ok(self, kind: str, n: int = 1) -> None:
        self.checked[kind] = self.checked.get(kind, 0) + n

    def fail(self, text: str) -> None:
        self.bad += 1
        if len(self.examples) < 10:
            self.examples.append(text)


def check_chain(tally: Tally, kind: str, stamp: float, t: np.ndarray, q: np.ndarray) -> None:
    want_t, want_angle = chain_expected(stamp)
    scale = max(1.0, float(np.max(np.abs(want_t))))
    if not (
        np.all(np.abs(t - want_t) <= INTERP_TOL * scale)
        and angle_diff(yaw_of(q), want_angle) <= INTERP_TOL
        and abs(q[0]) <= INTERP_TOL
        and abs(q[1]) <= INTERP_TOL
    ):
        tally.fail(
            f"{kind} at {stamp}: got t={t.tolist()} q={q.tolist()}, "
            f"want t={want_t.tolist()} yaw={want_angle % (2 * math.pi)}"
        )
    else:
        tally.ok(kind)


def reader_main(name: str, seconds: float, seed: int) -> int:
    import shmtf
    from shmtf import _core
    from shmtf.segment import open_segment

    rng = random.Random(seed)
    buf = shmtf.Buffer(name=name, timeout=10.0)
    mapping = open_segment(name)
    raw = _core.Reader(mapping.map)
    tally = Tally()
    loops = 0
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        loops += 1
        try:
            one_round(buf, raw, rng, tally, loops)
        except shmtf.SegmentContendedError as exc:
            tally.contended += 1
            if tally.contended <= 3:
                tally.examples.append(f"contended with a live writer: {exc}")
    raw.release()
    mapping.close()
    buf.close()
    print(
        json.dumps(
            {
                "role": "reader",
                "seed": seed,
                "loops": loops,
                "checked": tally.checked,
                "unavailable": tally.unavailable,
                "contended": tally.contended,
                "bad": tally.bad,
                "examples": tally.examples,
            }
        ),
        flush=True,
    )
    return 0


def one_round(buf: Any, raw: Any, rng: random.Random, tally: Tally, loops: int) -> None:
    """Copy f3's ring, then look up at its stamps, between them, at 0, and in a batch."""
    import shmtf

    extrapolation = shmtf.ExtrapolationException
    try:
        ring = raw.samples("f3")
    except KeyError:  # not written yet
        return
    if len(ring) < 6:
        return
    stamps = [s[0] for s in ring]
    # every copied ring must be sorted and self-consistent, sample by sample
    for stamp, parent, t, q in ring:
        want_t, want_q = derive(2, stamp)
        # format v2 stores tf2's read-back of the rotation (its matrix round trip)
        if parent != "f2" or tuple(t) != want_t or tuple(q) != through_matrix(want_q):
            tally.fail(f"samples(f3) holds a mixed sample at {stamp}: {t} {q}")
            break
    else:
        if any(a >= b for a, b in itertools.pairwise(stamps)):
            tally.fail(f"samples(f3) not strictly increasing: {stamps}")
        else:
            tally.ok("ring copy")
    pick = stamps[rng.randrange(2, len(stamps) - 1)]  # not the oldest: it leaves first
    # 1. one hop at an exact stamp: the stored values, exactly
    try:
        got = buf.lookup("f2", "f3", pick)
    except extrapolation:
        tally.unavailable += 1
    else:
        want_t, want_q = derive(2, pick)
        tr, rot = got.translation, got.rotation
        wq = np.array(want_q)
        rot_err = min(np.max(np.abs(rot - wq)), np.max(np.abs(rot + wq)))  # q and -q
        if tuple(tr) != want_t or got.stamp_ns != pick or rot_err > EXACT_ROT_TOL:
            tally.fail(
                f"exact f2<-f3 at {pick}: got {tr.tolist()} {rot.tolist()} want {want_t} {want_q}"
            )
        else:
            tally.ok("exact one hop")
    # 2. three hops at an exact stamp
    try:
        got = buf.lookup("root", "f3", pick)
    except extrapolation:
        tally.unavailable += 1
    else:
        check_chain(tally, "exact chain", pick, got.translation, got.rotation)
    # 3. half-way between two stamps (any bracket: the derivation is linear)
    mid = pick + STEP_NS // 2 + rng.randrange(-STEP_NS // 4, STEP_NS // 4)
    for target, hops in (("f2", 1), ("root", 3)):
        try:
            got = buf.lookup(target, "f3", mid)
        except extrapolation:
            tally.unavailable += 1
            continue
        if hops == 3:
            check_chain(tally, "interpolated chain", mid, got.translation, got.rotation)
        else:
            want_t, want_q = derive(2, mid)
            if (
                np.max(np.abs(got.translation - want_t)) > INTERP_TOL * max(1.0, want_t[2])
                or angle_diff(yaw_of(got.rotation), yaw_of(np.array(want_q))) > INTERP_TOL
            ):
                tally.fail(
                    f"interpolated f2<-f3 at {mid}: got {got.translation.tolist()} "
                    f"{got.rotation.tolist()} want {want_t} {want_q}"
                )
            else:
                tally.ok("interpolated one hop")
    # 4. latest common time: the answer's stamp says which samples it used
    try:
        got = buf.lookup("root", "f3", 0)
    except extrapolation:
        tally.unavailable += 1
    else:
        check_chain(tally, "latest", got.stamp_ns, got.translation, got.rotation)
    # 5. a batch of exact and interpolated stamps
    if loops % 4 == 0:
        batch = np.array(
            sorted({*stamps[3:-1], *(s + STEP_NS // 3 for s in stamps[3:-2])}), dtype=np.int64
        )
        try:
            out_t, out_q = buf.lookup_many("root", "f3", batch)
        except extrapolation:
            tally.unavailable += 1
        else:
            before = tally.bad
            for i, stamp in enumerate(batch):
                check_chain(tally, "lookup_many row", int(stamp), out_t[i], out_q[i])
                if tally.bad > before:
                    break


# ------------------------------------------------------------------------------ orchestration


def run(seconds: float, readers: int = 2, name: str | None = None) -> dict[str, Any]:
    """Run one writer and ``readers`` readers for ``seconds``; return their merged reports."""
    import posix_ipc

    from support.children import Child

    name = name or f"shmtf_test_{uuid.uuid4().hex[:16]}"
    base = [sys.executable, str(HERE)]

    def spawn(role: str, *args: str) -> Child:
        return Child([*base, role, *args], name=role, events=False)

    writer = spawn("writer", "--name", name, "--seconds", str(seconds + 1.0))
    procs = [writer]
    try:
        writer.wait_line(lambda line: line.strip() == "ready", timeout=60.0)
        procs += [
            spawn("reader", "--name", name, "--seconds", str(seconds), "--seed", str(i))
            for i in range(readers)
        ]
        reports = []
        for p in procs:
            code = p.wait_exit(seconds * 4 + 60)
            if code != 0:
                raise RuntimeError(p.why(f"exited with {code}"))
            reports.append(json.loads(p.text("out").strip().splitlines()[-1]))
    finally:
        for p in procs:
            p.kill()
        with contextlib.suppress(posix_ipc.ExistentialError):
            posix_ipc.unlink_shared_memory("/" + name)
    summary: dict[str, Any] = {"seconds": seconds, "writer": reports[0], "readers": reports[1:]}
    checked: dict[str, int] = {}
    for r in reports[1:]:
        for k, v in r["checked"].items():
            checked[k] = checked.get(k, 0) + v
    summary["checked"] = checked
    summary["checked_total"] = sum(checked.values())
    summary["bad"] = sum(r["bad"] for r in reports[1:])
    summary["unavailable"] = sum(r["unavailable"] for r in reports[1:])
    summary["contended"] = sum(r["contended"] for r in reports[1:])
    return summary


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("role", nargs="?", choices=("writer", "reader", "run"), default="run")
    ap.add_argument("--name", default=None)
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--readers", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    if args.role == "writer":
        return writer_main(args.name, args.seconds)
    if args.role == "reader":
        return reader_main(args.name, args.seconds, args.seed)
    summary = run(args.seconds, args.readers, args.name)
    print(json.dumps(summary, indent=1))
    return 1 if summary["bad"] or summary["contended"] else 0


if __name__ == "__main__":
    sys.exit(main())
