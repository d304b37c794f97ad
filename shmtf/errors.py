"""Exceptions raised by shmtf.

The tf2 family (``TransformException`` and its five subclasses) mirrors tf2_py,
which tf2_ros re-exports, so that code written against ``tf2_ros`` catches the
same names with the same messages. The ``Segment*`` family is about the shared
memory itself: missing, foreign, corrupt, or busy.
"""

from __future__ import annotations

__all__ = [
    "ConnectivityException",
    "ExtrapolationException",
    "InvalidArgumentException",
    "LookupException",
    "MalformedMessageError",
    "RosDependencyError",
    "SegmentContendedError",
    "SegmentCorruptError",
    "SegmentError",
    "SegmentNotFoundError",
    "SegmentStartingError",
    "SegmentSupersededError",
    "SegmentVersionError",
    "TimeoutException",
    "TransformException",
    "WriterConfigError",
    "WriterRunningError",
]


class TransformException(Exception):
    """Base of every error a lookup can raise (tf2.TransformException)."""


class LookupException(TransformException):
    """A frame does not exist, or the tree contains a loop (tf2.LookupException)."""


class ConnectivityException(TransformException):
    """The two frames are not part of the same tree (tf2.ConnectivityException)."""


class ExtrapolationException(TransformException):
    """The requested time lies outside the buffered data (tf2.ExtrapolationException)."""


class InvalidArgumentException(TransformException):
    """A frame id is empty or starts with '/' (tf2.InvalidArgumentException)."""


class TimeoutException(TransformException):
    """The transform did not become available within the timeout (tf2.TimeoutException)."""


class SegmentError(Exception):
    """Base of errors about the shared-memory segment itself."""


class SegmentNotFoundError(SegmentError):
    """No segment of that name exists: the writer is not running."""


class SegmentStartingError(SegmentNotFoundError):
    """The segment exists but its writer has not finished creating it (readers wait and retry)."""


class SegmentCorruptError(SegmentError):
    """The segment is not an shmtf segment, is truncated, or holds out-of-range values."""


class SegmentVersionError(SegmentCorruptError):
    """The segment was written in another format version than this reader reads."""


class SegmentContendedError(SegmentError, TransformException):
    """A frame stayed locked by the writer past the retry bound.

    The writer holds a frame locked only inside one insert; a lock that outlasts the bound means
    the writer died in the middle of a write.
    """


class SegmentSupersededError(SegmentError):
    """The mapped segment was replaced by a newer writer incarnation; readers re-attach."""


class WriterRunningError(SegmentError):
    """Another writer owns the segment; there is one writer per segment."""


class MalformedMessageError(ValueError):
    """A serialized TFMessage could not be parsed; it was counted and dropped."""


class RosDependencyError(ImportError):
    """A ROS package the writer or the fallback listener needs (rclpy, tf2_msgs) does not import."""


class WriterConfigError(ValueError):
    """A writer parameter has a wrong type or an out-of-range value."""
