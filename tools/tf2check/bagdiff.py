"""Differential test of ``shmtf.Buffer.from_bag`` against real tf2, on bags rosbags writes.

Run with the interpreter of the environment that holds the tf2 build::

    SHMTF_TF2_PREFIX=/path/to/tf2-build \\
        /path/to/tf2-build/venv/bin/python -m shmtf.tools.tf2check.bagdiff --queries 20000

Each random scenario (``scenario.py``) becomes a recording: its inserts, in their order, are
written as TFMessages (one to four transforms each; statics on ``/tf_static``) with rosbags' own
writer, in turn to mcap, sqlite3 and ROS 1 bags (``bags.py``). shmtf loads the bag with
``Buffer.from_bag``; tf2 (tf2_py's ``BufferCore``, with the bag Buffer's cache time, longer than
the recording) is fed the same transforms in bag order, and so is the reference model. Then every
query of the scenario is asked of each, and each answer is compared with tf2's: exception class
and message, stamp, values within 1e-9. ``--reference-only`` makes the reference model the
oracle, for a machine without a tf2 build (the test suite runs it that way). Exits 1 on a
difference, 2 when the tf2 build cannot be used.
"""

from __future__ import annotations

import argparse
import logging
import random
import shutil
import sys
import tempfile
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from shmtf.tools.tf2check.bags import STORAGES, Record, TransformTuple, bag_path, write_bag
from shmtf.tools.tf2check.compare import difference
from shmtf.tools.tf2check.scenario import PROFILES, QUERY_KINDS, Scenario, make_scenario
from shmtf.tools.tf2check.sides import Outcome, ReferenceSide, ShmtfSide, Side

__all__ = ["BagSide", "main", "records_of", "run"]

_S = 1_000_000_000
_STAMP_MIN = -(2**31) * _S  # what a builtin_interfaces/Time (int32 sec) carries
_STAMP_MAX = (2**31 - 1) * _S + _S - 1


class BagSide(ShmtfSide):
    """shmtf: ``Buffer.from_bag`` over a bag; queried as :class:`ShmtfSide` is."""

    name = "shmtf-bag"

    def __init__(self, path: Path) -> None:
        import shmtf

        self.tf2_errors = (shmtf.TransformException,)
        self._filter = None
        self.buf = shmtf.Buffer.from_bag(path)
        self.cache_time_ns = int(self.buf.report.capacities.cache_time_ns)  # type: ignore[attr-defined]

    def close(self) -> None:
        self.buf.close()


@dataclass
class Tally:
    """What a run counted."""

    scenarios: int = 0
    queries: int = 0
    transforms: int = 0
    by_storage: Counter[str] = field(default_factory=Counter)
    diffs: Counter[tuple[str, str]] = field(default_factory=Counter)
    shown: list[str] = field(default_factory=list)


def records_of(scenario: Scenario, rng: random.Random) -> list[Record]:
    """The scenario's inserts as bag records, in order: runs of one to four transforms of one
    kind per TFMessage, on /tf or /tf_static, at increasing bag times. Stamps a bag cannot carry
    (outside int32 seconds) are left out, for every side alike."""
    records: list[Record] = []
    run: list[TransformTuple] = []
    run_static = False
    bag_time = 1
    for op in scenario.ops:
        if op[0] != "set":
            continue
        _, parent, child, stamp, xyz, q, static, _authority = op
        if not _STAMP_MIN <= stamp <= _STAMP_MAX:
            continue
        if run and (static != run_static or len(run) >= rng.randint(1, 4)):
            records.append(("/tf_static" if run_static else "/tf", bag_time, run))
            bag_time += 1
            run = []
        run_static = static
        run.append((parent, child, stamp, xyz, q))
    if run:
        records.append(("/tf_static" if run_static else "/tf", bag_time, run))
    return records


def _feed(side: Side, records: list[Record], authority: str) -> None:
    for topic, _t, transforms in records:
        assert not isinstance(transforms, bytes)  # records_of writes transforms, never raw bytes
        for parent, child, stamp, xyz, q in transforms:
            side.apply(("set", parent, child, stamp, xyz, q, topic == "/tf_static", authority))


