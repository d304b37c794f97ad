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

Its parameters are in :mod:`shmtf.writer.config`.
"""

from __future__ import annotations

import os
from typing import Any

from rclpy.node import Node
from shmtf.writer.config import WriterConfig
from shmtf.writer.logbridge import route_to_rclpy

from shmtf.ingest.listener import StoreListener
from shmtf.ingest.store import TransformStore

__all__ = ["NODE_NAME", "WriterNode"]

NODE_NAME = "shmtf_writer"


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
            f"heartbeat {self.config.heartbeat_hz:g} Hz)"
        )

    def _path(self) -> str:
        """Which take path runs, and why not the C one when it does not."""
        ingest = self.listener.ingest if self.listener is not None else None
        path = getattr(ingest, "path", "executor callbacks")
        why = self.listener.c_loop_unavailable if self.listener is not None else None
        return f"{path} (C take loop unavailable: {why})" if why else path

    def close(self) -> None:
        """Stop listening and mark the segment closed (readers keep its last data)."""
        if self.listener is not None:
            self.listener.close()
            self.listener = None
        if self.store is not None:
            self.store.close()
            self.store = None
