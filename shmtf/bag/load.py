"""Loading a whole recording into a segment: one pass builds it, one write stores it.

One pass over the bag feeds every transform message, in bag order, to ``shmtf._bagscan.Loader``
(shmtf/core/bagload.c): the writer's C parser, store_set's checks and frame numbering, and tf2's
insert rules applied to each frame's history in process memory. :func:`shmtf.bag.sizing.size_for`
turns what it built into capacities under which nothing is pruned or overwritten; the segment is
created with them and written at once, one frame at a time. Refusals are counted in the
segment's header by reason, as the writer counts them, and the first of each reason is logged.
"""

from __future__ import annotations

import logging
import os
import secrets
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from shmtf import _bagscan, _core
from shmtf.bag.sizing import default_cache_time, keeps_everything, size_for
from shmtf.bag.source import DEFAULT_STATIC_TOPIC, DEFAULT_TF_TOPIC, BagSource
from shmtf.ingest.store import REJECTION_REASONS, TransformStore
from shmtf.naming import normalize_segment_name
from shmtf.segment import Capacities, unlink_segment

__all__ = ["DEFAULT_AUTHORITY", "LoadReport", "LoadedBag", "load_bag", "segment_name_for"]

log = logging.getLogger("shmtf.bag")
writer_log = logging.getLogger("shmtf.writer")  # refusals are logged as the writer logs them

#: The authority recorded for every sample of a recording (the "broadcaster" in the YAML dump).
DEFAULT_AUTHORITY = "bag"
_MAX_LISTED = 20  # messages refused whole that the report lists one by one
_SHM_DIR = _core.SHM_DIR + "/"  # where shared-memory names live (the core owns it)


@dataclass
class LoadReport:
    """What a load read, stored and refused, and why.

    ``refused`` counts transforms by tf2's reason (``TF_MALFORMED_MESSAGE`` counts whole
    messages, as the writer does); ``problems`` lists, one line each, messages refused whole,
    topics skipped, a bag that ends early and capacities the recording does not fit.
    """

    path: str
    capacities: Capacities
    messages: dict[str, int] = field(default_factory=dict)
    transforms: int = 0
    stored: int = 0
    overwritten: int = 0
    refused: dict[str, int] = field(default_factory=dict)
    problems: list[str] = field(default_factory=list)
    first_stamp_ns: int = 0
    last_stamp_ns: int = 0
    last_bag_time_ns: int = 0
    seconds: float = 0.0
    read_s: float = 0.0
    write_s: float = 0.0
    passes: int = 1

    def summary(self) -> str:
        """One line: messages per topic, transforms stored, refusals by reason."""
        topics = ", ".join(f"{n} on {t}" for t, n in sorted(self.messages.items())) or "none"
        refused = ", ".join(f"{n} {r}" for r, n in sorted(self.refused.items()) if n)
        text = (
            f"bag {self.path}: {topics} messages; {self.stored} of {self.transforms} transforms "
            f"stored in {self.seconds:.2f} s"
        )
        if refused:
            text += f"; refused: {refused}"
        if self.overwritten:
            text += f"; {self.overwritten} overwritten"
        if self.problems:
            text += f"; {len(self.problems)} problem(s): {self.problems[0]}"
        return text


@dataclass
class LoadedBag:
    """A recording loaded into segment ``name`` (closed by its writer, as a stopped writer's).

    ``kept`` tells whether the name stays in /dev/shm (asked with ``segment=``); otherwise the
    caller maps it and then calls :meth:`forget`.
    """

    name: str
    report: LoadReport
    kept: bool

    def forget(self) -> None:
        """Unlink a private segment's name (mappings stay valid); a kept one stays."""
        if not self.kept:
            unlink_segment(self.name)


def segment_name_for(segment: str) -> str:
    """The shared-memory name for ``segment=``: a name (``/x``, ``x``) or ``/dev/shm/x``.

    Raises:
        ValueError: a path outside /dev/shm: shmtf.h's ``shmtf_attach`` and ``shmtf::Buffer`` open
            shared-memory names, so a segment meant for C and C++ lives there.
    """
    text = os.fspath(segment)
    if text.startswith(_SHM_DIR):
        text = "/" + text[len(_SHM_DIR) :]
    elif "/" in text.strip("/"):
        raise ValueError(
            f"segment={segment!r}: a segment is a shared-memory name (like /shmtf_bag_run1, "
            "which is /dev/shm/shmtf_bag_run1), which C (shmtf_attach) and C++ (shmtf::Buffer) "
            "open by that name; a path elsewhere is not supported"
        )
    return normalize_segment_name(text)


