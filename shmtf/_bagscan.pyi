"""Type stubs for shmtf._bagscan (shmtf/core/bagscan.c): loading a recording in one pass."""

from collections.abc import Iterable
from typing import Any

from typing_extensions import Buffer as _Buf

class Loader:
    """A recording's transforms loaded in one pass with tf2's rules (shmtf/core/bagload.c), then
    written to a fresh segment at once."""

    def __init__(self, cache_time_ns: int = 0, listed: int = 20) -> None: ...
    def feed(
        self, messages: Iterable[tuple[Any, int, _Buf]], static_connections: tuple[Any, ...], /
    ) -> None:
        """Load every (connection, bag_time_ns, data); a static connection's are static."""
    def add(self, data: _Buf, static: bool, bag_time_ns: int, /) -> None:
        """Load one serialized TFMessage."""
    def refuse(self, static: bool, bag_time_ns: int, why: str, /) -> None:
        """Count a message refused whole before parsing."""
    def result(self) -> dict[str, Any]:
        """messages, malformed, transforms, stored, overwritten, rejected, frames, ring_needed,
        largest_frame, max_name_bytes, min_stamp_ns, max_stamp_ns, last_bag_time_ns, problems."""
    def write(self, writer: Any, authority: str, /) -> list[tuple[int, bytes, bytes, int, int]]:
        """Fill a fresh segment's _core.Writer; the first refusal of each reason."""
