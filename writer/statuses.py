"""The writer's health, part by part: what ``/diagnostics`` and ``systemctl status`` say.

Plain Python (no ROS), so that the rules can be read and tested on their own.
:class:`WriterHealth` is fed one :class:`HealthInput` per period (the segment header and frames,
read lock-free, and the take loop's state) and returns one :class:`PartStatus` per part, with
diagnostic_updater's levels:

=========== ============================================================================
part        levels
=========== ============================================================================
ingest      OK; WARN while transforms are refused for a reason the store logs as an error
            (tf2's checks, old data, capacity, malformed), naming the reasons
capacity    OK; WARN at 80 % of a capacity (frames, the longest name against
            ``name_capacity``, the fullest ring); ERROR once a frame or a name was refused
            for lack of room (``TF_FRAME_CAPACITY``, ``TF_NAME_TOO_LONG``), until a restart
publishers  OK; WARN while a frame has two publishing nodes (its publisher changed within
            the last :data:`RECENT_S`), naming the frame and both nodes
clock       OK; WARN for :data:`RECENT_S` after ROS time jumped back and the dynamic history
            was cleared, and while ``use_sim_time`` has no ``/clock`` yet
loop        OK; WARN when the C take loop cannot run (the slower Python path runs);
            ERROR while the take loop is dead or stuck (the heartbeat is withheld then)
=========== ============================================================================
"""

from __future__ import annotations

import enum
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from shmtf.refusals import QUIET_REASONS
from shmtf.segment import Capacities

__all__ = [
    "FILL_WARN",
    "PARTS",
    "RECENT_S",
    "HealthInput",
    "Level",
    "LoopState",
    "PartStatus",
    "WriterHealth",
    "rejected_total",
]

#: A capacity this full (frames, name length, ring) gives WARN.
FILL_WARN = 0.8
#: How long a change of publisher, or a clear after a jump back, keeps its part at WARN.
RECENT_S = 5.0
#: The parts, in the order they are published.
PARTS = ("ingest", "capacity", "publishers", "clock", "loop")
_ROOM = ("TF_FRAME_CAPACITY", "TF_NAME_TOO_LONG")


class Level(enum.IntEnum):
    """diagnostic_msgs/DiagnosticStatus levels."""

    OK = 0
    WARN = 1
    ERROR = 2
    STALE = 3


@dataclass(frozen=True)
class PartStatus:
    """One part's status: level, a one-line message, and key/value details."""

    part: str
    level: Level
    message: str
    values: tuple[tuple[str, str], ...] = ()


@dataclass(frozen=True)
class LoopState:
    """The take loop as the writer's listener sees it.

    Attributes:
        path: what the start-up line says of it (e.g. ``C take loop (...)``).
        mode: ``events``, ``wait`` (the C loop's modes), ``python`` (the ingest thread) or
            ``executor`` (no thread).
        problem: why it is unhealthy (dead, or not come round), or None.
        oldest_take_s: the age of the oldest take still running, or of the last pass when
            none runs (None: not known).
        unavailable: why the C take loop does not run, or None.
    """

    path: str
    mode: str
    problem: str | None = None
    oldest_take_s: float | None = None
    unavailable: str | None = None


@dataclass(frozen=True)
class HealthInput:
    """What one period's statuses are computed from."""

    mono_ns: int
    header: Mapping[str, Any]
    frames: Sequence[Mapping[str, Any]]
    loop: LoopState
    use_sim_time: bool


def rejected_total(rejected: Mapping[str, int]) -> int:
    """Refused transforms, less the ones that are normal (exact duplicates, full rings)."""
    return sum(int(n) for reason, n in rejected.items() if reason not in QUIET_REASONS)


