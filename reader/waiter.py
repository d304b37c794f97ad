"""Waiting for new data: the segment's notify word, and futures for tf2_ros's ``*_async`` calls.

The writer bumps a word in the segment header (``H_NOTIFY``) after every store call that
changed the segment, and on clears and state changes, then wakes every process sleeping on
it (``FUTEX_WAKE``, non-private). A reader that waits for a transform sleeps on that word with
``FUTEX_WAIT`` (:meth:`shmtf._core.Reader.wait_notify`, the GIL released) instead of polling:
it wakes within microseconds of a store and uses no CPU while nothing arrives. The wait works
through the reader's ``PROT_READ`` mapping: the kernel only reads the word (Linux keys a shared
futex by the page's inode and offset, so every process's mapping of the segment shares it).

Every wait is capped at :data:`MAX_WAIT_S`, after which the caller checks again: a deadline on
the writer's sim clock, a writer replaced (its new segment has a word of its own), local
transforms of the Buffer itself and a writer that does not bump the word are all noticed
within that time.

tf2_ros resolves its ``*_async`` futures from its listener's callback (and from
``set_transform``), with the transform looked up. A shmtf Buffer has no callback to hook (the
writer is another process), so one daemon thread per Buffer checks the pending requests each
time the word moves, while there are any, and sleeps otherwise; the Buffer's own
``set_transform`` checks them at once (:meth:`TransformWaiter.poll`).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from shmtf import _core

__all__ = ["MAX_WAIT_S", "TransformWaiter", "notify_word", "wait_for_change"]

#: The longest a reader sleeps on the notify word before it checks again anyway.
MAX_WAIT_S = 0.05
_POLL_S = 0.001  # without a reader to wait on (no segment yet): poll


def notify_word(reader: _core.Reader | None) -> int:
    """The reader's segment's notify word now (0 without a reader)."""
    if reader is None:
        return 0
    try:
        return int(reader.notify_word())
    except ValueError:  # released (the Buffer was closed or re-attached meanwhile)
        return 0


def wait_for_change(reader: _core.Reader | None, last: int, seconds: float) -> int:
    """Sleep until the notify word differs from ``last`` or ``seconds`` (capped) have passed.

    Returns the word after the wait. Without a reader, sleeps a millisecond.
    """
    seconds = min(max(seconds, 0.0), MAX_WAIT_S)
    if reader is None:
        time.sleep(min(seconds, _POLL_S))
        return last
    try:
        return int(reader.wait_notify(last & 0xFFFFFFFF, int(seconds * 1e9)))
    except ValueError:  # released meanwhile: the caller re-attaches and looks again
        return last


#: A request's check: ``(True, result)`` once the transform is there, ``(False, None)`` before.
Check = Callable[[], tuple[bool, Any]]


class TransformWaiter:
    """Resolve futures with their check's result once the check says the lookup succeeds.

    Args:
        reader_of: the current segment reader (its notify word is what the thread sleeps on);
            None, or a reader_of that raises or returns None, makes the thread poll every
            millisecond instead.
    """

    def __init__(self, reader_of: Callable[[], _core.Reader | None] | None = None) -> None:
        self._reader_of = reader_of
        self._pending: list[tuple[Any, Check]] = []
        self._lock = threading.Lock()
        self._round = threading.Lock()  # one checking round at a time: a future resolves once
        self._wake = threading.Event()
        self._closed = False
        self._thread: threading.Thread | None = None

    def add(self, future: Any, check: Check) -> None:
        """Resolve ``future`` (an ``rclpy.task.Future``) with ``check``'s result once it is ready.

        An exception from ``check`` (the transform is there but the lookup fails, the Buffer
        is closed) is set on the future, as tf2_ros's new-data callback does.
        """
        with self._lock:
            self._pending.append((future, check))
            if self._thread is None:
                self._thread = threading.Thread(target=self._run, name="shmtf-waiter", daemon=True)
                self._thread.start()
        self._wake.set()

    def _reader(self) -> _core.Reader | None:
        if self._reader_of is None:
            return None
        try:
            return self._reader_of()
        except Exception:  # closed, or no segment: poll
            return None

    def _run(self) -> None:
        while not self._closed:
            reader = self._reader()
            last = notify_word(reader)  # read before checking: a store after it wakes us
            if not self.poll():
                self._wake.wait()
                self._wake.clear()
                continue
            if not self._closed:
                wait_for_change(reader, last, MAX_WAIT_S)

    def poll(self) -> bool:
        """Check every pending request once, resolving those that are ready; whether any is left.

        The waiting thread calls this; so does the Buffer right after ``set_transform``, so that
        a future waiting for a transform set on the Buffer resolves before that call returns,
        as tf2_ros's new-data callbacks do.
        """
        with self._round:
            with self._lock:
                pending = list(self._pending)
            done = []
            for item in pending:
                future, check = item
                if future.cancelled() or future.done():
                    done.append(item)
                    continue
                try:
                    ok, result = check()
                except Exception as exc:  # the Buffer is gone or the segment is unusable
                    future.set_exception(exc)
                    done.append(item)
                    continue
                if ok:
                    future.set_result(result)
                    done.append(item)
            with self._lock:
                self._pending = [p for p in self._pending if p not in done]
                return bool(self._pending)

    def close(self) -> None:
        """Stop waiting; pending futures are cancelled."""
        self._closed = True
        self._wake.set()
        with self._lock:
            pending, self._pending = self._pending, []
        for future, *_ in pending:
            future.cancel()
