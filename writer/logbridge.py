"""Route shmtf's Python log records into an rclpy logger.

``TransformStore`` logs through Python's ``logging`` (logger ``shmtf.writer``)
so that it stays usable without ROS. Inside the writer node those records
should look like every other ROS log line: same console format, same
``--ros-args --log-level`` control, and a copy on ``/rosout``. This handler
does that forwarding; nothing else in shmtf depends on it.
"""

from __future__ import annotations

import logging
from typing import Any

__all__ = ["RclpyLogHandler", "route_to_rclpy"]


class RclpyLogHandler(logging.Handler):
    """A ``logging.Handler`` that hands each record to an rclpy ``RcutilsLogger``.

    rclpy remembers the severity of every call site and refuses a call site
    that changes it, so each severity is forwarded from its own line.
    """

    def __init__(self, ros_logger: Any) -> None:
        super().__init__(logging.DEBUG)
        self.ros_logger = ros_logger

    def emit(self, record: logging.LogRecord) -> None:
        """Forward one record at the matching rclpy severity."""
        try:
            msg = self.format(record)
            level = record.levelno
            if level >= logging.CRITICAL:
                self.ros_logger.fatal(msg)
            elif level >= logging.ERROR:
                self.ros_logger.error(msg)
            elif level >= logging.WARNING:
                self.ros_logger.warning(msg)
            elif level >= logging.INFO:
                self.ros_logger.info(msg)
            else:
                self.ros_logger.debug(msg)
        except Exception:
            self.handleError(record)


def route_to_rclpy(ros_logger: Any, name: str = "shmtf") -> RclpyLogHandler:
    """Send the records of Python logger ``name`` (and its children) to ``ros_logger`` only.

    The Python logger's level follows the rclpy logger's effective level, so
    ``--ros-args --log-level debug`` also shows shmtf's debug lines (duplicate
    stamps, full rings). Returns the handler so that it can be removed.
    """
    handler = RclpyLogHandler(ros_logger)
    py_logger = logging.getLogger(name)
    py_logger.addHandler(handler)
    py_logger.propagate = False
    try:
        py_logger.setLevel(int(ros_logger.get_effective_level()) or logging.INFO)
    except Exception:
        py_logger.setLevel(logging.INFO)
    return handler
