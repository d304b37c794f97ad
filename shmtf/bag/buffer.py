"""A Buffer over a whole recording: ``shmtf.Buffer.from_bag`` delegates here."""

from __future__ import annotations

from pathlib import Path

from shmtf.bag.load import DEFAULT_AUTHORITY, LoadReport, load_bag
from shmtf.bag.source import DEFAULT_STATIC_TOPIC, DEFAULT_TF_TOPIC
from shmtf.reader.buffer import Buffer

__all__ = ["BagBuffer", "buffer_from_bag"]

_MAP_TIMEOUT_S = 1.0  # the segment exists and is complete; mapping it does not wait on anyone


class BagBuffer(Buffer):
    """A :class:`shmtf.Buffer` over a recording's segment, with the load's :attr:`report`.

    Every method of Buffer works on it. ``segment_name`` is the shared-memory name the segment
    was kept under (``segment=``), or None for a private one.
    """

    report: LoadReport
    segment_name: str | None


def buffer_from_bag(
    path: str | Path,
    *,
    segment: str | None = None,
    tf_topic: str = DEFAULT_TF_TOPIC,
    static_topic: str = DEFAULT_STATIC_TOPIC,
    cache_time_ns: int | None = None,
    authority: str = DEFAULT_AUTHORITY,
) -> BagBuffer:
    """Load ``path`` whole (see :func:`shmtf.bag.load_bag`) and return a Buffer over it.

    Without ``segment`` the segment is private: its name is unlinked once mapped, and its memory
    goes when the Buffer is closed and collected. With ``segment="/name"`` it stays in /dev/shm
    for other processes (``shmtf_attach("/name")`` in C, ``shmtf::Buffer("/name")`` in C++, or
    ``shmtf.Buffer(name="/name")``) until it is unlinked (``shmtf.segment.unlink_segment``).
    """
    loaded = load_bag(
        path,
        segment=segment,
        tf_topic=tf_topic,
        static_topic=static_topic,
        cache_time_ns=cache_time_ns,
        authority=authority,
    )
    try:
        buf = BagBuffer(name=loaded.name, timeout=_MAP_TIMEOUT_S, require_writer=True)
    finally:
        loaded.forget()
    buf.report = loaded.report
    buf.segment_name = loaded.name if loaded.kept else None
    return buf
