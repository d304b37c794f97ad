"""A consistent look at what a segment holds: header, writer health, frames.

This is what ``shmtf-dump`` prints and what a health check reads. It maps the
segment read-only and never disturbs the writer.
"""

from __future__ import annotations

import dataclasses
import enum
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

from shmtf import _core
from shmtf.segment import open_segment, writer_pid_here
from shmtf.visibility import describe_writer_pid

__all__ = [
    "STALE_AFTER_S",
    "FrameInfo",
    "SegmentSnapshot",
    "WriterStatus",
    "frames_yaml",
    "snapshot",
    "writer_status",
]

#: A writer whose heartbeat is older than this is reported stale (it beats at 20 Hz); the C
#: core's limit (SHMTF_WRITER_STALE_NS), which also makes the decision (writer_status).
STALE_AFTER_S = _core.WRITER_STALE_NS / 1e9


class WriterStatus(str, enum.Enum):
    """What the header says about the writer."""

    ALIVE = "alive"  # open, heartbeat fresh
    STALE = "stale"  # open, but no heartbeat for STALE_AFTER_S: crashed or hung
    CLOSED = "closed"  # shut down cleanly; the data is its last
    SUPERSEDED = "superseded"  # a newer writer replaced this segment
    STARTING = "starting"  # still formatting the segment
    NO_SEGMENT = "no segment"  # no writer has created the segment yet (Buffer.writer_status)


#: WriterStatus by the C core's liveness code (_core.writer_liveness).
_BY_CODE = tuple(WriterStatus(name) for name in _core.WRITER_LIVENESS_NAMES)


def writer_status(state: int, heartbeat_age_s: float) -> WriterStatus:
    """The writer's health from the header's state word and the age of its heartbeat.

    The C core decides (liveness.c, as the C API's shmtf_get_writer_status does).
    """
    return _writer_status_ns(state, math.ceil(heartbeat_age_s * 1e9))


def _writer_status_ns(state: int, heartbeat_age_ns: int) -> WriterStatus:
    return _BY_CODE[_core.writer_liveness(state, max(heartbeat_age_ns, 0))]


@dataclass(frozen=True)
class FrameInfo:
    """One frame's bookkeeping, read under its seqlock.

    ``parent`` is the parent of the newest sample (None for a frame known only
    as a parent). Times are integer nanoseconds as stored; for a static frame
    they are the stamp it was published with, which tf2 treats as timeless
    (``span_ns`` and ``rate_hz`` follow tf2 and count it as 0).
    """

    name: str
    parent: str | None
    kind: str  # "dynamic", "static", or "none" (known only as a parent)
    count: int
    newest_ns: int
    oldest_ns: int
    authority: str
    inserts: int
    last_insert_mono_ns: int
    #: Format v2: the publisher before the current one, when a second node published this
    #: frame ("" when only one ever did), and how many times the publisher changed.
    other_authority: str = ""
    authority_changes: int = 0

    @property
    def publishers(self) -> tuple[str, ...]:
        """The nodes seen publishing this frame: one, or two when another one did too."""
        names = [a for a in (self.authority, self.other_authority) if a]
        return tuple(dict.fromkeys(names))

    @property
    def is_static(self) -> bool:
        """Whether the frame came from /tf_static."""
        return self.kind == "static"

    @property
    def span_ns(self) -> int:
        """newest - oldest: tf2's buffer_length, in nanoseconds."""
        return 0 if self.is_static else self.newest_ns - self.oldest_ns

    @property
    def rate_hz(self) -> float:
        """tf2's rate: samples over max(span, 100 µs)."""
        return self.count * 1e9 / max(self.span_ns, 100_000) if self.count else 0.0


@dataclass(frozen=True)
class SegmentSnapshot:
    """The header and every frame of a segment, at one moment."""

    name: str
    mapped_size: int
    header: dict[str, Any]
    frames: list[FrameInfo] = field(default_factory=list)
    taken_mono_ns: int = 0
    #: The pid of the process holding the writer's lock, in this process's pid namespace: 0
    #: when none visible here does, None when unknown (shmtf.segment.writer_pid_here).
    writer_pid_here: int | None = None

    @property
    def heartbeat_age_s(self) -> float:
        """Seconds since the writer's last heartbeat (CLOCK_MONOTONIC, shared by the host)."""
        return max(0.0, (self.taken_mono_ns - int(self.header["heartbeat_mono_ns"])) / 1e9)

    @property
    def status(self) -> WriterStatus:
        """The writer's health as the header tells it."""
        age_ns = self.taken_mono_ns - int(self.header["heartbeat_mono_ns"])
        return _writer_status_ns(int(self.header["state"]), age_ns)

    @property
    def writer_pid_text(self) -> str:
        """The writer's pid as it holds in this process's pid namespace, for a person."""
        alive = self.status is WriterStatus.ALIVE
        return describe_writer_pid(int(self.header["writer_pid"]), self.writer_pid_here, alive)

    @property
    def writer_time_ns(self) -> int:
        """The writer's current ROS time (system or sim), as of its last heartbeat."""
        return int(self.header["writer_time_ns"])

    @property
    def writer_now_ns(self) -> int:
        """The writer's ROS time at the moment of the snapshot, as well as the header tells it.

        The header holds the writer's time at its last heartbeat, up to 50 ms earlier (it
        beats at 20 Hz), against which a fresh sample would look younger than zero. For a
        live writer on system time the time since that heartbeat is added; simulated time
        may be paused or scaled, and a dead writer's clock has stopped, so there the
        heartbeat's time is used as it is.
        """
        now = self.writer_time_ns
        on_system_time = int(self.header["clock_kind"]) == _core.CLOCK_SYSTEM
        if self.status is WriterStatus.ALIVE and on_system_time:
            now += max(0, self.taken_mono_ns - int(self.header["heartbeat_mono_ns"]))
        return now

    def age_s(self, frame: FrameInfo) -> float | None:
        """Age of a frame's newest sample against the writer's clock (None for static frames)."""
        if frame.is_static or frame.count == 0:
            return None
        return (self.writer_now_ns - frame.newest_ns) / 1e9


def snapshot(name: str | None = None) -> SegmentSnapshot:
    """Map segment ``name`` read-only and read everything once.

    Raises:
        SegmentNotFoundError: the segment does not exist.
        SegmentVersionError: it has another format version.
        SegmentCorruptError: it is not a valid shmtf segment.
    """
    mapping = open_segment(name)
    try:
        reader = _core.Reader(mapping.map)
        try:
            frames = [FrameInfo(**f) for f in reader.frames()]
            header = dict(reader.header())
            taken = time.monotonic_ns()
        finally:
            reader.release()
        holder = writer_pid_here(mapping.name)
        return SegmentSnapshot(mapping.name, len(mapping.map), header, frames, taken, holder)
    finally:
        mapping.close()


def frames_yaml(frames: Sequence[FrameInfo]) -> str:
    """tf2's allFramesAsYAML of these frames, byte for byte (``[]`` when there are none).

    The text, times included, is built by the C core, the same code that builds
    ``Buffer.all_frames_as_yaml()`` and the C and C++ APIs' dumps.
    """
    return _core.frames_yaml([dataclasses.asdict(f) for f in frames])