def load_bag(
    path: str | Path,
    *,
    segment: str | None = None,
    tf_topic: str = DEFAULT_TF_TOPIC,
    static_topic: str = DEFAULT_STATIC_TOPIC,
    cache_time_ns: int | None = None,
    authority: str = DEFAULT_AUTHORITY,
) -> LoadedBag:
    """Load a recording's transforms into a new segment, sized so that nothing is lost.

    Args:
        path: a rosbag2 bag (directory; sqlite3 or mcap storage) or a ROS 1 ``.bag``.
        segment: keep the segment under this shared-memory name (``/name`` or
            ``/dev/shm/name``) for other processes, C and C++ included; default: a private
            name, to be forgotten once mapped.
        tf_topic, static_topic: the topics to read, for remapped or namespaced robots.
        cache_time_ns: tf2's cache time; default: longer than the recording (keep everything).
        authority: recorded as every sample's publisher.

    Raises:
        BagNotFoundError, BagFormatError, NoTransformTopicsError: see :mod:`shmtf.bag.errors`.
        WriterRunningError: a live writer owns ``segment``.
    """
    if isinstance(cache_time_ns, float):
        raise TypeError("cache_time_ns must be integer nanoseconds")
    started = time.perf_counter()
    with BagSource.open(path, tf_topic=tf_topic, static_topic=static_topic) as src:
        loader, passes = _read(src, cache_time_ns), 1
        result = loader.result()
        if cache_time_ns is None and not keeps_everything(result, default_cache_time(result)):
            # stamps spanning more than the longest cache: read again with tf2's pruning on
            loader, passes = _read(src, default_cache_time(result)), 2
            result = loader.result()
        read_s = time.perf_counter() - started
        sizing = size_for(result, cache_time_ns)
        kept = segment is not None
        name = (
            segment_name_for(segment)
            if segment is not None
            else f"/shmtf_bag_{os.getpid()}_{secrets.token_hex(6)}"
        )
        caps = sizing.capacities
        write_started = time.perf_counter()
        store = TransformStore.create(
            name,
            max_frames=caps.max_frames,
            ring_capacity=caps.ring_capacity,
            name_capacity=caps.name_capacity,
            cache_time_ns=caps.cache_time_ns,
            heartbeat_hz=0,
        )
        try:
            report = LoadReport(str(path), caps, messages=dict(src.counts), passes=passes)
            report.problems.extend(src.skipped)
            report.problems.extend(sizing.notes)
            report.problems.extend(_listed(src, result))
            firsts = loader.write(store.core_writer, authority)
            del loader  # the histories' memory, now in the segment
            if src.read_error:
                report.problems.append(src.read_error)
            _finish(report, store, result)
            report.read_s, report.write_s = read_s, time.perf_counter() - write_started
        except BaseException:
            store.close()
            store.unlink()
            raise
        store.close()
    _log_refusals(firsts, authority)
    report.seconds = time.perf_counter() - started
    for line in report.problems:
        log.warning("bag %s: %s", path, line)
    log.info("%s", report.summary())
    return LoadedBag(name, report, kept)


def _read(src: BagSource, cache_time_ns: int | None) -> _bagscan.Loader:
    """One pass over the bag into a new Loader (no cache time: keep everything).

    A cache time out of range is clamped here and refused, as the writer refuses it, when the
    segment is created.
    """
    cache = 0 if cache_time_ns is None else max(0, min(int(cache_time_ns), _core.CACHE_TIME_MAX))
    loader = _bagscan.Loader(cache_time_ns=cache, listed=_MAX_LISTED)
    src.feed(loader)
    return loader


def _listed(src: BagSource, result: dict[str, Any]) -> list[str]:
    """One line per message refused whole (the first ``_MAX_LISTED``), then a count."""
    lines = [
        f"message on {src.static_topic if static else src.tf_topic} at bag time "
        f"{_core.time_text(bag_time)} refused (TF_MALFORMED_MESSAGE): {why}"
        for static, bag_time, why in result["problems"]
    ]
    more = int(result["malformed"]) - len(lines)
    if more > 0:
        lines.append(f"{more} more messages refused (TF_MALFORMED_MESSAGE)")
    return lines


def _log_refusals(firsts: list[tuple[int, bytes, bytes, int, int]], authority: str) -> None:
    """The first refused transform of each reason, as the writer words it, and how many more."""
    for reason, child, parent, every, count in firsts:
        name = REJECTION_REASONS[reason]
        tags = [REJECTION_REASONS[r] for r in range(1, len(REJECTION_REASONS)) if every & (1 << r)]
        more = f" ({count - 1} more like it in this bag)" if count > 1 else ""
        level = logging.DEBUG if name == "TF_RING_FULL" else logging.ERROR
        writer_log.log(
            level,
            "%s: ignoring transform from %r to %r (authority %r)%s",
            ", ".join(tags or [name]),
            parent.decode("utf-8", "backslashreplace"),
            child.decode("utf-8", "backslashreplace"),
            authority,
            more,
        )


def _finish(report: LoadReport, store: TransformStore, result: dict[str, Any]) -> None:
    counters = store.counters()
    report.transforms = int(result["transforms"])
    report.stored = counters["stored"]
    report.overwritten = counters["overwritten"]
    report.refused = {r: counters[r] for r in _core.REASONS[1:] if counters.get(r)}
    report.first_stamp_ns = int(result["min_stamp_ns"])
    report.last_stamp_ns = int(result["max_stamp_ns"])
    report.last_bag_time_ns = int(result["last_bag_time_ns"])
    # The segment's clock is the recording's: a Buffer's now_ns() is the last receive time.
    store.set_clock(report.last_bag_time_ns, sim=True)
