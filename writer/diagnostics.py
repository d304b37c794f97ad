"""The writer's health on ``/diagnostics``, where robots look for it.

One ``diagnostic_msgs/DiagnosticArray`` per period (``diagnostics_hz``, 1 Hz by default; 0
publishes nothing), following diagnostic_updater's conventions so that rqt_robot_monitor,
diagnostic_aggregator and Autoware's system monitor show it like any other node's: one
``DiagnosticStatus`` per part, named ``<node name>: <part>``, ``hardware_id`` the host name,
levels OK / WARN / ERROR, a one-line message and ``KeyValue`` details. The parts and their
levels are :mod:`shmtf.writer.statuses`.

The segment is read through a read-only mapping of its own and the core's lock-free reader,
never through the store's lock: a store stuck under its lock (the very case ``loop`` must
report) does not stall the executor here. The timer is a steady one, so a paused simulation
does not pause the diagnostics; the array's stamp is the node's ROS time, as
diagnostic_updater's.
"""

from __future__ import annotations

import socket
import time
from typing import TYPE_CHECKING, Any

from diagnostic_msgs.msg import (  # type: ignore[import-untyped]
    DiagnosticArray,
    DiagnosticStatus,
    KeyValue,
)
from rclpy.clock import Clock
from rclpy.clock_type import ClockType
from shmtf.writer.statuses import HealthInput, LoopState, PartStatus, WriterHealth

if TYPE_CHECKING:
    from rclpy.node import Node
    from shmtf.writer.view import SegmentView

    from shmtf.ingest.listener import StoreListener

__all__ = ["TOPIC", "DiagnosticsPublisher", "loop_state"]

TOPIC = "/diagnostics"


def loop_state(listener: StoreListener | None) -> LoopState:
    """The take loop's state, as the listener knows it (health checks only, never a lock)."""
    if listener is None:
        return LoopState("none", "none", "the writer is not listening")
    ingest = listener.ingest
    if ingest is None:
        return LoopState("executor callbacks", "executor", None, None, listener.c_loop_unavailable)
    stats: dict[str, Any] = ingest.stats() if hasattr(ingest, "stats") else {}
    mode = str(stats.get("mode", "python"))
    last = int(stats.get("last_pass_ns", getattr(ingest, "last_pass_ns", 0)))
    oldest = max(0.0, (time.monotonic_ns() - last) / 1e9) if last else None
    return LoopState(
        str(getattr(ingest, "path", mode)),
        mode,
        listener.ingest_problem(),
        oldest,
        listener.c_loop_unavailable,
    )


class DiagnosticsPublisher:
    """Publish the writer's :class:`~shmtf.writer.statuses.WriterHealth` on ``/diagnostics``.

    Args:
        node: the writer node (its name prefixes every status; its executor runs the timer).
        view: the segment, read lock-free.
        listener: the writer's listener (the take loop's state), or None.
        rate_hz: publications per second (positive).
        use_sim_time: whether the writer follows ``/clock``.
    """

    def __init__(
        self,
        node: Node,
        view: SegmentView,
        listener: StoreListener | None,
        rate_hz: float,
        use_sim_time: bool,
    ) -> None:
        if rate_hz <= 0:
            raise ValueError(f"rate_hz must be positive, got {rate_hz}")
        self._node = node
        self._view = view
        self._listener = listener
        self._use_sim_time = use_sim_time
        self._health = WriterHealth(view.capacities)
        self._prefix = node.get_name()
        self._hardware_id = socket.gethostname()
        self._pub = node.create_publisher(DiagnosticArray, TOPIC, 10)
        self._timer = node.create_timer(
            1.0 / rate_hz, self.publish, clock=Clock(clock_type=ClockType.STEADY_TIME)
        )
        self.publish()  # a first array at once: rates start from it

    def statuses(self) -> list[PartStatus]:
        """This period's statuses (and what the next period's rates start from)."""
        header, frames = self._view.read()
        return self._health.update(
            HealthInput(
                time.monotonic_ns(), header, frames, loop_state(self._listener), self._use_sim_time
            )
        )

    def publish(self) -> None:
        """Build and publish one ``DiagnosticArray``."""
        msg = DiagnosticArray()
        msg.header.stamp = self._node.get_clock().now().to_msg()
        msg.status = [self._to_msg(s) for s in self.statuses()]
        self._pub.publish(msg)

    def _to_msg(self, status: PartStatus) -> Any:
        return DiagnosticStatus(
            level=bytes([int(status.level)]),
            name=f"{self._prefix}: {status.part}",
            message=status.message,
            hardware_id=self._hardware_id,
            values=[KeyValue(key=k, value=v) for k, v in status.values],
        )

    def close(self) -> None:
        """Destroy the timer and the publisher."""
        self._node.destroy_timer(self._timer)
        self._node.destroy_publisher(self._pub)