class WriterHealth:
    """Turns successive :class:`HealthInput` into statuses (it keeps what rates need).

    Args:
        capacities: the segment's capacities.
    """

    def __init__(self, capacities: Capacities) -> None:
        self.capacities = capacities
        self._prev: HealthInput | None = None
        self._changes: dict[str, int] = {}
        self._changed_at: dict[str, int] = {}
        self._clears: int | None = None
        self._cleared_at: int | None = None

    def update(self, now: HealthInput) -> list[PartStatus]:
        """The statuses of every part, in :data:`PARTS` order."""
        prev, self._prev = self._prev, now
        return [
            self._ingest(now, prev),
            self._capacity(now),
            self._publishers(now),
            self._clock(now),
            self._loop(now),
        ]

    # ------------------------------------------------------------------ parts

    def _ingest(self, now: HealthInput, prev: HealthInput | None) -> PartStatus:
        head = now.header
        rejected = {str(k): int(v) for k, v in head["rejected"].items()}
        dt = (now.mono_ns - prev.mono_ns) / 1e9 if prev is not None else 0.0
        before = prev.header if prev is not None else None

        def rate(key: str) -> float:
            if before is None or dt <= 0:
                return 0.0
            return (int(head[key]) - int(before[key])) / dt

        new: dict[str, int] = {}
        if before is not None:
            for reason, n in rejected.items():
                delta = n - int(before["rejected"].get(reason, 0))
                if delta > 0:
                    new[reason] = delta
        values = [
            ("stored per second", f"{rate('stored'):.1f}"),
            ("messages per second", f"{rate('messages'):.1f}"),
            ("stored", str(int(head["stored"]))),
            ("messages", str(int(head["messages"]))),
            ("overwritten", str(int(head["overwritten"]))),
            ("rejected", str(rejected_total(rejected))),
        ]
        values += [
            (f"rejected {reason}", f"{n} ({new.get(reason, 0) / dt if dt > 0 else 0:.1f}/s)")
            for reason, n in rejected.items()
            if n
        ]
        errors = {r: n for r, n in new.items() if r not in QUIET_REASONS}
        if errors:
            listed = ", ".join(f"{r} {n}" for r, n in sorted(errors.items()))
            return PartStatus(
                "ingest",
                Level.WARN,
                f"refusing transforms: {listed} in the last {dt:.1f} s (see the log)",
                tuple(values),
            )
        return PartStatus(
            "ingest", Level.OK, f"storing {rate('stored'):.0f} transforms/s", tuple(values)
        )

    def _capacity(self, now: HealthInput) -> PartStatus:
        caps, head = self.capacities, now.header
        frames = int(head["frame_count"])
        longest = max((len(str(f["name"]).encode()) for f in now.frames), default=0)
        fullest, fullest_name = 0, ""
        for f in now.frames:
            if f["kind"] == "dynamic" and int(f["count"]) > fullest:
                fullest, fullest_name = int(f["count"]), str(f["name"])
        fills = {
            "frames": (frames, caps.max_frames, "max_frames"),
            "names": (longest, caps.name_capacity, "name_capacity"),
            "ring": (fullest, caps.ring_capacity, "ring_capacity"),
        }
        values = [
            ("frames", f"{frames} of {caps.max_frames}"),
            ("longest name", f"{longest} of {caps.name_capacity} bytes"),
            (
                "fullest ring",
                f"{fullest} of {caps.ring_capacity} samples"
                + (f" ({fullest_name})" if fullest_name else ""),
            ),
        ]
        refused = {r: int(head["rejected"].get(r, 0)) for r in _ROOM}
        values += [(f"refused {r}", str(n)) for r, n in refused.items()]
        if any(refused.values()):
            what = []
            if refused["TF_FRAME_CAPACITY"]:
                what.append(
                    f"{refused['TF_FRAME_CAPACITY']} transforms refused: no room for more "
                    f"than {caps.max_frames} frames (raise max_frames)"
                )
            if refused["TF_NAME_TOO_LONG"]:
                what.append(
                    f"{refused['TF_NAME_TOO_LONG']} transforms refused: a frame id longer "
                    f"than {caps.name_capacity} bytes (raise name_capacity)"
                )
            return PartStatus("capacity", Level.ERROR, "; ".join(what), tuple(values))
        full = [
            f"{what} at {used / cap:.0%} ({used} of {cap}; {param})"
            for what, (used, cap, param) in fills.items()
            if cap and used >= FILL_WARN * cap
        ]
        if full:
            return PartStatus("capacity", Level.WARN, "; ".join(full), tuple(values))
        return PartStatus("capacity", Level.OK, "room to spare", tuple(values))

    def _publishers(self, now: HealthInput) -> PartStatus:
        recent = int(RECENT_S * 1e9)
        two: list[tuple[str, str, str]] = []
        for f in now.frames:
            name, changes = str(f["name"]), int(f.get("authority_changes", 0))
            if changes and changes != self._changes.get(name):
                self._changes[name] = changes
                self._changed_at[name] = now.mono_ns
            at = self._changed_at.get(name)
            if at is not None and now.mono_ns - at <= recent:
                two.append((name, str(f["authority"]), str(f.get("other_authority", ""))))
        values = tuple((name, f"{a}, {b}") for name, a, b in two)
        if two:
            first = two[0]
            more = f" (and {len(two) - 1} more frames)" if len(two) > 1 else ""
            return PartStatus(
                "publishers",
                Level.WARN,
                f"frame {first[0]!r} has two publishers: {first[2]} and {first[1]}{more}",
                values,
            )
        return PartStatus("publishers", Level.OK, "one publisher per frame", values)

    def _clock(self, now: HealthInput) -> PartStatus:
        head = now.header
        clears = int(head["clears"])
        if self._clears is not None and clears > self._clears:
            self._cleared_at = now.mono_ns
        self._clears = clears
        sim = now.use_sim_time
        values = (
            ("time source", "sim (/clock)" if sim else "system"),
            ("ROS time", f"{int(head['writer_time_ns']) / 1e9:.3f}"),
            ("clears", str(clears)),
        )
        if self._cleared_at is not None and now.mono_ns - self._cleared_at <= RECENT_S * 1e9:
            return PartStatus(
                "clock",
                Level.WARN,
                f"ROS time jumped back: the dynamic history was cleared ({clears} clears)",
                values,
            )
        if sim and int(head["writer_time_ns"]) == 0:
            return PartStatus(
                "clock", Level.WARN, "use_sim_time is set and no /clock has arrived", values
            )
        return PartStatus("clock", Level.OK, "sim time" if sim else "system time", values)

    def _loop(self, now: HealthInput) -> PartStatus:
        loop = now.loop
        values = [("take mode", loop.mode), ("path", loop.path)]
        if loop.oldest_take_s is not None:
            values.append(("oldest running take [s]", f"{loop.oldest_take_s:.3f}"))
        if loop.unavailable is not None:
            values.append(("C take loop unavailable", loop.unavailable))
        if loop.problem is not None:
            return PartStatus(
                "loop", Level.ERROR, f"{loop.problem}: heartbeat withheld", tuple(values)
            )
        if loop.unavailable is not None:
            return PartStatus(
                "loop",
                Level.WARN,
                f"the C take loop cannot run ({loop.unavailable}); the Python path runs",
                tuple(values),
            )
        return PartStatus("loop", Level.OK, f"taking in {loop.mode} mode", tuple(values))
