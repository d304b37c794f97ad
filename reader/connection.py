"""Where a Buffer's lookups are answered from: attaching, re-attaching, the fallback, local data.

A :class:`Connection` owns everything a Buffer reads: the shared segment's attachment (or the
fallback's private one), the Buffer's own transforms (``reader/local.py``) and the reader that
answers lookups, which it publishes to the C fast path (``BufferBase._reader``). Its states:

=============  ==========================================  ====================================
state          lookups are answered from                   what moves it on
=============  ==========================================  ====================================
``waiting``    the local store, or an empty reader (tf2's  the writer creates the segment: the
(no segment)   errors, with a note that the writer is not  next call attaches (``attached``);
               running)                                    ``close()`` (``closed``)
``fallback``   a private segment fed by an in-process      the probe finds a live writer that
               /tf listener on the node (with the local    knows the fallback's frames or has
               store linked over it)                       settled: ``attached``; ``close()``
``attached``   the writer's segment (with the local store  the segment is superseded (a writer
               linked over it)                             restarted): re-attach, still
                                                           ``attached``; the writer is not
                                                           alive and the name now points at
                                                           another file (removed, and a new
                                                           writer started): re-attach, the same;
                                                           ``close()``
``closed``     nothing: every call raises ValueError       (final)
=============  ==========================================  ====================================

The writer-not-alive check runs on calls that go through Python (``writer_status()``, a
lookup or ``can_transform`` with a timeout, the frame listings, ...), at most once a second.
BufferBase's C fast path (a lookup with no timeout) hands a call over to Python only when the
segment is superseded, so a Buffer that makes nothing but such calls keeps reading the old file
until it makes another.

``Buffer(fallback=False)`` starts ``waiting`` or ``attached``; ``Buffer(fallback=True)`` starts
``attached`` (a live writer was found within the timeout) or ``fallback``. The local store is
not a state: it is created on the first ``set_transform`` in any state and is linked to
whatever segment is read at the time.
"""

from __future__ import annotations

import threading
import time
import weakref
from collections.abc import Callable
from typing import Any

from shmtf.reader.attach import Attachment, attach, detach
from shmtf.reader.deadline import WriterClock
from shmtf.reader.fallback import Fallback, WriterProbe, probe_writer
from shmtf.reader.health import STALE_AFTER_S, WriterStatus, writer_status
from shmtf.reader.local import LocalStore, empty_reader

from shmtf import _core
from shmtf.errors import SegmentError, SegmentNotFoundError
from shmtf.visibility import not_running_note

__all__ = ["Connection", "attach_alive"]

#: How often a Buffer whose writer is not alive looks whether the name points at a new segment.
NAME_CHECK_PERIOD_NS = int(STALE_AFTER_S * 1e9)


