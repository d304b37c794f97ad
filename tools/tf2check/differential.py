"""Differential test of shmtf and the reference model against real tf2, on random scenarios.

Run with the interpreter of the environment that holds the tf2 build::

    SHMTF_TF2_PREFIX=/path/to/tf2-build \\
        /path/to/tf2-build/venv/bin/python -m shmtf.tools.tf2check.differential --queries 100000

Every scenario (see ``scenario.py``) is applied to real tf2 (tf2_py's BufferCore), to shmtf (a
TransformStore on a fresh segment, read by a Buffer) and to ``shmtf.tools.tf2check.reference``. Each
query's outcome on shmtf and on the model is compared with tf2's (``compare.py``). The run
prints one summary line (queries, differences by kind), a breakdown by side, profile and query
kind, and the first ``--show`` differences in detail, each with the command that replays its
scenario. It exits 1 on any difference, 2 when the tf2 build cannot be used.
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import os
import sys
import tempfile
import time
from collections import Counter
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TextIO

from shmtf.tools.tf2check.compare import TOL, difference
from shmtf.tools.tf2check.locate import PREFIX_ENV, locate_build
from shmtf.tools.tf2check.scenario import PROFILES, QUERY_KINDS, Scenario, make_scenario
from shmtf.tools.tf2check.sides import (
    LocalSide,
    OverlaySide,
    ReferenceSide,
    ShmtfSide,
    Side,
    Tf2Side,
    load_reference,
)

__all__ = ["Difference", "main", "run"]

Op = tuple[Any, ...]


@dataclass
class Difference:
    """One query where a side's outcome is not tf2's."""

    side: str
    kind: str
    scenario: Scenario
    step: int
    op: Op
    tf2: Any
    got: Any


@dataclass
class Tally:
    """What a run counted."""

    scenarios: int = 0
    queries: int = 0
    batch_stamps: int = 0
    sets: int = 0
    by_query: Counter[str] = None  # type: ignore[assignment]
    diffs: Counter[tuple[str, str]] = None  # type: ignore[assignment]
    by_profile: Counter[tuple[str, str]] = None  # type: ignore[assignment]
    by_query_kind: Counter[tuple[str, str, str]] = None  # type: ignore[assignment]
    tf2_outcomes: Counter[str] = None  # type: ignore[assignment]

    def __post_init__(self) -> None:
        self.tf2_outcomes = Counter()
        self.by_query = Counter()
        self.diffs = Counter()
        self.by_profile = Counter()
        self.by_query_kind = Counter()


@contextlib.contextmanager
def _stderr_to(path: Path) -> Iterator[TextIO]:
    """Send fd 2 (where tf2 logs its refusals) to ``path``; yield a stream on the real stderr."""
    sys.stderr.flush()
    saved = os.dup(2)
    with open(path, "w") as log:
        os.dup2(log.fileno(), 2)
    real = os.fdopen(os.dup(saved), "w", buffering=1)
    old = sys.stderr
    sys.stderr = real
    try:
        yield real
    finally:
        sys.stderr = old
        real.close()
        os.dup2(saved, 2)
        os.close(saved)


def _run_scenario(
    scenario: Scenario,
    sides: list[Side],
    tf2: Tf2Side,
    tally: Tally,
    out: list[Difference],
    trace: TextIO | None,
) -> None:
    for step, op in enumerate(scenario.ops):
        expected = tf2.apply(op)
        if op[0] in QUERY_KINDS:
            tally.queries += 1
            tally.by_query[op[0]] += 1
            if op[0] == "many":
                tally.batch_stamps += len(op[3])
            tally.tf2_outcomes[_outcome_name(expected)] += 1
        elif op[0] == "set":
            tally.sets += 1
        if trace is not None:
            trace.write(f"{step:4d} {op!r}\n       tf2: {expected!r}\n")
        for side in sides:
            got = side.normalize(expected, side.apply(op))
            kind = difference(expected, got)
            if trace is not None and got != expected:
                trace.write(f"       {side.name}: {got!r}{'  <-- ' + kind if kind else ''}\n")
            if kind is None:
                continue
            tally.diffs[(side.name, kind)] += 1
            tally.by_profile[(side.name, scenario.profile)] += 1
            tally.by_query_kind[(side.name, op[0], kind)] += 1
            out.append(Difference(side.name, kind, scenario, step, op, expected, got))


def _outcome_name(outcome: Any) -> str:
    """What tf2 answered, for the coverage line: ok, an exception class, a loop, ..."""
    if outcome[0] == "err":
        return "loop" if "contains a loop" in outcome[2] else outcome[1]
    if outcome[0] == "can":
        return "can true" if outcome[1] else "can false"
    return str(outcome[0])


def run(
    seed: int,
    queries: int,
    reference: Any | None,
    profile: str | None = None,
    only: int | None = None,
    trace: TextIO | None = None,
    ring_capacity: int = 1024,
    without: frozenset[str] = frozenset(),
    rotation_filter: Callable[[Any], Any] | None = None,
    local: bool = False,
    overlay: bool = False,
) -> tuple[Tally, list[Difference]]:
    """Run scenarios of ``seed`` until ``queries`` queries were compared (or just ``only``)."""
    tally = Tally()
    diffs: list[Difference] = []
    index = only if only is not None else 0
    while True:
        scenario = make_scenario(seed, index, profile)
        if without:
            scenario.ops = [op for op in scenario.ops if op[0] not in without]
        tf2 = Tf2Side(scenario.cache_time_ns)
        sides: list[Side] = [ShmtfSide(scenario.cache_time_ns, ring_capacity, rotation_filter)]
        if local:
            sides.append(LocalSide(scenario.cache_time_ns))
        if overlay:
            sides.append(OverlaySide(scenario.cache_time_ns, ring_capacity))
        if reference is not None:
            sides.append(ReferenceSide(reference, scenario.cache_time_ns))
        try:
            _run_scenario(scenario, sides, tf2, tally, diffs, trace)
        finally:
            for side in sides:
                side.close()
        tally.scenarios += 1
        index += 1
        if only is not None or tally.queries >= queries:
            return tally, diffs


def _summary(seed: int, tally: Tally, seconds: float) -> str:
    per_side: dict[str, int] = Counter()
    for (side, _), n in tally.diffs.items():
        per_side[side] += n
    kinds = ", ".join(f"{side} {kind}: {n}" for (side, kind), n in sorted(tally.diffs.items()))
    total = sum(tally.diffs.values())
    sides = ", ".join(f"{s} {n}" for s, n in sorted(per_side.items())) or "none"
    return (
        f"tf2check differential: seed {seed}, {tally.scenarios} scenarios, {tally.queries} queries "
        f"({', '.join(f'{k} {tally.by_query[k]}' for k in QUERY_KINDS)}; {tally.batch_stamps} "
        f"batch stamps), {tally.sets} inserts, {seconds:.1f} s; differences: {total} "
        f"({sides}){': ' + kinds if kinds else ''}"
    )


def _detail(d: Difference, seed: int) -> str:
    involved = {x for x in d.op[1:] if isinstance(x, str)}

    def touches(op: Op) -> bool:
        return op[0] == "clear" or (
            op[0] == "set" and bool(involved & {op[1].lstrip("/"), op[2].lstrip("/")})
        )

    sets = [(i, op) for i, op in enumerate(d.scenario.ops[: d.step]) if touches(op)][-8:]
    lines = [
        f"--- {d.side}: {d.kind} (profile {d.scenario.profile}, scenario {d.scenario.index}, "
        f"step {d.step}, cache {d.scenario.cache_time_ns / 1e9:g} s)",
        f"    query: {d.op!r}",
        f"    tf2:   {d.tf2!r}",
        f"    {d.side + ':':6} {d.got!r}",
        "    last inserts on those frames:",
        *(f"      {i:4d} {op!r}" for i, op in sets),
        f"    replay: python -m shmtf.tools.tf2check.differential --seed {seed} "
        f"--scenario {d.scenario.index} --trace",
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """The command line; see the module docstring."""
    p = argparse.ArgumentParser(
        prog="python -m shmtf.tools.tf2check.differential", description=__doc__.split("\n\n")[0]
    )
    p.add_argument("--tf2-prefix", help=f"the tf2 build directory (default ${PREFIX_ENV})")
    p.add_argument("--queries", type=int, default=100_000, help="queries to compare (100000)")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--show", type=int, default=12, help="differences printed in detail (12)")
    p.add_argument("--profile", choices=sorted(PROFILES), help="only scenarios of this profile")
    p.add_argument("--scenario", type=int, help="run only scenario number N of the seed")
    p.add_argument("--trace", action="store_true", help="print every operation and outcome")
    p.add_argument("--ring-capacity", type=int, default=1024, help="shmtf samples per frame")
    p.add_argument(
        "--reference",
        type=Path,
        default=None,
        help="a reference model file to use instead of the shipped shmtf.tools.tf2check.reference",
    )
    p.add_argument(
        "--without",
        action="append",
        default=[],
        choices=(*QUERY_KINDS, "clear"),
        help="leave this kind of query (or clear) out (repeatable)",
    )
    p.add_argument(
        "--overlay",
        action="store_true",
        help="also compare one Buffer whose child frames alternate between the segment and its "
        "own set_transform (chains mixing local and shared frames)",
    )
    p.add_argument(
        "--feed-readback",
        action="store_true",
        help="diagnosis: give shmtf the quaternion tf2 stores (the model's matrix round "
        "trip) instead of the one sent, to tell rotation-storage differences apart",
    )
    p.add_argument("--no-reference", action="store_true", help="leave the reference model out")
    p.add_argument(
        "--local",
        choices=("auto", "yes", "no"),
        default="auto",
        help="also compare shmtf.Buffer used as tf2_py's BufferCore (set_transform, *_core), "
        "with no segment: auto = when shmtf.Buffer has those methods (default)",
    )
    p.add_argument("--tf2-log", type=Path, help="keep what tf2 logged on stderr in this file")
    args = p.parse_args(argv)

    build = locate_build(args.tf2_prefix)
    build.activate()
    try:
        import tf2_py  # noqa: F401
    except ImportError as e:
        print(f"tf2check: the tf2 build in {build.root} does not import: {e}", file=sys.stderr)
        return 2
    reference = None
    if not args.no_reference or args.feed_readback:
        if args.reference is None:
            from shmtf.tools.tf2check import reference as shipped

            reference = shipped
        elif not args.reference.exists():
            print(
                f"tf2check: no reference model at {args.reference} (--no-reference to skip)",
                file=sys.stderr,
            )
            return 2
        else:
            reference = load_reference(args.reference)

    # The store logs every refusal, as tf2 does; both are expected here, and not the output.
    logging.getLogger("shmtf").addHandler(logging.NullHandler())
    logging.getLogger("shmtf").propagate = False
    missing = LocalSide.available()
    local = args.local == "yes" or (args.local == "auto" and missing is None)
    if args.local == "yes" and missing is not None:
        print(f"tf2check: --local yes, but {missing}", file=sys.stderr)
        return 2
    if args.local == "auto" and missing is not None:
        print(f"note: no local side ({missing})")
    overlay = args.overlay
    if overlay and missing is not None:
        print(f"tf2check: --overlay, but {missing}", file=sys.stderr)
        return 2
    log = args.tf2_log or Path(tempfile.mkstemp(prefix="tf2check-", suffix=".log")[1])
    start = time.monotonic()
    with _stderr_to(log) as err:
        trace = sys.stdout if args.trace else None
        try:
            compared = None if args.no_reference else reference
            readback = reference.through_matrix if reference and args.feed_readback else None
            tally, diffs = run(
                args.seed,
                args.queries,
                compared,
                args.profile,
                args.scenario,
                trace,
                args.ring_capacity,
                frozenset(args.without),
                readback,
                local,
                overlay,
            )
        except BaseException:
            import traceback

            traceback.print_exc(file=err)
            return 2
    if args.tf2_log is None:
        log.unlink()
    print(_summary(args.seed, tally, time.monotonic() - start))
    print("tf2's answers: " + ", ".join(f"{k} {n}" for k, n in tally.tf2_outcomes.most_common()))
    if diffs:
        print(
            f"differences (tolerance {TOL:g}) by side and profile: "
            + ", ".join(f"{s}/{p}: {n}" for (s, p), n in sorted(tally.by_profile.items()))
        )
        print("by side, query and kind:")
        for (s, q, k), n in sorted(tally.by_query_kind.items(), key=lambda kv: -kv[1]):
            print(f"  {n:7d}  {s:9s} {q:8s} {k}")
        shown = _first_of_each(diffs, args.show)
        print(f"first {len(shown)} differences (first of each side/kind, then in order):")
        for d in shown:
            print(_detail(d, args.seed))
    return 1 if diffs else 0


def _first_of_each(diffs: list[Difference], n: int) -> list[Difference]:
    """The first difference of each (side, kind), then the next ones in order, ``n`` in all."""
    seen: set[tuple[str, str]] = set()
    firsts = []
    for d in diffs:
        if (d.side, d.kind) not in seen:
            seen.add((d.side, d.kind))
            firsts.append(d)
    first_ids = {id(d) for d in firsts}
    rest = [d for d in diffs if id(d) not in first_ids]
    return (firsts + rest)[:n]


if __name__ == "__main__":
    sys.exit(main())
