"""Loading a whole recording into a segment: the first pass sizes it, the second fills it.

The first pass parses every transform message with the writer's C parser (``shmtf._bagscan``)
and counts samples per frame; :func:`shmtf.bag.sizing.size_for` turns the counts into capacities
under which nothing is pruned or overwritten. The second pass feeds the same bytes, in bag order,
to the writer's ingest path (:meth:`shmtf.ingest.TransformStore.ingest_cdr`): tf2's insert rules,
refusals counted in the segment's header by reason and logged as the writer logs them.
"""

from __future__ import annotations

import logging
import os
import secrets
import time
from dataclasses import dataclass, field
from pathlib import Path

from shmtf import _bagscan, _core
from shmtf.bag.sizing import size_for
from shmtf.bag.source import DEFAULT_STATIC_TOPIC, DEFAULT_TF_TOPIC, BagSource
from shmtf.ingest.store import TransformStore
from shmtf.naming import normalize_segment_name
from shmtf.segment import Capacities, unlink_segment

__all__ = ["DEFAULT_AUTHORITY", "LoadReport", "LoadedBag", "load_bag", "segment_name_for"]

log = logging.getLogger("shmtf.bag")

#: The authority recorded for every sample of a recording (the "broadcaster" in the YAML dump).
DEFAULT_AUTHORITY = "bag"
_MAX_LISTED = 20  # messages refused whole that the report lists one by one
_SHM_DIR = "/dev/shm/"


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
    first_pass_s: float = 0.0
    second_pass_s: float = 0.0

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
        scan, problems = _first_pass(src)
        first_pass_s = time.perf_counter() - started
        sizing = size_for(scan, cache_time_ns)
        kept = segment is not None
        name = (
            segment_name_for(segment)
            if segment is not None
            else f"/shmtf_bag_{os.getpid()}_{secrets.token_hex(6)}"
        )
        caps = sizing.capacities
        store = TransformStore.create(
            name,
            max_frames=caps.max_frames,
            ring_capacity=caps.ring_capacity,
            name_capacity=caps.name_capacity,
            cache_time_ns=caps.cache_time_ns,
            heartbeat_hz=0,
        )
        try:
            report = LoadReport(str(path), caps, messages=dict(src.counts))
            report.problems.extend(src.skipped)
            report.problems.extend(sizing.notes)
            report.problems.extend(problems)
            second_started = time.perf_counter()
            last_bag_time = _second_pass(src, store, authority)
            report.second_pass_s = time.perf_counter() - second_started
            report.first_pass_s = first_pass_s
            if src.read_error:
                report.problems.append(src.read_error)
            _finish(report, store, scan, last_bag_time)
        except BaseException:
            store.close()
            store.unlink()
            raise
        store.close()
    report.seconds = time.perf_counter() - started
    for line in report.problems:
        log.warning("bag %s: %s", path, line)
    log.info("%s", report.summary())
    return LoadedBag(name, report, kept)


def _first_pass(src: BagSource) -> tuple[dict[str, object], list[str]]:
    scan = _bagscan.Scan()
    problems: list[str] = []
    refused = 0
    for rec in src.records():
        why = (
            rec.why or "not converted to CDR" if rec.cdr is None else scan.add(rec.cdr, rec.static)
        )
        if isinstance(why, str):
            refused += 1
            if refused <= _MAX_LISTED:
                topic = src.static_topic if rec.static else src.tf_topic
                problems.append(
                    f"message on {topic} at bag time {_core.time_text(rec.bag_time_ns)} refused "
                    f"(TF_MALFORMED_MESSAGE): {why}"
                )
    if refused > _MAX_LISTED:
        problems.append(f"{refused - _MAX_LISTED} more messages refused (TF_MALFORMED_MESSAGE)")
    return scan.result(), problems


def _second_pass(src: BagSource, store: TransformStore, authority: str) -> int:
    """Feed every message to the store in bag order; return the last bag time read."""
    ingest = store.ingest_cdr
    writer = store.core_writer
    malformed = _core.REASONS.index("TF_MALFORMED_MESSAGE")
    last = 0
    for rec in src.records():
        last = rec.bag_time_ns
        if rec.cdr is None:  # a ROS 1 message that did not convert: counted as the writer does
            writer.count_message()
            writer.reject(malformed)
            continue
        ingest(rec.cdr, static=rec.static, authority=authority)
    return last


def _finish(
    report: LoadReport,
    store: TransformStore,
    scan: dict[str, object],
    last_bag_time: int,
) -> None:
    counters = store.counters()
    report.transforms = int(scan["transforms"])  # type: ignore[call-overload]
    report.stored = counters["stored"]
    report.overwritten = counters["overwritten"]
    report.refused = {r: counters[r] for r in _core.REASONS[1:] if counters.get(r)}
    report.first_stamp_ns = int(scan["min_stamp_ns"])  # type: ignore[call-overload]
    report.last_stamp_ns = int(scan["max_stamp_ns"])  # type: ignore[call-overload]
    report.last_bag_time_ns = last_bag_time
    # The segment's clock is the recording's: a Buffer's now_ns() is the last receive time.
    store.set_clock(last_bag_time, sim=True)
