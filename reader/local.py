"""A Buffer's own transforms: what ``set_transform`` on a Buffer stores, as in tf2_ros.

tf2_ros's Buffer is a BufferCore: transforms set on it belong to it. A shmtf
Buffer keeps them in a private, in-process store, laid out exactly as the
shared segment and written by the same C insert code (so tf2's storage rules
hold for them too). Its reader is linked to the shared segment's reader
(``Reader.set_shared``), and lookups on it walk both segments in one chain:

* a frame name means the local frame while the local store holds data for it
  (a static sample, or dynamic samples), and the shared frame otherwise; so a
  chain may run from local frames into shared ones and back; a frame whose
  local history ``clear()`` emptied is tf2's empty cache (ExtrapolationException)
  unless the segment has a cache for that name;
* the shared segment is only read; other Buffers and processes never see
  these transforms;
* ``clear()`` drops the local dynamic history (tf2's ``BufferCore::clear``:
  static transforms stay) and never touches the shared segment;
* a writer restart changes the shared reader, not this store: the Buffer links
  the new reader and the local transforms stay;
* frames are listed (``all_frames_as_string``, ``all_frames_as_yaml``, ``frames``,
  tf2's loop message) in the order the Buffer learned of them, as tf2 numbers
  frames: a local frame comes after the shared frames there were when this store
  first named it (``Reader.note_frames``), local frames named before the current
  segment was linked come first.

Refused transforms are logged with tf2's lines (``shmtf/refusals.py``: the writer's text and
throttle too); ``set_transform`` returns None either way, as tf2_py's does.

Unlike tf2's list, a frame's history is a ring of ``LOCAL_RING_CAPACITY``
samples (1024: 10 s at 100 Hz, tf2's default cache time): at a higher rate the
oldest samples go first, counted as overwritten, as in the shared segment.
"""

from __future__ import annotations

import contextlib
import logging
import mmap
import os
import threading
import time
from typing import Any

from shmtf import _core
from shmtf.refusals import REASONS, RefusalReporter
from shmtf.stamps import stamp_to_ns

__all__ = ["LocalStore", "empty_reader"]

log = logging.getLogger("shmtf.buffer")

#: Capacities of a Buffer's local store: frames, samples per dynamic frame, name bytes.
#: The mapping is anonymous and only pages that are written cost memory.
LOCAL_MAX_FRAMES = 1024
LOCAL_RING_CAPACITY = 1024
LOCAL_NAME_CAPACITY = 256
_STORED, _DUPLICATE = 0, REASONS.index("TF_DUPLICATE")


class LocalStore:
    """A private segment holding one Buffer's ``set_transform`` data, and its reader."""

    def __init__(
        self,
        cache_time_ns: int,
        *,
        max_frames: int = LOCAL_MAX_FRAMES,
        ring_capacity: int = LOCAL_RING_CAPACITY,
        name_capacity: int = LOCAL_NAME_CAPACITY,
    ) -> None:
        size = int(_core.segment_size(max_frames, name_capacity, ring_capacity))
        self._map = mmap.mmap(-1, size)
        _core.format(
            self._map,
            max_frames=max_frames,
            ring_capacity=ring_capacity,
            name_capacity=name_capacity,
            cache_time_ns=int(cache_time_ns),
            incarnation=1,
            pid=os.getpid(),
            created_ns=time.time_ns(),
        )
        self._writer = _core.Writer(self._map)
        self.reader = _core.Reader(self._map)
        self._lock = threading.Lock()
        self._live: set[str] = set()  # child frames known to hold data (no rebuild needed)
        self._static: set[str] = set()
        self._refusals = RefusalReporter(log)

    # ------------------------------------------------------------------ writing

    def store(self, transform: Any, authority: str, static: bool) -> bool:
        """tf2 ``BufferCore::setTransform`` of a ``TransformStamped``; whether it was stored."""
        header = transform.header
        stamp = stamp_to_ns(header.stamp, "transform.header.stamp")
        parent, child = str(header.frame_id), str(transform.child_frame_id)
        tr, rot = transform.transform.translation, transform.transform.rotation
        tx, ty, tz = float(tr.x), float(tr.y), float(tr.z)
        qx, qy, qz, qw = float(rot.x), float(rot.y), float(rot.z), float(rot.w)
        with self._lock:
            reason, every = self._writer.set_transform(
                parent, child, stamp, tx, ty, tz, qx, qy, qz, qw, bool(static), str(authority)
            )
            self.reader.note_frames()  # new frames take their place in the Buffer's frame order
            stripped = child[1:] if child.startswith("/") else child
            if reason == _STORED and stripped not in self._live:
                self._live.add(stripped)
                self.reader.touch()  # a name may now mean the local frame
            if reason == _STORED and static:
                self._static.add(stripped)
            elif reason == _STORED:
                self._static.discard(stripped)
        if reason in (_STORED, _DUPLICATE):
            return True
        self._refusals.refused(
            int(reason),
            int(every),
            parent=parent,
            child=child,
            authority=str(authority),
            stamp_ns=stamp,
            translation=(tx, ty, tz),
            rotation=(qx, qy, qz, qw),
        )
        return False

    def clear(self) -> None:
        """Drop the dynamic history (statics stay), as tf2's ``BufferCore::clear``."""
        with self._lock:
            self._writer.clear()
            self._live = set(self._static)
            self.reader.touch()

    def link(self, shared: _core.Reader | None) -> None:
        """Answer lookups on :attr:`reader` together with ``shared`` (None: alone)."""
        if self.reader.shared is not shared:
            self.reader.set_shared(shared)

    # ------------------------------------------------------------------ reading

    def frames(self) -> list[dict[str, Any]]:
        """The local frames' bookkeeping (as ``Reader.frames``)."""
        return list(self.reader.frames())

    def live_frames(self) -> set[str]:
        """Names the local store holds data for (they shadow shared frames of the same name)."""
        return {f["name"] for f in self.frames() if f["kind"] != "none" and f["count"] > 0}

    def close(self) -> None:
        """Unlink from the shared reader and drop the mapping."""
        self.reader.set_shared(None)
        self.reader.release()
        self._writer.release()
        with contextlib.suppress(BufferError):  # still viewed: the GC frees it later
            self._map.close()


_empty: list[LocalStore] = []
_empty_lock = threading.Lock()


def empty_reader() -> _core.Reader:
    """A reader of a store that holds nothing: what a Buffer with no segment and no local
    transforms answers from, so that its errors are tf2's (one per process, never written)."""
    with _empty_lock:
        if not _empty:
            _empty.append(LocalStore(1, max_frames=1, ring_capacity=2, name_capacity=8))
        return _empty[0].reader
