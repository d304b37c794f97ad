"""Type stubs for shmtf's C11 core (shmtf/core/*.c)."""

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import numpy.typing as npt
from typing_extensions import Buffer as _Buf

VERSION: str
FORMAT_VERSION: int
HEADER_SIZE: int
SAMPLE_SIZE: int
AUTHORITY_CAPACITY: int
MAX_FRAMES_LIMIT: int
RING_CAPACITY_LIMIT: int
NAME_CAPACITY_LIMIT: int
SEGMENT_NAME_MAX: int
MAGIC: bytes
HEADER_OFFSETS: dict[str, int]
WRITER_STALE_NS: int
CONTENDED_NS: int
WRITER_LIVENESS_NAMES: tuple[str, ...]
STAMP_MIN: int  # the stamps a builtin_interfaces/Time carries, in ns
STAMP_MAX: int
CACHE_TIME_MAX: int  # the longest builtin_interfaces/Duration, in ns
STATE_INITIALIZING: int
STATE_OPEN: int
STATE_CLOSED: int
STATE_SUPERSEDED: int
CLOCK_SYSTEM: int
CLOCK_SIM: int
REASONS: tuple[str, ...]

class Transform:
    """A rigid transform from child_frame_id (source) into frame_id (target) at stamp_ns."""

    def __init__(
        self,
        translation: Any,
        rotation: Any,
        stamp_ns: int = 0,
        frame_id: str = "",
        child_frame_id: str = "",
    ) -> None: ...
    @property
    def translation(self) -> npt.NDArray[np.float64]: ...
    @property
    def rotation(self) -> npt.NDArray[np.float64]: ...
    @property
    def stamp_ns(self) -> int: ...
    @property
    def frame_id(self) -> str: ...
    @property
    def child_frame_id(self) -> str: ...
    def as_matrix(self) -> npt.NDArray[np.float64]: ...

class Reader:
    incarnation: int
    def __init__(self, buffer: _Buf) -> None: ...
    def lookup(self, target: str, source: str, time_ns: int, /) -> Transform: ...
    def lookup_full(
        self, target: str, target_time: int, source: str, source_time: int, fixed: str, /
    ) -> Transform: ...
    def can_transform(self, target: str, source: str, time_ns: int, /) -> tuple[bool, str]: ...
    def can_transform_full(
        self, target: str, target_time: int, source: str, source_time: int, fixed: str, /
    ) -> tuple[bool, str]: ...
    def lookup_many(self, target: str, source: str, stamps: Any, out_t: Any, out_q: Any, /) -> bool:
        """Fill out_t (N,3) and out_q (N,4); True when the batch kernel answered (not per stamp)."""
    def transform_points(
        self, target: str, source: str, stamps: Any, points: Any, out: Any, /
    ) -> bool:
        """Map points (N,3) into out; True when the batch kernel answered (not per stamp)."""
    def all_frames_as_string(self) -> str: ...
    def all_frames_as_yaml(self) -> str: ...
    def frames(self) -> list[dict[str, Any]]:
        """Per frame, in id order: name, parent, kind, count, newest_ns, oldest_ns, authority,
        inserts, last_insert_mono_ns, and (format v2) other_authority, authority_changes."""
    def samples(
        self, name: str, /
    ) -> list[tuple[int, str, tuple[float, float, float], tuple[float, float, float, float]]]: ...
    def header(self) -> dict[str, Any]:
        """The header fields (docs/format.md §3) by name, with ``rejected`` by tag; format v2
        adds ``notify`` (the writer's futex word) and ``authority_changes``."""
    def frame_names(self) -> list[str]: ...
    def state(self) -> int | None: ...
    def clock(self) -> tuple[int, int, int]: ...
    def release(self) -> None: ...
    # local transforms (reader/local.py): this reader's segment answered with a shared one
    shared: Reader | None
    def set_shared(self, reader: Reader | None, /) -> None: ...
    def touch(self) -> None: ...
    def note_frames(self) -> None: ...
    def ordered_frame_names(self) -> list[str]: ...
    def latest_common_time(self, target: str, source: str, /) -> int: ...
    def velocity(
        self,
        tracking: str,
        observation: str,
        reference: str,
        point: tuple[float, float, float],
        reference_point_frame: str,
        time_ns: int,
        interval_ns: int,
        /,
    ) -> tuple[tuple[float, float, float], tuple[float, float, float], int]: ...
    # waits that wake on new data (the header's notify word, a futex)
    def notify_word(self) -> int: ...
    def wait_notify(self, last: int, timeout_ns: int, /) -> int: ...

