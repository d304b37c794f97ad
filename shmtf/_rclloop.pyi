"""Type stub of shmtf._rclloop (shmtf/core/rclloop.c): the writer's C take loop over rcl."""

from collections.abc import Sequence
from typing import Any

GID_SIZE: int

class Loop:
    def __init__(
        self,
        writer: Any,
        keep: tuple[Any, ...],
        context: int,
        node: int,
        guard: int,
        subs: Sequence[tuple[int, str, bool]],
        wait_ns: int,
        take_limit: int,
        events: bool = True,
        stall_ns: int = 500_000_000,
    ) -> None: ...
    def start(self) -> None: ...
    def stop(self, timeout_s: float = 2.0) -> bool: ...
    def stats(self) -> dict[str, Any]: ...
    def set_beat(self, period_ns: int, watchdog_ns: int) -> None: ...
    def checkin(self) -> None: ...
    def take_rejections(
        self,
    ) -> tuple[list[tuple[int, bytes, bytes, int, str]], tuple[int, ...]]: ...
    def publishers(self) -> dict[bytes, str]: ...
