"""What the views show, computed once from a snapshot: rows, capacity use, the frame tree, health.

Every view (text, JSON, DOT) draws from these plain values, so they cannot
disagree about what the segment holds. Nothing here prints.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from shmtf.reader.health import STALE_AFTER_S, WriterStatus
from shmtf.tools.dump.errors import ExitCode

if TYPE_CHECKING:
    from shmtf.reader.health import FrameInfo, SegmentSnapshot

__all__ = [
    "FrameRow",
    "FrameTree",
    "TreeLine",
    "Usage",
    "build_tree",
    "frame_rows",
    "health_code",
    "health_text",
    "usage",
    "writer_now_ns",
]


@dataclass
class FrameRow:
    """One line of the frame table.

    ``None`` means "does not apply": a static frame has no stamps, rate or age
    (tf2 treats it as timeless); a frame known only as a parent has no samples;
    a rate needs two samples (tf2's YAML, dividing by 100 µs, says 10000 Hz).
    Ages are against the writer's clock now (:func:`writer_now_ns`).
    The ``observed_hz``, ``delay_s`` and ``max_delay_s`` fields are filled by
    ``--watch``, which sees the frame change over time.
    """

    name: str
    parent: str | None
    kind: str
    count: int
    rate_hz: float | None
    newest_ns: int | None
    oldest_ns: int | None
    age_s: float | None
    length_s: float | None
    authority: str
    inserts: int
    last_insert_mono_ns: int
    observed_hz: float | None = None
    delay_s: float | None = None
    max_delay_s: float | None = None
    other_authority: str = ""
    authority_changes: int = 0


def writer_now_ns(snap: SegmentSnapshot) -> int:
    """The writer's ROS time now (see SegmentSnapshot.writer_now_ns)."""
    return snap.writer_now_ns


def _row(snap: SegmentSnapshot, f: FrameInfo, now_ns: int) -> FrameRow:
    timed = f.kind == "dynamic" and f.count > 0
    return FrameRow(
        name=f.name,
        parent=f.parent,
        kind=f.kind,
        count=f.count,
        rate_hz=f.rate_hz if timed and f.count > 1 else None,  # tf2 says 10000 Hz for one sample
        newest_ns=f.newest_ns if timed else None,
        oldest_ns=f.oldest_ns if timed else None,
        age_s=(now_ns - f.newest_ns) / 1e9 if timed else None,
        length_s=f.span_ns / 1e9 if timed else None,
        authority=f.authority,
        inserts=f.inserts,
        last_insert_mono_ns=f.last_insert_mono_ns,
        other_authority=f.other_authority,
        authority_changes=f.authority_changes,
    )


def frame_rows(snap: SegmentSnapshot, sort: str = "id") -> list[FrameRow]:
    """The table's rows, in frame id order (tf2's: the order frames first appeared) or by name."""
    now = writer_now_ns(snap)
    rows = [_row(snap, f, now) for f in snap.frames]
    if sort == "name":
        rows.sort(key=lambda r: r.name)
    return rows


@dataclass(frozen=True)
class Usage:
    """How much of each capacity fixed at creation the segment uses."""

    frames: int
    max_frames: int
    static: int
    dynamic: int
    parent_only: int
    fullest_ring: int
    fullest_ring_frame: str | None
    ring_capacity: int
    longest_name: int
    longest_name_frame: str | None
    name_capacity: int
    rejected_total: int


def usage(snap: SegmentSnapshot) -> Usage:
    """Frames, ring slots and name bytes used against the segment's capacities."""
    h = snap.header
    kinds = [f.kind for f in snap.frames]
    dynamic = [f for f in snap.frames if f.kind == "dynamic"]
    fullest = max(dynamic, key=lambda f: f.count, default=None)
    longest = max(snap.frames, key=lambda f: len(f.name.encode()), default=None)
    return Usage(
        frames=len(snap.frames),
        max_frames=int(h["max_frames"]),
        static=kinds.count("static"),
        dynamic=kinds.count("dynamic"),
        parent_only=kinds.count("none"),
        fullest_ring=fullest.count if fullest else 0,
        fullest_ring_frame=fullest.name if fullest else None,
        ring_capacity=int(h["ring_capacity"]),
        longest_name=len(longest.name.encode()) if longest else 0,
        longest_name_frame=longest.name if longest else None,
        name_capacity=int(h["name_capacity"]),
        rejected_total=sum(int(v) for v in h["rejected"].values()),
    )


@dataclass(frozen=True)
class TreeLine:
    """One frame in depth-first drawing order.

    Attributes:
        name: the frame.
        depth: 0 for a root.
        last: whether it is its parent's last child (how the branch is drawn).
        ancestors_last: ``last`` of each ancestor below the root, outermost first.
        loop: for the first frame drawn of a loop, the loop's frames in parent order.
    """

    name: str
    depth: int
    last: bool
    ancestors_last: tuple[bool, ...]
    loop: tuple[str, ...] = ()


@dataclass
class FrameTree:
    """The frames as parent/child links: roots, children and a depth-first order.

    A frame's parent is the parent of its newest sample (what tf2's lookups at
    time 0 and allFramesAsString use). Frames whose parents lead round in a
    circle have no root; tf2 refuses lookups through them ("contains a loop").
    Each such loop is drawn from its first frame (lowest id).
    """

    roots: list[str] = field(default_factory=list)
    children: dict[str, list[str]] = field(default_factory=dict)
    parents: dict[str, str | None] = field(default_factory=dict)
    lines: list[TreeLine] = field(default_factory=list)
    loops: list[tuple[str, ...]] = field(default_factory=list)

    @property
    def depth(self) -> int:
        """Depth of the deepest frame (0 when every frame is a root)."""
        return max((line.depth for line in self.lines), default=0)


def _walk(tree: FrameTree, start: str, seen: set[str], loop: tuple[str, ...] = ()) -> None:
    """Append ``start`` and all below it to ``tree.lines``, iteratively (chains reach 1000)."""
    stack: list[tuple[str, int, bool, tuple[bool, ...]]] = [(start, 0, True, ())]
    while stack:
        name, depth, last, above = stack.pop()
        if name in seen:
            continue
        seen.add(name)
        tree.lines.append(TreeLine(name, depth, last, above, loop if depth == 0 else ()))
        kids = [k for k in tree.children.get(name, []) if k not in seen]
        below = (*above, last) if depth > 0 else ()
        for i in range(len(kids) - 1, -1, -1):
            stack.append((kids[i], depth + 1, i == len(kids) - 1, below))


def build_tree(frames: list[FrameInfo]) -> FrameTree:
    """Link the frames into trees, one per root, and find loops."""
    tree = FrameTree()
    known = {f.name for f in frames}
    for f in frames:
        parent = f.parent if f.parent and f.parent != f.name else None
        tree.parents[f.name] = parent
        tree.children.setdefault(f.name, [])
        if parent is None:
            tree.roots.append(f.name)
        elif parent not in known:  # cannot happen in a valid segment; draw it rather than lose it
            tree.parents[parent] = None
            tree.roots.append(parent)
            known.add(parent)
            tree.children.setdefault(parent, []).append(f.name)
        else:
            tree.children.setdefault(parent, []).append(f.name)
    seen: set[str] = set()
    for root in tree.roots:
        _walk(tree, root, seen)
    for f in frames:  # whatever no root reaches sits on or under a loop
        if f.name in seen:
            continue
        path: list[str] = []
        node: str | None = f.name
        while node is not None and node not in path and node not in seen:
            path.append(node)
            node = tree.parents.get(node)
        if node is None or node in seen:
            continue  # reaches drawn frames after all (defensive)
        cycle = path[path.index(node):]
        order = {fr.name: i for i, fr in enumerate(frames)}
        start = min(cycle, key=order.__getitem__)
        i = cycle.index(start)
        loop = tuple(cycle[i:] + cycle[:i])
        tree.loops.append(loop)
        _walk(tree, start, seen, loop)
    return tree


def health_code(snap: SegmentSnapshot) -> ExitCode:
    """The exit code the writer's state calls for: OK only for a live writer."""
    status = snap.status
    if status is WriterStatus.ALIVE:
        return ExitCode.OK
    if status is WriterStatus.CLOSED:
        return ExitCode.CLOSED
    return ExitCode.STALE


def health_text(snap: SegmentSnapshot) -> str:
    """One line on the writer's health, for a person."""
    status, age = snap.status, snap.heartbeat_age_s
    if status is WriterStatus.ALIVE:
        return f"alive, heartbeat {age:.3f} s ago"
    if status is WriterStatus.STALE:
        return (f"stale: no heartbeat for {age:.1f} s (over {STALE_AFTER_S:g} s); "
                "the writer crashed or hangs")
    if status is WriterStatus.CLOSED:
        return "closed: the writer stopped cleanly; the data is its last"
    if status is WriterStatus.SUPERSEDED:
        return "superseded: a newer writer replaced this segment"
    return "starting: the segment is still being created (or its writer died creating it)"
