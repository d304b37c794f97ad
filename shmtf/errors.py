"""Exceptions raised by shmtf.

The tf2 family (``TransformException`` and its five subclasses) mirrors tf2_py,
which tf2_ros re-exports, so that code written against ``tf2_ros`` catches the
same names with the same messages. The ``Segment*`` family is about the shared
memory itself: missing, foreign, corrupt, or busy.

Everything a lookup, ``can_transform`` or ``transform()`` can raise is a
``TransformException``, the segment errors included: a node's ``except
TransformException`` (tf2_ros's idiom around every lookup) must keep it running
when the segment goes away or is found corrupt mid-flight, as it would for a
missing frame. So the segment errors a lookup can meet derive from both
families; only the writer's own errors (:class:`WriterRunningError`) do not.
"""

from __future__ import annotations

__all__ = [
    "ConnectivityException",
    "ExtrapolationException",
    "InvalidArgumentException",
    "LookupException",
    "MalformedMessageError",
    "RosDependencyError",
    "SegmentAccessError",
    "SegmentContendedError",
    "SegmentCorruptError",
    "SegmentError",
    "SegmentNotFoundError",
    "SegmentStartingError",
    "SegmentSupersededError",
    "SegmentUntrustedError",
    "SegmentVersionError",
    "TimeoutException",
    "TransformException",
    "TypeException",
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


class TypeException(TransformException):
    """``transform()`` was given an object of a type no conversion is registered for.

    tf2_ros raises its ``buffer_interface.TypeException`` here; shmtf's is also a
    TransformException, so that nothing ``transform()`` raises escapes a node's
    ``except TransformException``. ``errstr`` holds the message, as in tf2_ros.
    """

    def __init__(self, errstr: str) -> None:
        super().__init__(errstr)
        self.errstr = errstr


class SegmentError(Exception):
    """Base of errors about the shared-memory segment itself."""


class SegmentNotFoundError(SegmentError, TransformException):
    """No segment of that name exists here: the writer is not running, or, in a container that
    does not share the host's /dev/shm, its segment is not visible (the message says which it
    can tell: ``shmtf.visibility``).

    A TransformException too: a lookup meets it when the writer that was replaced went away.
    """


class SegmentStartingError(SegmentNotFoundError):
    """The segment exists but its writer has not finished creating it (readers wait and retry)."""


class SegmentCorruptError(SegmentError, TransformException):
    """The segment is not an shmtf segment, is truncated, or holds out-of-range values.

    A TransformException too: the C core validates every read, so a lookup can meet it.
    """


class SegmentUntrustedError(SegmentCorruptError):
    """The file at the segment's name is not one to read or to replace: the message says why.

    Readers accept only a regular file owned by the writer's account (root, their own uid, or
    the uid or user ``SHMTF_WRITER_USER`` names) that nobody else can write; the writer only
    touches files of its own account. Anything else (another user's copy, a file made
    world-writable, a FIFO, a directory, a symbolic link) is refused, naming its owner, its
    mode or its type (docs/format.md, "Trust model"). A SegmentCorruptError, so the C API's
    ``SHMTF_E_CORRUPT`` and Python agree, and a TransformException at lookup time.
    """


class SegmentAccessError(SegmentError, TransformException):
    """The segment exists but cannot be opened, sized or mapped here (the message says why).

    No permission to read it, no room left in /dev/shm for the writer to reserve it, or no
    address space to map it (``ulimit -v``): the message names the size needed. A
    TransformException too, since a lookup that re-attaches can meet it.
    """


class SegmentVersionError(SegmentCorruptError):
    """The segment was written in another format version than this reader reads."""


class SegmentContendedError(SegmentError, TransformException):
    """A frame stayed locked by the writer past the retry bound.

    The writer holds a frame locked only inside one insert; a lock that outlasts the bound means
    the writer died in the middle of a write.
    """


class SegmentSupersededError(SegmentError, TransformException):
    """The mapped segment was replaced by a newer writer incarnation; readers re-attach.

    A TransformException too, should re-attaching meet another replacement at once.
    """


class WriterRunningError(SegmentError):
    """Another writer owns the segment; there is one writer per segment."""


class MalformedMessageError(ValueError):
    """A serialized TFMessage could not be parsed; it was counted and dropped."""


class RosDependencyError(ImportError):
    """A ROS package the writer or the fallback listener needs (rclpy, tf2_msgs) does not import."""


class WriterConfigError(ValueError):
    """A writer parameter has a wrong type or an out-of-range value."""
