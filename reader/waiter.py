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

tf2_ros resolves ``wait_for_transform_async`` futures from its listener's callback. A shmtf
Buffer has no callback to hook (the writer is another process), so one daemon thread per
Buffer checks the pending requests each time the word moves, while there are any, and sleeps
otherwise.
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


class TransformWaiter:
    """Resolve futures once ``ready(target, source, time_ns)`` says the lookup would succeed.

    Args:
        ready: whether the transform is there now.
        reader_of: the current segment reader (its notify word is what the thread sleeps on);
            None, or a reader_of that raises, makes the thread poll every millisecond instead.
    """

    def __init__(
        self,
        ready: Callable[[str, str, int], bool],
        reader_of: Callable[[], _core.Reader] | None = None,
    ) -> None:
        self._ready = ready
        self._reader_of = reader_of
        self._pending: list[tuple[Any, str, str, int]] = []
        self._lock = threading.Lock()
        self._wake = threading.Event()
        self._closed = False
        self._thread: threading.Thread | None = None

    def add(self, future: Any, target: str, source: str, time_ns: int) -> None:
        """Resolve ``future`` (an ``rclpy.task.Future``) with True when the transform is there."""
        with self._lock:
            self._pending.append((future, target, source, time_ns))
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
            with self._lock:
                pending = list(self._pending)
            if not pending:
                self._wake.wait()
                self._wake.clear()
                continue
            reader = self._reader()
            last = notify_word(reader)  # read before checking: a store after it wakes us
            done = []
            for item in pending:
                future, target, source, stamp = item
                if future.cancelled() or future.done():
                    done.append(item)
                    continue
                try:
                    ok = self._ready(target, source, stamp)
                except Exception as exc:  # the Buffer is gone or the segment is unusable
                    future.set_exception(exc)
                    done.append(item)
                    continue
                if ok:
                    future.set_result(True)
                    done.append(item)
            with self._lock:
                self._pending = [p for p in self._pending if p not in done]
                left = bool(self._pending)
            if left and not self._closed:
                wait_for_change(reader, last, MAX_WAIT_S)

    def close(self) -> None:
        """Stop waiting; pending futures are cancelled."""
        self._closed = True
        self._wake.set()
        with self._lock:
            pending, self._pending = self._pending, []
        for future, *_ in pending:
            future.cancel()
