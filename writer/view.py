"""SegmentView: the writer reading its own segment as a reader does, without the store's lock.

The health reports (``/diagnostics``, systemd's ``STATUS=``) read the header and the frames
with the core's seqlocked reader over the store's own mapping: no second descriptor (closing
one would drop the process's record locks on the segment), and no store lock, so a store stuck
under its lock leaves the reports running, and saying so.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from shmtf.writer.statuses import rejected_total

from shmtf import _core
from shmtf.ingest.store import TransformStore
from shmtf.segment import Capacities

__all__ = ["SegmentView"]


class SegmentView:
    """Lock-free reads of a store's segment. Call :meth:`close` before the store closes."""

    def __init__(self, store: TransformStore) -> None:
        self.name = store.name
        self.capacities: Capacities = store.capacities
        # The store's own mapping (a private attribute of its class, read-only use).
        self._reader: Any = _core.Reader(store._mapping.map)

    def header(self) -> Mapping[str, Any]:
        """The segment header (docs/format.md)."""
        return dict(self._reader.header())

    def read(self) -> tuple[Mapping[str, Any], Sequence[Mapping[str, Any]]]:
        """The header and every frame's bookkeeping (reader/health.py's ``FrameInfo`` fields)."""
        frames = list(self._reader.frames())
        return dict(self._reader.header()), frames

    def status_line(self) -> str:
        """One line for ``systemctl status``: frames, transforms stored, refused."""
        head = self.header()
        return (
            f"frames {int(head['frame_count'])}, stored {int(head['stored'])}, "
            f"rejected {rejected_total(head['rejected'])}"
        )

    def close(self) -> None:
        """Release the reader (the store's mapping can then be closed)."""
        if self._reader is not None:
            self._reader.release()
            self._reader = None
