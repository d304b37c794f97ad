"""The reading side of shmtf: tf2 lookups from any process, no ROS needed.

Nothing here imports rclpy at import time; ``geometry_msgs`` is loaded only
when a tf2_ros-style method has to return a message.
"""

from __future__ import annotations

from shmtf.reader.buffer import Buffer
from shmtf.reader.health import FrameInfo, SegmentSnapshot, WriterStatus, snapshot

__all__ = ["Buffer", "FrameInfo", "SegmentSnapshot", "WriterStatus", "snapshot"]
