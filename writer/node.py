"""WriterNode: the rclpy node ``shmtf_writer`` that owns the host's segment.

It declares the writer's ROS parameters, creates the segment (a new
incarnation; refused with ``WriterRunningError`` while another writer lives),
routes shmtf's Python logging into rclpy's logger and attaches a
:class:`~shmtf.ingest.listener.StoreListener` that takes /tf and /tf_static outside the
executor: by default in C, in the rmw's new-message callbacks
(:mod:`shmtf.ingest.rclloop`); else on that C loop's own waiting thread; else on a Python
thread (:mod:`shmtf.ingest.loop`); the start-up line says which and why. The executor that
spins this node runs only the heartbeat timer, ``/clock``, the jump callback and the
parameter services.
The program around it (argument handling, signals, exit codes) is
``shmtf.writer.main``.

Its parameters are in :mod:`shmtf.writer.config`. Its health goes to systemd
(:mod:`shmtf.writer.sdnotify`: ``STATUS=`` once a second, ``WATCHDOG=1`` from the heartbeat's
own health decision, the listener's tick) and to ``/diagnostics``
(:mod:`shmtf.writer.diagnostics`).
"""

from __future__ import annotations

import os
from typing import Any

from rclpy.clock import Clock
from rclpy.clock_type import ClockType
from rclpy.node import Node
from shmtf.writer.config import WriterConfig
from shmtf.writer.logbridge import route_to_rclpy
from shmtf.writer.sdnotify import Notifier
from shmtf.writer.view import SegmentView

from shmtf.ingest.listener import StoreListener
from shmtf.ingest.store import TransformStore

__all__ = ["NODE_NAME", "WriterNode"]

NODE_NAME = "shmtf_writer"
#: Seconds between STATUS= lines to systemd.
_STATUS_PERIOD_S = 1.0
#: WATCHDOG=1 goes out this often within $WATCHDOG_USEC, and at least once a second
#: (sd_notify(3) asks for half; a quarter leaves room for a loaded machine).
_WATCHDOG_FRACTION = 0.25


class WriterNode(Node):
    """The node ``shmtf_writer``: /tf and /tf_static into the host's segment.

    Args:
        **node_kwargs: passed to ``rclpy.node.Node`` (e.g. ``context``, ``cli_args``).

    Raises:
        WriterConfigError: a parameter is invalid (the node is destroyed).
        WriterRunningError: another writer owns the segment; it is left untouched.
        ValueError: the segment cannot be created with these capacities.
    """

    def __init__(self, **node_kwargs: Any) -> None:
        super().__init__(NODE_NAME, **node_kwargs)
        self.store: TransformStore | None = None
        self.listener: StoreListener | None = None
        self.view: SegmentView | None = None
        self.diagnostics: Any = None
        self._status_timer: Any = None
        #: systemd's notification socket (a no-op without $NOTIFY_SOCKET).
        self.notifier = Notifier()
        watchdog = self.notifier.watchdog_s
        self._watchdog_every_s = min(1.0, watchdog * _WATCHDOG_FRACTION) if watchdog else 1.0
        try:
            self.config = WriterConfig.from_node(self)
            caps = self.config.capacities
            self._log_handler = route_to_rclpy(self.get_logger())
            # heartbeat_hz=0: the listener's timer beats from the executor, and only while the
            # ingest thread comes round, so a hung executor or a hung ingest thread shows as a
            # stale writer instead of being masked by a thread that keeps beating.
            self.store = TransformStore.create(
                self.config.segment,
                max_frames=caps.max_frames,
                ring_capacity=caps.ring_capacity,
                name_capacity=caps.name_capacity,
                cache_time_ns=caps.cache_time_ns,
                heartbeat_hz=0,
            )
            self.listener = StoreListener(
                self,
                self.store,
                raw=self.config.raw,
                thread=True,
                heartbeat_hz=self.config.heartbeat_hz,
                on_beat=self._keep_alive,
                slow_tick_s=self._watchdog_every_s,
            )
            self.view = SegmentView(self.store)
            if self.config.diagnostics_hz > 0:
                from shmtf.writer.diagnostics import DiagnosticsPublisher

                self.diagnostics = DiagnosticsPublisher(
                    self,
                    self.view,
                    self.listener,
                    self.config.diagnostics_hz,
                    self.config.use_sim_time,
                )
            if self.notifier.enabled:
                self._status_timer = self.create_timer(
                    _STATUS_PERIOD_S,
                    self._send_status,
                    clock=Clock(clock_type=ClockType.STEADY_TIME),
                )
        except BaseException:
            self.close()
            self.destroy_node()
            raise
        self.get_logger().info(
            f"pid {os.getpid()} writing /tf and /tf_static into {self.store.name} "
            f"(ROS_DOMAIN_ID={os.environ.get('ROS_DOMAIN_ID', '') or '0'}, "
            f"{'raw CDR' if self.config.raw else 'generated-message'} ingest: {self._path()}, "
            f"{'sim time from /clock' if self.config.use_sim_time else 'system time'}, "
            f"heartbeat {self.config.heartbeat_hz:g} Hz, "
            f"/diagnostics {self._diagnostics_text()}, systemd {self._systemd_text()})"
        )

    def _diagnostics_text(self) -> str:
        return f"{self.config.diagnostics_hz:g} Hz" if self.diagnostics is not None else "off"

    def _systemd_text(self) -> str:
        if not self.notifier.enabled:
            return "not notified"
        if self.notifier.watchdog_s is None:
            return "notified, no watchdog"
        return f"notified, watchdog {self.notifier.watchdog_s:g} s"

    def status_line(self) -> str:
        """systemd's STATUS= line: frames, stored, rejected, and what is wrong, if anything."""
        if self.view is None:
            return "not running"
        line = self.view.status_line()
        problem = self.listener.ingest_problem() if self.listener is not None else None
        return f"{line}; {problem}" if problem else line

    def notify_ready(self) -> None:
        """READY=1 to systemd: the segment exists and both subscriptions are created."""
        self.notifier.ready(self.status_line())

    def _keep_alive(self) -> None:
        """The listener's tick found the ingest healthy and beat: WATCHDOG=1, if it is on.

        Only from there: the tick stops when the executor hangs, and skips this while the
        take loop is dead or stuck (a take callback or a store that does not return), so
        systemd's watchdog restarts exactly the writer whose heartbeat readers see stale.
        """
        if self.notifier.is_ready:
            self.notifier.watchdog(self._watchdog_every_s / 2)

    def _send_status(self) -> None:
        if self.notifier.is_ready:
            self.notifier.status(self.status_line())

    def _path(self) -> str:
        """Which take path runs, and why not the C one when it does not."""
        ingest = self.listener.ingest if self.listener is not None else None
        path = getattr(ingest, "path", "executor callbacks")
        why = self.listener.c_loop_unavailable if self.listener is not None else None
        return f"{path} (C take loop unavailable: {why})" if why else path

    def close(self) -> None:
        """Stop listening and mark the segment closed (readers keep its last data)."""
        if self._status_timer is not None:
            self.destroy_timer(self._status_timer)
            self._status_timer = None
        if self.diagnostics is not None:
            self.diagnostics.close()
            self.diagnostics = None
        if self.view is not None:
            self.view.close()
            self.view = None
        if self.listener is not None:
            self.listener.close()
            self.listener = None
        if self.store is not None:
            self.store.close()
            self.store = None
