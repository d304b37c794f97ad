"""Seeded random scenarios: a tree of frames, then inserts and queries in a random order.

A scenario is a list of operations (plain tuples, so they print and replay as they are) with a
cache time and a *profile*: the profile names what the scenario stresses, so that differences
can be told apart by cause. ``plain`` has none of the special cases (unit quaternions, one
sample per stamp, a fixed tree); each other profile adds one of them, ``mixed`` adds all and
``mixed_unique`` all but several samples at one stamp.

Operations::

    ("set", parent, child, stamp_ns, (tx, ty, tz), (qx, qy, qz, qw), static, authority)
    ("clear",)
    ("lookup", target, source, time_ns)
    ("full", target, target_time_ns, source, source_time_ns, fixed)
    ("can", target, source, time_ns)
    ("canfull", target, target_time_ns, source, source_time_ns, fixed)
    ("many", target, source, (time_ns, ...))
    ("text",)                     # allFramesAsString and allFramesAsYAML
    ("common", target, source)    # getLatestCommonTime

Times are integer nanoseconds; time 0 in a query means "latest common time", as in tf2.
"""

from __future__ import annotations

import math
import random
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, TypeVar

__all__ = ["EPOCH_NS", "PROFILES", "QUERY_KINDS", "Scenario", "make_scenario"]

S = 1_000_000_000
#: Stamps of the epoch-scale profiles start near here (2023-11-14), as real robots send.
EPOCH_NS = 1_700_000_000 * S

#: What each profile turns on.
PROFILES: dict[str, frozenset[str]] = {
    "plain": frozenset(),
    "epoch": frozenset({"epoch"}),
    "same_stamp": frozenset({"same_stamp"}),
    "offnorm": frozenset({"offnorm"}),
    "reparent": frozenset({"reparent"}),
    "static_switch": frozenset({"static_switch"}),
    "prune": frozenset({"prune"}),
    "mixed": frozenset({"epoch", "same_stamp", "offnorm", "reparent", "static_switch", "prune"}),
    "mixed_unique": frozenset({"epoch", "offnorm", "reparent", "static_switch", "prune"}),
}

QUERY_KINDS = ("lookup", "full", "can", "canfull", "many", "text", "common")

Op = tuple[Any, ...]
T = TypeVar("T")

_NAMES = ["map", "odom", "base_link", "arm", "hand", "lidar", "cam", "wheel", "imu", "tool"]


@dataclass
class Scenario:
    """One random scenario: profile, tf2 cache time, operations."""

    index: int
    profile: str
    cache_time_ns: int
    ops: list[Op] = field(default_factory=list)

    def queries(self) -> int:
        """How many of the operations are queries."""
        return sum(1 for op in self.ops if op[0] in QUERY_KINDS)


def _unit(rng: random.Random) -> tuple[float, float, float, float]:
    while True:
        q = [rng.gauss(0.0, 1.0) for _ in range(4)]
        n = math.sqrt(sum(v * v for v in q))
        if n > 1e-3:
            return (q[0] / n, q[1] / n, q[2] / n, q[3] / n)


def _yaw(rng: random.Random) -> tuple[float, float, float, float]:
    a = rng.uniform(-math.pi, math.pi)
    return (0.0, 0.0, math.sin(a / 2), math.cos(a / 2))


def _off_norm(rng: random.Random) -> tuple[float, float, float, float]:
    """A quaternion that is not of unit norm: inside tf2's tolerance, outside it, or degenerate."""
    q = _unit(rng)
    pick = rng.random()
    if pick < 0.35:  # inside the tolerance (|n^2 - 1| < 0.01): stored normalised by tf2
        f = math.sqrt(1.0 + rng.uniform(-0.0099, 0.0099))
    elif pick < 0.55:  # outside it
        f = math.sqrt(1.0 + rng.choice([-1.0, 1.0]) * rng.uniform(0.0101, 0.5))
    elif pick < 0.62:
        return (0.0, 0.0, 0.0, 0.0)
    elif pick < 0.69:
        f = rng.choice([1e160, 1e200, 1e300])  # squared norm overflows
    elif pick < 0.74:
        f = rng.choice([1e-160, 1e-200])  # squared norm underflows
    elif pick < 0.80:
        return (0.0, 0.0, 0.0, rng.choice([1.2, 1.004, 0.996, 2.0, -1.2]))
    elif pick < 0.85:
        return (float("nan"), q[1], q[2], q[3])
    elif pick < 0.90:
        return (float("inf"), q[1], q[2], q[3])
    else:  # far off but finite
        f = rng.choice([0.5, 3.0, 100.0, 1e-3])
    return (q[0] * f, q[1] * f, q[2] * f, q[3] * f)


