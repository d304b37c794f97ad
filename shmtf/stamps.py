"""Times and durations at the API boundary.

Inside shmtf every time is ``int`` nanoseconds, as in tf2's TimePoint. At the
boundary we also take ``rclpy.time.Time`` and ``builtin_interfaces.msg.Time``
(duck-typed, so rclpy is never imported here). A ``float`` stamp is refused:
guessing between seconds and nanoseconds is how transforms end up 10^9 off.
"""

from __future__ import annotations

from typing import Any

__all__ = ["duration_to_seconds", "stamp_to_ns"]


def stamp_to_ns(stamp: Any, what: str = "time") -> int:
    """Return ``stamp`` as integer nanoseconds; ``0`` means "latest" in lookups."""
    if isinstance(stamp, bool):
        raise TypeError(f"{what} must be integer nanoseconds or an rclpy Time, not bool")
    if isinstance(stamp, int):
        return stamp
    nanoseconds = getattr(stamp, "nanoseconds", None)  # rclpy.time.Time
    if isinstance(nanoseconds, int):
        return nanoseconds
    sec, nanosec = (
        getattr(stamp, "sec", None),
        getattr(stamp, "nanosec", None),
    )  # builtin_interfaces Time
    if isinstance(sec, int) and isinstance(nanosec, int):
        return sec * 1_000_000_000 + nanosec
    if isinstance(stamp, float):
        raise TypeError(
            f"{what} must be integer nanoseconds or an rclpy Time, not float {stamp!r}: "
            "shmtf does not guess whether a float means seconds or nanoseconds; "
            "write int(seconds * 1e9) or rclpy.time.Time(seconds=...)"
        )
    if hasattr(stamp, "__index__"):  # numpy integers
        return int(stamp)
    raise TypeError(
        f"{what} must be integer nanoseconds or an rclpy Time, not {type(stamp).__name__}"
    )


def duration_to_seconds(timeout: Any, what: str = "timeout") -> float:
    """Return a timeout in seconds from a float/int of seconds or an rclpy Duration."""
    if timeout is None:
        return 0.0
    nanoseconds = getattr(timeout, "nanoseconds", None)  # rclpy.duration.Duration
    if isinstance(nanoseconds, int):
        return nanoseconds / 1e9
    sec, nanosec = getattr(timeout, "sec", None), getattr(timeout, "nanosec", None)
    if isinstance(sec, int) and isinstance(nanosec, int):
        return sec + nanosec / 1e9
    if isinstance(timeout, (int, float)) and not isinstance(timeout, bool):
        if timeout < 0:
            raise ValueError(f"{what} must not be negative, got {timeout!r}")
        return float(timeout)
    raise TypeError(
        f"{what} must be seconds (float) or an rclpy Duration, not {type(timeout).__name__}"
    )
