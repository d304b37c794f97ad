"""The writing side of shmtf: the one process per host that owns the segment.

``TransformStore`` is the segment with tf2's insert rules; ``shmtf.writer.main``
(``shmtf-writer``) feeds it from ``/tf`` and ``/tf_static``.
"""

from __future__ import annotations

from shmtf.ingest.store import REJECTION_REASONS, TransformStore

__all__ = ["REJECTION_REASONS", "TransformStore"]