def run(
    seed: int,
    queries: int,
    oracle: Callable[[int], Side],
    others: list[Callable[[int], Side]],
    storages: tuple[str, ...] = STORAGES,
    profile: str | None = None,
    show: int = 10,
) -> Tally:
    """Run scenarios of ``seed`` as bags until ``queries`` queries were compared."""
    from shmtf.bag import DEFAULT_AUTHORITY

    tally = Tally()
    work = Path(tempfile.mkdtemp(prefix="tf2check-bags-"))
    rng = random.Random(seed)
    index = 0
    try:
        while tally.queries < queries:
            scenario = make_scenario(seed, index, profile)
            storage = storages[index % len(storages)]
            records = records_of(scenario, rng)
            index += 1
            if not records:
                continue
            path = write_bag(bag_path(work, f"s{index}", storage), records, storage)
            bag = BagSide(path)
            sides: list[Side] = [bag]
            try:
                expected_side = oracle(bag.cache_time_ns)
                sides.append(expected_side)
                extra = [make(bag.cache_time_ns) for make in others]
                sides.extend(extra)
                for side in (expected_side, *extra):
                    _feed(side, records, DEFAULT_AUTHORITY)
                tally.transforms += sum(len(r[2]) for r in records)
                for step, op in enumerate(scenario.ops):
                    if op[0] not in QUERY_KINDS:
                        continue
                    expected = expected_side.apply(op)
                    if expected == ("n/a",):  # the oracle does not model it (the model: common)
                        continue
                    tally.queries += 1
                    tally.by_storage[storage] += 1
                    for side in [bag, *extra]:
                        got: Outcome | None = side.normalize(expected, side.apply(op))
                        kind = difference(expected, got)
                        if kind is None:
                            continue
                        tally.diffs[(side.name, kind)] += 1
                        if len(tally.shown) < show:
                            tally.shown.append(
                                f"{side.name} {kind}: seed {seed} scenario {scenario.index} "
                                f"({scenario.profile}, {storage}) step {step} {op!r}\n"
                                f"    {expected_side.name}: {expected!r}\n    {side.name}: {got!r}"
                            )
            finally:
                for side in sides:
                    side.close()
                shutil.rmtree(path, ignore_errors=True) if path.is_dir() else path.unlink()
            tally.scenarios += 1
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return tally


def summary(tally: Tally, oracle: str, seconds: float) -> str:
    """One line: scenarios, transforms, queries by storage, differences by side and kind."""
    by = ", ".join(f"{s} {n}" for s, n in sorted(tally.by_storage.items()))
    diffs = ", ".join(f"{s}/{k}: {n}" for (s, k), n in sorted(tally.diffs.items())) or "none"
    return (
        f"bags against {oracle}: {tally.scenarios} scenarios, {tally.transforms} transforms, "
        f"{tally.queries} queries ({by}) in {seconds:.1f} s; "
        f"{sum(tally.diffs.values())} differences ({diffs})"
    )


def main(argv: list[str] | None = None) -> int:
    """The command line; see the module docstring."""
    p = argparse.ArgumentParser(
        prog="python -m shmtf.tools.tf2check.bagdiff", description=__doc__.split("\n\n")[0]
    )
    p.add_argument("--tf2-prefix", help="the tf2 build directory (default $SHMTF_TF2_PREFIX)")
    p.add_argument("--queries", type=int, default=20_000, help="queries to compare (20000)")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--show", type=int, default=10, help="differences printed in detail (10)")
    p.add_argument("--profile", choices=sorted(PROFILES), help="only scenarios of this profile")
    p.add_argument("--storage", action="append", choices=STORAGES, help="only this storage")
    p.add_argument(
        "--reference-only",
        action="store_true",
        help="no tf2 build: the reference model is the oracle",
    )
    args = p.parse_args(argv)
    from shmtf.tools.tf2check import reference

    def ref(cache_ns: int) -> Side:
        return ReferenceSide(reference, cache_ns)

    oracle: Callable[[int], Side] = ref
    others: list[Callable[[int], Side]] = []
    oracle_name = "the reference model"
    if not args.reference_only:
        from shmtf.tools.tf2check.locate import locate_build

        build = locate_build(args.tf2_prefix)
        build.activate()
        try:
            from shmtf.tools.tf2check.sides import Tf2Side
        except ImportError as e:  # pragma: no cover - depends on the build
            print(f"tf2check: the tf2 build does not import: {e}", file=sys.stderr)
            return 2
        oracle, others, oracle_name = Tf2Side, [ref], "real tf2"
    logging.getLogger("shmtf").addHandler(logging.NullHandler())
    logging.getLogger("shmtf").propagate = False
    from shmtf.tools.tf2check.differential import _stderr_to

    start = time.monotonic()
    log = Path(tempfile.mkstemp(prefix="tf2check-bags-", suffix=".log")[1])
    with _stderr_to(log):  # tf2 logs every refusal on stderr, as the store does: not the output
        tally = run(
            args.seed,
            args.queries,
            oracle,
            others,
            tuple(args.storage or STORAGES),
            args.profile,
            args.show,
        )
    log.unlink()
    print(summary(tally, oracle_name, time.monotonic() - start))
    for text in tally.shown:
        print(text)
    return 1 if tally.diffs else 0


if __name__ == "__main__":
    sys.exit(main())