class Connection:
    """The attach / re-attach / fallback / local-store state machine of one Buffer.

    Args:
        name: the shared segment's full name.
        cache_ns: history kept for local transforms (and the fallback's store).
        publish: called with the reader lookups go to (None: let the next call decide), for
            the C fast path; held weakly through its owner when it is a bound method.
    """

    def __init__(self, name: str, cache_ns: int, publish: Callable[[Any], None]) -> None:
        self.name = name
        self.cache_ns = cache_ns
        self._publish_to = _weak(publish)
        self._published: _core.Reader | None = None  # what the fast path has now
        self.closed = False
        self.att: Attachment | None = None
        self.fallback: Fallback | None = None
        self.fallback_mode = False
        self.local: LocalStore | None = None
        self._retired: Attachment | None = None  # the fallback's mapping, kept until close()
        self._swap = threading.Lock()
        self._next_name_check = 0

    # ------------------------------------------------------------------ starting

    def start(self, timeout_s: float, *, require_writer: bool) -> None:
        """``waiting`` or ``attached``: map the segment if it exists within ``timeout_s``."""
        try:
            self.att = attach(self.name, timeout_s)
        except SegmentNotFoundError:  # absent, or still being created
            if require_writer:
                raise
        if self.att is not None:
            self.current()

    def start_with_fallback(self, node: Any, timeout_s: float) -> None:
        """``attached`` if a live writer turns up within ``timeout_s``, else ``fallback``."""
        self.fallback_mode = True
        self.att = attach_alive(self.name, timeout_s)
        if self.att is None:
            self._start_fallback(node, timeout_s)
        self.current()

    def _start_fallback(self, node: Any, waited_s: float) -> None:
        fb = Fallback(
            node,
            self.name,
            self._leave_fallback,
            self._fallback_frames,
            cache_time_ns=self.cache_ns,
        )
        try:
            self.att = attach(fb.private_name, 1.0)
        except BaseException:
            fb.close()
            raise
        fb.forget_name()
        self.fallback = fb
        node.get_logger().warning(
            f"no live shmtf writer on {self.name} after {waited_s:g} s: answering lookups from an "
            "in-process /tf listener on this node until one starts (`shmtf-writer`, or "
            "`systemctl start shmtf-writer`)"
        )

    def _fallback_frames(self) -> list[str]:
        att = self.att
        reader = att.reader if att is not None else None
        return list(reader.frame_names()) if reader is not None else []

    def _leave_fallback(self, probe: WriterProbe) -> bool:
        """``fallback`` -> ``attached`` (the fallback's timer callback); whether it happened."""
        try:
            att = attach(self.name, 0.0)
        except SegmentError:
            return False  # gone again, or still being created: the next probe tries again
        with self._swap:
            fb = self.fallback
            if fb is None:  # closed meanwhile
                detach(att)
                return False
            self._retired, self.att = self.att, att
            self._publish(None)  # the next call links the new reader (and the local store)
            self.fallback = None
        fb.node.get_logger().info(
            f"shmtf writer (pid {probe.pid}) is up on {self.name}: lookups read the shared "
            "segment again; the in-process listener is gone"
        )
        return True

    def _publish(self, reader: _core.Reader | None) -> None:
        """Hand ``reader`` to the C fast path (None: the next call goes through Python)."""
        self._published = reader
        self._publish_to(reader)

    # ------------------------------------------------------------------ the reader to ask

    def current(self) -> _core.Reader:
        """The reader lookups go to, attaching or re-attaching first as needed.

        That is the segment's reader, or, once transforms were set on the Buffer, the local
        store's reader linked to it; with no segment yet, the local one alone.
        """
        if self.closed:
            raise ValueError("Buffer is closed")
        att = self.att
        if att is None and not self.fallback_mode:
            att = self._try_attach()
        base: _core.Reader | None = None
        if att is not None:
            base = att.reader
            if base is None:
                raise ValueError("Buffer is closed")
            if base.state() == _core.STATE_SUPERSEDED:
                base = att.reconnect()
            elif self.fallback is None:
                base = self._follow_name(att, base)
        local = self.local
        if local is not None:
            local.link(base)
            reader = local.reader
        elif base is not None:
            reader = base
        else:
            reader = empty_reader()  # nothing shared, nothing set: tf2's errors
        published = reader if base is not None else None
        if published is not self._published:
            with self._swap:
                if att is self.att:  # not switched to or from the fallback meanwhile
                    self._publish(published)
        return reader

    def _follow_name(self, att: Attachment, base: _core.Reader) -> _core.Reader:
        """The writer's reader, re-attached if its writer is not alive and the segment's name
        now points at another file (the name was removed and a new writer created it again:
        nothing marks the old file superseded then). Looked at once per
        :data:`NAME_CHECK_PERIOD_NS` at most; a live writer costs one clock read."""
        now = time.monotonic_ns()
        if now < self._next_name_check:
            return base
        self._next_name_check = now + NAME_CHECK_PERIOD_NS
        if _status(base) is WriterStatus.ALIVE:
            return base
        return att.follow_name()

    def _try_attach(self) -> Attachment | None:
        """``waiting`` -> ``attached`` if the writer has created the segment by now."""
        try:
            att = attach(self.name, 0.0)
        except SegmentNotFoundError:
            return None
        with self._swap:
            if self.closed or self.att is not None:
                detach(att)
                return self.att
            self.att = att
        return att

    def notify_reader(self) -> _core.Reader | None:
        """The reader whose notify word moves on new data: the attached segment's (the
        writer's, or the fallback's private one); None before any (waits then poll)."""
        att = self.att
        return att.reader if att is not None else None

    def local_store(self) -> LocalStore:
        """The Buffer's own transforms (created on first use: until then lookups stay as fast).

        A new store is linked to the segment at once (when one is attached), so that the
        frames it names from the start take their place after the segment's in frame order.
        """
        with self._swap:
            local = self.local
            if local is None:
                local = self.local = LocalStore(self.cache_ns)
                self._publish(None)  # the next call links it
        if local.reader.shared is None and self.att is not None:
            self.current()
        return local

    # ------------------------------------------------------------------ the writer

    def writer_clock(self) -> WriterClock | None:
        """The header's clock and state of the segment read (None with no segment)."""
        reader = self.current()
        base = reader.shared or reader  # the segment's reader, not the local store's
        if self.att is None:
            return None
        hb, wt, kind = base.clock()
        return WriterClock(int(hb), int(wt), int(kind), int(base.state() or 0))

    def writer_status(self) -> WriterStatus:
        """The health of the writer of the segment read; ``NO_SEGMENT`` before there is one."""
        clock = self.writer_clock()
        if clock is None:
            return WriterStatus.NO_SEGMENT
        age_s = (time.monotonic_ns() - clock.heartbeat_mono_ns) / 1e9
        return writer_status(clock.state, age_s)

    def not_running_note(self) -> str:
        """Added to tf2's message about an unknown frame while no segment is attached."""
        return not_running_note(self.name)

    def waiting_for_writer(self) -> bool:
        """Whether the Buffer is ``waiting``: no segment attached, none expected from a fallback."""
        return self.att is None and not self.fallback_mode

    # ------------------------------------------------------------------ closing

    def close(self) -> None:
        """``closed``: stop the fallback, drop the local store, let go of the mappings."""
        with self._swap:
            self.closed = True
            fb, self.fallback = self.fallback, None
            att, self.att = self.att, None
            retired, self._retired = self._retired, None
            local, self.local = self.local, None
            self._publish(None)
        if fb is not None:
            fb.close()
        if local is not None:
            local.close()
        for a in (att, retired):
            if a is not None:
                detach(a)


def _status(reader: _core.Reader) -> WriterStatus:
    hb, _wt, _kind = reader.clock()
    return writer_status(int(reader.state() or 0), (time.monotonic_ns() - int(hb)) / 1e9)


def _weak(fn: Callable[[Any], None]) -> Callable[[Any], None]:
    """``fn``, holding a bound method's owner weakly (a Buffer is not kept alive by its own
    connection, so that dropping it closes it)."""
    owner = getattr(fn, "__self__", None)
    if owner is None:
        return fn
    ref = weakref.WeakMethod(fn)

    def call(value: Any) -> None:
        method = ref()
        if method is not None:
            method(value)

    return call


def attach_alive(name: str, timeout_s: float) -> Attachment | None:
    """Attach to ``name`` once its writer is alive, waiting ``timeout_s``; None if never."""
    deadline = time.monotonic() + timeout_s
    while True:
        if probe_writer(name).alive:
            try:
                return attach(name, 0.0)
            except SegmentNotFoundError:
                pass  # replaced between the probe and the attach: look again
        if time.monotonic() >= deadline:
            return None
        time.sleep(0.05)
