"""One read-only mapping per segment per process, shared by every Buffer.

An ``Attachment`` is what Buffers hold. When the writer restarts it creates a
new incarnation of the segment and marks the old one superseded; the next
lookup that notices swaps the attachment's reader for one on the new segment,
for every Buffer at once. A name removed and created again by a new writer
leaves the old file unmarked: :meth:`Attachment.follow_name` compares files.
"""

from __future__ import annotations

import os
import threading
import time

from shmtf import _core
from shmtf.errors import SegmentError, SegmentNotFoundError, SegmentStartingError
from shmtf.naming import normalize_segment_name
from shmtf.segment import Mapping, open_segment

__all__ = ["Attachment", "attach"]

_POLL_S = 0.005


class Attachment:
    """A segment name and the reader currently mapped for it."""

    def __init__(self, name: str) -> None:
        self.name = name
        self.reader: _core.Reader | None = None
        self._mapping: Mapping | None = None
        self._lock = threading.Lock()
        self.users = 0

    def connect(self, timeout: float) -> _core.Reader:
        """Map the segment, waiting up to ``timeout`` seconds for a writer to create it."""
        deadline = time.monotonic() + timeout
        while True:
            try:
                return self._try_connect()
            except SegmentNotFoundError as exc:  # absent, or still being created
                if time.monotonic() >= deadline:
                    waited = f"{exc} (waited {timeout:g} s)" if timeout else str(exc)
                    raise type(exc)(waited) from None
                time.sleep(_POLL_S)

    def _try_connect(self) -> _core.Reader:
        with self._lock:
            if self.reader is not None and self.reader.state() != _core.STATE_SUPERSEDED:
                return self.reader
            mapping = open_segment(self.name)
            try:
                reader = _core.Reader(mapping.map)
            except BaseException:
                mapping.close()
                raise
            if reader.state() == _core.STATE_SUPERSEDED:
                reader.release()
                mapping.close()
                raise SegmentStartingError(f"segment {self.name!r} is being replaced by its writer")
            old, old_mapping = self.reader, self._mapping
            self.reader, self._mapping = reader, mapping
        if old is not None:
            old.release()
        if old_mapping is not None:
            old_mapping.close()
        return reader

    def reconnect(self, timeout: float = 2.0) -> _core.Reader:
        """Re-attach after the writer restarted (the current segment is superseded)."""
        return self.connect(timeout)

    def follow_name(self) -> _core.Reader:
        """Re-attach if the name now points at another segment than the one mapped.

        A writer's restart marks its old segment superseded, which readers notice; but when
        the name was removed (``rm``) and a new writer then created it again, the old file is
        never marked: only its inode differs from the name's. The caller asks this once it
        finds its writer not alive. Returns the reader to use (the current one when the name
        is gone, is being created, or still names the mapped file).
        """
        with self._lock:
            current, mapping = self.reader, self._mapping
            if current is None or mapping is None:
                raise ValueError("Buffer is closed")
            try:
                fresh = open_segment(self.name)
            except SegmentError:  # gone, or not ready: keep reading the last data
                return current
            if _same_file(fresh.fd, mapping.fd):
                fresh.close()
                return current
            try:
                reader = _core.Reader(fresh.map)
            except BaseException:
                fresh.close()
                raise
            if reader.state() == _core.STATE_SUPERSEDED:  # replaced again already: later
                reader.release()
                fresh.close()
                return current
            self.reader, self._mapping = reader, fresh
        current.release()
        mapping.close()
        return reader

    def close(self) -> None:
        """Unmap (once the last Buffer using it is closed)."""
        with self._lock:
            if self.reader is not None:
                self.reader.release()
            if self._mapping is not None:
                self._mapping.close()
            self.reader, self._mapping = None, None


def _same_file(fd_a: int, fd_b: int) -> bool:
    a, b = os.fstat(fd_a), os.fstat(fd_b)
    return (a.st_dev, a.st_ino) == (b.st_dev, b.st_ino)


_registry: dict[str, Attachment] = {}
_registry_lock = threading.Lock()


def attach(name: str | None, timeout: float) -> Attachment:
    """Return this process's attachment for segment ``name``, mapping it if needed."""
    full = normalize_segment_name(name)
    with _registry_lock:
        att = _registry.get(full)
        if att is None:
            att = _registry[full] = Attachment(full)
    att.connect(timeout)
    with _registry_lock:
        att.users += 1
    return att


def detach(att: Attachment) -> None:
    """Release one user of an attachment; unmap when none is left."""
    with _registry_lock:
        att.users -= 1
        if att.users > 0:
            return
        _registry.pop(att.name, None)
    att.close()