class _Gen:
    """State of one scenario's generation: the intended tree and the stamps sent so far."""

    def __init__(self, rng: random.Random, features: frozenset[str], n: int) -> None:
        self.rng = rng
        self.f = features
        self.frames = rng.sample(_NAMES, n)
        self.base = EPOCH_NS + rng.randrange(0, 10**15) if "epoch" in features else 0
        if "epoch" not in features and rng.random() < 0.5:
            self.base = rng.randrange(0, 3 * S)
        # The intended tree: frame i's parent is one of the frames before it.
        self.parent = {self.frames[i]: self.frames[rng.randrange(i)] for i in range(1, n)}
        self.static = {c: rng.random() < 0.3 for c in self.parent}
        self.cursor = {c: self.base + rng.randrange(0, S // 2) for c in self.parent}
        self.sent: dict[str, list[tuple[int, Op]]] = {c: [] for c in self.parent}
        self.stamps: list[int] = []

    # -- names and times --------------------------------------------------------------------

    def name(self) -> str:
        r = self.rng.random()
        if r < 0.03:
            return self.rng.choice(["", "/" + self.frames[0], "nowhere"])
        return self.rng.choice(self.frames)

    def time(self) -> int:
        """A query time: 0, a stamp sent, between two, next to one, outside them all, ..."""
        rng = self.rng
        if not self.stamps or rng.random() < 0.14:
            return 0
        t = rng.choice(self.stamps)
        lo, hi = min(self.stamps), max(self.stamps)
        choices = (
            (0.24, lambda: t),
            (0.22, lambda: (t + rng.choice(self.stamps)) // 2),
            (0.10, lambda: t + rng.choice([-1, 1])),
            (0.12, lambda: rng.choice([lo - rng.randrange(1, S), hi + rng.randrange(1, S)])),
            (0.10, lambda: rng.randint(lo - S // 10, hi + S // 10)),
            (0.08, lambda: t + rng.randrange(-S // 20, S // 20)),
        )
        return max(0, _pick(rng, choices)())

    # -- inserts ----------------------------------------------------------------------------

    def quaternion(self) -> tuple[float, float, float, float]:
        r = self.rng.random()
        if "offnorm" in self.f and r < 0.35:
            return _off_norm(self.rng)
        if r < 0.5:
            return _yaw(self.rng)
        if r < 0.55:
            return (0.0, 0.0, 0.0, 1.0)
        return _unit(self.rng)

    def set_op(self, cache_time_ns: int, child: str | None = None) -> Op:
        rng, f = self.rng, self.f
        child = child or rng.choice(list(self.parent))
        parent = self.parent[child]
        static = self.static[child]
        if "reparent" in f and rng.random() < 0.08:
            others = [x for x in self.frames if x != child]
            self.parent[child] = parent = rng.choice(others)  # may make a loop: tf2 says so
        if "static_switch" in f and rng.random() < 0.06:
            self.static[child] = static = not static
        sent = self.sent[child]
        if "same_stamp" in f and sent and rng.random() < 0.3:
            stamp, old = rng.choice(sent[-6:])
            if rng.random() < 0.4:  # an exact copy: tf2 drops it
                return old
            parent = old[1] if rng.random() < 0.8 else parent
            xyz = old[4] if rng.random() < 0.3 else self.translation()
            q = old[5] if rng.random() < 0.3 else self.quaternion()
            op: Op = ("set", parent, child, stamp, xyz, q, static, rng.choice(["w1", "w2"]))
            return op
        step = rng.choice([S // 100, S // 20, S // 10, S // 4])
        if "prune" in f:
            step = rng.choice([S // 10, S // 2, S, 2 * S, cache_time_ns // 2])
        stamp = self.cursor[child] + rng.randrange(1, step)
        if rng.random() < 0.12:  # out of order
            stamp = max(0, self.cursor[child] - rng.randrange(1, step))
        if "prune" in f and rng.random() < 0.1:  # older than the cache keeps
            stamp = max(0, self.cursor[child] - cache_time_ns - rng.randrange(1, S))
        if rng.random() < 0.01:
            stamp = 0
        if "same_stamp" not in f:  # one sample per stamp, stamp 0 included
            used = {t for t, _ in sent}
            while stamp in used:
                stamp += 1
        self.cursor[child] = max(self.cursor[child], stamp)
        p, c = parent, child
        r = rng.random()
        if r < 0.015:
            p = c
        elif r < 0.025:
            c = ""
        elif r < 0.035:
            p = ""
        elif r < 0.06:
            p, c = "/" + p, "/" + c
        op = (
            "set",
            p,
            c,
            stamp,
            self.translation(),
            self.quaternion(),
            static,
            rng.choice(["w1", "w1", "w2"]),
        )
        sent.append((stamp, op))
        self.stamps.append(stamp)
        return op

    def translation(self) -> tuple[float, float, float]:
        rng = self.rng
        if rng.random() < 0.1:
            return (0.0, 0.0, 0.0)
        return (rng.uniform(-5, 5), rng.uniform(-5, 5), rng.uniform(-2, 2))

    # -- queries ----------------------------------------------------------------------------

    def query_op(self) -> Op:
        """One random query."""
        name, time = self.name, self.time
        choices: tuple[tuple[float, Callable[[], Op]], ...] = (
            (0.40, lambda: ("lookup", name(), name(), time())),
            (0.18, lambda: ("full", name(), time(), name(), time(), name())),
            (0.16, lambda: ("can", name(), name(), time())),
            (0.08, lambda: ("canfull", name(), time(), name(), time(), name())),
            (0.08, lambda: ("many", name(), name(), self.batch_times())),
            (0.05, lambda: ("common", name(), name())),
            (0.05, lambda: ("text",)),
        )
        return _pick(self.rng, choices)()

    def batch_times(self) -> tuple[int, ...]:
        """Times for one lookup_many: a sweep over a short span, or any query times."""
        rng = self.rng
        k = rng.randint(2, 24)
        if rng.random() < 0.5 and self.stamps:
            lo = rng.choice(self.stamps)
            span = rng.choice([S // 100, S // 10, S])
            return tuple(sorted(lo + rng.randrange(0, span) for _ in range(k)))
        return tuple(self.time() for _ in range(k))


def _pick(
    rng: random.Random, choices: tuple[tuple[float, Callable[[], T]], ...]
) -> Callable[[], T]:
    """One of ``choices`` (weight, function), drawn by weight."""
    r = rng.random() * sum(w for w, _ in choices)
    for w, fn in choices:
        r -= w
        if r < 0:
            return fn
    return choices[-1][1]


def make_scenario(seed: int, index: int, profile: str | None = None) -> Scenario:
    """Scenario number ``index`` of run ``seed``; the same numbers give the same scenario.

    Args:
        seed: the run's seed.
        index: the scenario's number in the run; the profile cycles through PROFILES with it.
        profile: force this profile instead.
    """
    rng = random.Random(seed * 1_000_003 + index)
    names = list(PROFILES)
    profile = profile or names[index % len(names)]
    features = PROFILES[profile]
    cache_choices = [10 * S, 3 * S] if "prune" not in features else [S, 2 * S, 3 * S]
    scenario = Scenario(index, profile, rng.choice(cache_choices))
    gen = _Gen(rng, features, rng.randint(2, 8))
    # Start with one sample per frame so that most queries find a tree.
    for child in gen.parent:
        scenario.ops.append(gen.set_op(scenario.cache_time_ns, child))
    for _ in range(rng.randint(60, 220)):
        r = rng.random()
        if r < 0.38:
            scenario.ops.append(gen.set_op(scenario.cache_time_ns))
        elif r < 0.385:
            scenario.ops.append(("clear",))
        else:
            scenario.ops.append(gen.query_op())
    scenario.ops.append(("text",))
    return scenario
