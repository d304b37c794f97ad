"""Noticing that ROS time went backwards, as tf2_ros does before clearing its buffer.

A bag played with ``--loop`` or a simulator reset makes ROS time jump back. The
history then holds transforms "from the future" that would shadow the new ones
(tf2 refuses data older than ``newest - cache_time`` as ``TF_OLD_DATA``), so
tf2_ros clears its buffer when time jumps back by more than a second. The
writer does the same for the segment everyone reads.

This module is plain Python (no rclpy) so the rule can be tested on its own.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["DEFAULT_JUMP_THRESHOLD_NS", "BackwardJump", "BackwardJumpDetector"]

#: tf2_ros clears when ROS time jumps back by more than this (1 s).
DEFAULT_JUMP_THRESHOLD_NS = 1_000_000_000


@dataclass(frozen=True)
class BackwardJump:
    """ROS time went from ``before_ns`` back to ``after_ns`` (integer nanoseconds)."""

    before_ns: int
    after_ns: int

    @property
    def size_ns(self) -> int:
        """How far back time went, in nanoseconds (positive)."""
        return self.before_ns - self.after_ns

    def describe(self) -> str:
        """One line for the log: how far, from when to when, in seconds."""
        return (
            f"ROS time jumped back by {self.size_ns / 1e9:.3f} s "
            f"({self.before_ns / 1e9:.6f} -> {self.after_ns / 1e9:.6f})"
        )


class BackwardJumpDetector:
    """Watch successive readings of ROS time and report jumps back beyond a threshold.

    Small steps back (jitter, out-of-order ``/clock``) are not jumps: only a
    fall of more than ``threshold_ns`` below the previous reading is. Time
    moving forward, by any amount, never is.
    """

    def __init__(self, threshold_ns: int = DEFAULT_JUMP_THRESHOLD_NS) -> None:
        if threshold_ns <= 0:
            raise ValueError(f"threshold_ns must be positive, got {threshold_ns}")
        self.threshold_ns = int(threshold_ns)
        self._last: int | None = None

    def observe(self, now_ns: int) -> BackwardJump | None:
        """Record a reading of ROS time; return the jump if it fell back past the threshold."""
        last, self._last = self._last, int(now_ns)
        if last is not None and last - now_ns > self.threshold_ns:
            return BackwardJump(last, int(now_ns))
        return None

    def reset(self, now_ns: int | None = None) -> None:
        """Forget the previous reading (after a jump was handled elsewhere), or set it."""
        self._last = None if now_ns is None else int(now_ns)
