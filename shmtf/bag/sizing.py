"""A segment's capacities for a recording, from what its one pass built.

A live writer's segment is a ring: each dynamic frame keeps its newest ``ring_capacity`` samples
and tf2's cache time (10 s by default) of history. A recording is loaded whole instead, so that
a lookup anywhere in it finds what tf2 would have had with every message: the ring holds the
longest history any one frame has once the bag is read, and the cache time covers the span of
the stamps. The format has one ring capacity per segment, so every frame's record reserves that many
samples; the pages a frame never writes are never backed by memory (docs/bags.md).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from shmtf import _core
from shmtf.segment import Capacities

__all__ = ["CACHE_MARGIN_NS", "Sizing", "default_cache_time", "keeps_everything", "size_for"]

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


def size_for(result: Mapping[str, Any], cache_time_ns: int | None = None) -> Sizing:
    """Capacities that hold what the load built, with nothing pruned or overwritten by them.

    Args:
        result: ``shmtf._bagscan.Loader.result()``: frames numbered, the longest history any
            frame reached (tf2's rules applied, exact copies dropped), the longest name, the
            stamps' range, refusals by reason.
        cache_time_ns: tf2's cache time for the load; default: the stamps' span plus 1 s.
    """
    notes: list[str] = []
    rejected: Mapping[int, int] = result["rejected"]
    count = int(result["ring_needed"])
    largest = str(result["largest_frame"])
    overwritten = int(result["overwritten"])
    if overwritten:
        notes.append(
            f"frame {largest!r} has more samples than a segment's ring holds "
            f"({_core.RING_CAPACITY_LIMIT}): {overwritten} of the oldest are overwritten "
            "(counted as overwritten)"
        )
    over = rejected.get(_core.REASONS.index("TF_FRAME_CAPACITY"), 0)
    if over:
        notes.append(
            f"the bag names more frames than a segment holds ({_core.MAX_FRAMES_LIMIT}): "
            f"{over} transforms naming the rest are refused (counted)"
        )
    too_long = rejected.get(_core.REASONS.index("TF_NAME_TOO_LONG"), 0)
    if too_long:
        notes.append(
            f"{too_long} transforms name a frame longer than a segment holds "
            f"({_core.NAME_CAPACITY_LIMIT} bytes): they are refused (counted)"
        )
    ring = max(2, count)
    n_frames = max(1, int(result["frames"]))
    name_cap = max(8, -(-int(result["max_name_bytes"]) // 8) * 8)
    if cache_time_ns is None:
        cache_time_ns = default_cache_time(result)
    caps = Capacities(n_frames, ring, name_cap, int(cache_time_ns))
    return Sizing(caps, largest, count, tuple(notes))


def default_cache_time(result: Mapping[str, Any]) -> int:
    """tf2's cache time for keeping everything: the stamps' span plus 1 s (at most the longest)."""
    span = int(result["max_stamp_ns"]) - int(result["min_stamp_ns"])
    return int(min(_core.CACHE_TIME_MAX, span + CACHE_MARGIN_NS))


def keeps_everything(result: Mapping[str, Any], cache_time_ns: int) -> bool:
    """Whether a cache of ``cache_time_ns`` prunes nothing of the stamps' range (no sample is
    older than the newest by more than it), so a load made with no cache time at all is exact."""
    return int(result["max_stamp_ns"]) - int(result["min_stamp_ns"]) <= cache_time_ns
