"""Type stubs for shmtf._bagscan (shmtf/core/bagscan.c): the first pass over a recording."""

from typing import Any

from typing_extensions import Buffer as _Buf

class Scan:
    """Counts of a recording's TFMessages, per frame (one leading '/' stripped)."""

    def __init__(self) -> None: ...
    def add(self, data: _Buf, static: bool, /) -> int | str:
        """Count one serialized TFMessage: its transform count, or why it does not parse."""
    def result(self) -> dict[str, Any]:
        """frames {name: (dynamic, static)}, messages, transforms, malformed, max_name_bytes,
        min_stamp_ns, max_stamp_ns."""
