"""Recordings as a transform source: a bag's ``/tf`` and ``/tf_static``, loaded whole.

>>> import shmtf
>>> buf = shmtf.Buffer.from_bag("run1")                  # doctest: +SKIP
>>> buf.lookup("map", "base_link", stamp_ns)             # doctest: +SKIP
>>> buf.report.summary()                                 # doctest: +SKIP

rosbag2 bags (sqlite3 and mcap storage) and ROS 1 bags are read through rosbags
(``pip install shmtf[bag]``); the serialized messages go to the writer's C parser, in one pass
that builds every frame's history with tf2's rules; the segment is then sized from it, so that
nothing is pruned or overwritten, and written at once (docs/bags.md).
"""

from __future__ import annotations

from shmtf.bag.buffer import BagBuffer, buffer_from_bag
from shmtf.bag.errors import BagError, BagFormatError, BagNotFoundError, NoTransformTopicsError
from shmtf.bag.load import DEFAULT_AUTHORITY, LoadedBag, LoadReport, load_bag
from shmtf.bag.source import DEFAULT_STATIC_TOPIC, DEFAULT_TF_TOPIC, BagSource, TfRecord

__all__ = [
    "DEFAULT_AUTHORITY",
    "DEFAULT_STATIC_TOPIC",
    "DEFAULT_TF_TOPIC",
    "BagBuffer",
    "BagError",
    "BagFormatError",
    "BagNotFoundError",
    "BagSource",
    "LoadReport",
    "LoadedBag",
    "NoTransformTopicsError",
    "TfRecord",
    "buffer_from_bag",
    "load_bag",
]
