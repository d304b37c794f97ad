"""Type stubs for shmtf's C11 core (shmtf/core/*.c)."""

from typing import Any

import numpy as np
import numpy.typing as npt
from typing_extensions import Buffer as _Buf

FORMAT_VERSION: int
HEADER_SIZE: int
SAMPLE_SIZE: int
AUTHORITY_CAPACITY: int
STATE_INITIALIZING: int
STATE_OPEN: int
STATE_CLOSED: int
STATE_SUPERSEDED: int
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
    def lookup_many(
        self, target: str, source: str, stamps: Any, out_t: Any, out_q: Any, /
    ) -> bool:
        """Fill out_t (N,3) and out_q (N,4); True when the batch kernel answered (not per stamp)."""
    def transform_points(
        self, target: str, source: str, stamps: Any, points: Any, out: Any, /
    ) -> bool:
        """Map points (N,3) into out; True when the batch kernel answered (not per stamp)."""
    def all_frames_as_string(self) -> str: ...
    def frames(self) -> list[dict[str, Any]]: ...
    def samples(
        self, name: str, /
    ) -> list[tuple[int, str, tuple[float, float, float], tuple[float, float, float, float]]]: ...
    def header(self) -> dict[str, Any]: ...
    def frame_names(self) -> list[str]: ...
    def state(self) -> int | None: ...
    def clock(self) -> tuple[int, int, int]: ...
    def release(self) -> None: ...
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
    transform_stamped: type, header: type, time: type, transform: type, vector3: type,
    quaternion: type, /,
) -> None: ...
def to_message(t: Transform, /) -> Any: ...
