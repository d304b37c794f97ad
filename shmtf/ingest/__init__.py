"""Feeding a segment from /tf: what the writer and a Buffer's fallback both use.

``TransformStore`` (:mod:`shmtf.ingest.store`) is a segment with tf2's insert rules;
``StoreListener`` (:mod:`shmtf.ingest.listener`) subscribes to ``/tf`` and ``/tf_static``
and feeds one. The writer (``shmtf.writer``) feeds the shared segment with them, and a
reader's fallback (``shmtf.reader.fallback``) a private one, so the reader never imports
the writer. Only the store is imported here: the listener needs rclpy, so it is
imported by name where a ROS node runs.
"""

from __future__ import annotations

from shmtf.ingest.store import DEFAULT_HEARTBEAT_HZ, REJECTION_REASONS, TransformStore

__all__ = ["DEFAULT_HEARTBEAT_HZ", "REJECTION_REASONS", "TransformStore"]
