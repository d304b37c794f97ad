"""A segment's capacities for a recording, from the first pass's counts.

A live writer's segment is a ring: each dynamic frame keeps its newest ``ring_capacity`` samples
and tf2's cache time (10 s by default) of history. A recording is loaded whole instead, so that
a lookup anywhere in it finds what tf2 would have had with every message: the ring holds the
largest count of samples any one frame has in the bag, and the cache time covers the span of the
stamps. The format has one ring capacity per segment, so every frame's record reserves that many
samples; the pages a frame never writes are never backed by memory (docs/bags.md).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from shmtf import _core
from shmtf.segment import Capacities

__all__ = ["Sizing", "size_for"]

_S = 1_000_000_000
#: Added to the stamps' span: the cache must be longer than the recording, not as long.
CACHE_MARGIN_NS = 1 * _S


@dataclass(frozen=True)
class Sizing:
    """The capacities for a recording and what they cannot hold (one line per limit hit)."""

    capacities: Capacities
    largest_frame: str
    largest_count: int
    notes: tuple[str, ...]


def size_for(scan: Mapping[str, Any], cache_time_ns: int | None = None) -> Sizing:
    """Capacities under which loading the scanned recording prunes and overwrites nothing.

    Args:
        scan: ``shmtf._bagscan.Scan.result()``.
        cache_time_ns: tf2's cache time for the load; default: the stamps' span plus 1 s.
    """
    frames: Mapping[str, tuple[int, int]] = scan["frames"]
    notes: list[str] = []
    largest, count = "", 0
    for name, (dynamic, _static) in frames.items():
        if dynamic > count:
            largest, count = name, int(dynamic)
    ring = max(2, count)
    if ring > _core.RING_CAPACITY_LIMIT:
        notes.append(
            f"frame {largest!r} has {count} samples, more than a segment's ring holds "
            f"({_core.RING_CAPACITY_LIMIT}): its oldest are overwritten (counted as overwritten)"
        )
        ring = _core.RING_CAPACITY_LIMIT
    n_frames = max(1, len(frames))
    if n_frames > _core.MAX_FRAMES_LIMIT:
        notes.append(
            f"the bag names {n_frames} frames, more than a segment holds "
            f"({_core.MAX_FRAMES_LIMIT}): the rest are refused (counted)"
        )
        n_frames = _core.MAX_FRAMES_LIMIT
    name_cap = max(8, -(-int(scan["max_name_bytes"]) // 8) * 8)
    if name_cap > _core.NAME_CAPACITY_LIMIT:
        notes.append(
            f"a frame name has {scan['max_name_bytes']} bytes, more than a segment holds "
            f"({_core.NAME_CAPACITY_LIMIT}): such frames are refused (counted)"
        )
        name_cap = _core.NAME_CAPACITY_LIMIT
    if cache_time_ns is None:
        span = int(scan["max_stamp_ns"]) - int(scan["min_stamp_ns"])
        cache_time_ns = min(_core.CACHE_TIME_MAX, span + CACHE_MARGIN_NS)
    caps = Capacities(n_frames, ring, name_cap, int(cache_time_ns))
    return Sizing(caps, largest, count, tuple(notes))
