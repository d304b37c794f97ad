"""The errors of reading a recording (``shmtf.bag``).

A recording that cannot be read at all raises one of these, with a message that names the file
and the cause. What can be skipped (a message that does not parse, a topic of the wrong type, a
bag that ends early) is not raised: it is counted and logged, and listed in the load's report
(:class:`shmtf.bag.LoadReport`), and the rest of the recording still loads.
"""

from __future__ import annotations

__all__ = ["BagError", "BagFormatError", "BagNotFoundError", "NoTransformTopicsError"]


class BagError(Exception):
    """Base of the errors about a recording as a whole."""


class BagNotFoundError(BagError, FileNotFoundError):
    """The path names no file or directory."""


class BagFormatError(BagError):
    """The path is not a bag that rosbags can open (not a bag, or damaged where it starts)."""


class NoTransformTopicsError(BagError):
    """The bag has neither of the transform topics asked for (``/tf``, ``/tf_static``)."""
