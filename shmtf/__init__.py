"""shmtf: a shared-memory transform cache for ROS 2.

One writer per host subscribes to ``/tf`` and ``/tf_static`` and writes every
transform into a POSIX shared-memory segment; every process answers its own
lookups from that segment with tf2's semantics, without a TransformListener.

>>> from shmtf import Buffer
>>> buf = Buffer()                                   # doctest: +SKIP
>>> t = buf.lookup("map", "base_link")               # doctest: +SKIP
>>> t.translation, t.rotation                        # doctest: +SKIP
"""

from __future__ import annotations

from shmtf import _core
from shmtf._core import Transform
from shmtf.errors import (
    ConnectivityException,
    ExtrapolationException,
    InvalidArgumentException,
    LookupException,
    SegmentAccessError,
    SegmentContendedError,
    SegmentCorruptError,
    SegmentError,
    SegmentNotFoundError,
    SegmentUntrustedError,
    SegmentVersionError,
    TimeoutException,
    TransformException,
    TypeException,
    WriterRunningError,
)
from shmtf.reader.buffer import Buffer
from shmtf.registration import ConvertRegistration, TransformRegistration, convert

__version__: str = _core.VERSION  # the VERSION file's, compiled into the core

__all__ = [
    "Buffer",
    "ConnectivityException",
    "ConvertRegistration",
    "ExtrapolationException",
    "InvalidArgumentException",
    "LookupException",
    "SegmentAccessError",
    "SegmentContendedError",
    "SegmentCorruptError",
    "SegmentError",
    "SegmentNotFoundError",
    "SegmentUntrustedError",
    "SegmentVersionError",
    "TimeoutException",
    "Transform",
    "TransformException",
    "TransformRegistration",
    "TypeException",
    "WriterRunningError",
    "__version__",
    "convert",
]