class Writer:
    def __init__(self, buffer: _Buf) -> None: ...
    def set_transform(
        self,
        parent: str,
        child: str,
        stamp: int,
        tx: float,
        ty: float,
        tz: float,
        qx: float,
        qy: float,
        qz: float,
        qw: float,
        static: bool,
        authority: str,
        /,
    ) -> tuple[int, int]: ...
    def ingest_cdr(
        self, data: _Buf, static: bool, authority: str, rejects: list[Any], /
    ) -> int: ...
    def count_message(self) -> None: ...
    def reject(self, reason: int, /) -> None:
        """Count a transform refused before it reached the core, by reason code."""
    def clear(self) -> None: ...
    def heartbeat(self, writer_time_ns: int, clock_kind: int, /) -> None: ...
    def set_state(self, state: int, /) -> None: ...
    def header(self) -> dict[str, Any]: ...
    def release(self) -> None: ...
    def _hold(self, seconds: float, /) -> None: ...

writer_api: Any  # capsule lent to shmtf._rclloop

class BufferBase:
    _reader: Reader | None
    def lookup(
        self, target_frame: str, source_frame: str, time: Any = 0, timeout: Any = 0.0
    ) -> Transform: ...
    def lookup_transform(
        self, target_frame: str, source_frame: str, time: Any, timeout: Any = None
    ) -> Any: ...

def format(
    buffer: _Buf,
    max_frames: int,
    ring_capacity: int,
    name_capacity: int,
    cache_time_ns: int,
    incarnation: int,
    pid: int,
    created_ns: int,
) -> None: ...
def segment_size(max_frames: int, name_capacity: int, ring_capacity: int, /) -> int: ...
def set_state(buffer: _Buf, state: int, /) -> None: ...
def set_message_classes(
    transform_stamped: type,
    header: type,
    time: type,
    transform: type,
    vector3: type,
    quaternion: type,
    /,
) -> None: ...
def to_message(t: Transform, /) -> Any: ...
def set_contended_budget(budget_ns: int, /) -> int:
    """Set how long this thread's lookups wait out a frame left mid-write; returns the previous."""

def writer_liveness(state: int, heartbeat_age_ns: int, /) -> int:
    """The writer's liveness, an index into WRITER_LIVENESS_NAMES (the C core decides)."""

def rotation_read_back(
    x: float, y: float, z: float, w: float, /
) -> tuple[float, float, float, float]: ...
def time_text(ns: int, /) -> str:
    """tf2's time text (displayTimePoint): seconds with six decimals, split as durationToSec."""

def frames_yaml(frames: Sequence[Mapping[str, Any]], /) -> str:
    """tf2's allFramesAsYAML of frame mappings with Reader.frames()' fields."""

# the file-trust check (core/trust.c, core/py_trust.c)
SHM_DIR: str
WRITER_USER_ENV: str
TRUST_WRITER_ACCOUNT: int
TRUST_OWN_ACCOUNT: int
TRUST_OWN_PRIVATE: int

def trust_open(
    name: str, writable: bool = False, owners: int = ...
) -> tuple[int, int, int, int, int]: ...
def trust_refusal(name: str, st_mode: int, st_uid: int, owners: int, /) -> str | None: ...
def describe_uid(uid: int, /) -> str: ...
