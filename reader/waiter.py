"""Futures that resolve when a transform becomes available (tf2_ros's ``*_async`` calls).

tf2_ros resolves them from its listener's callback (and from ``set_transform``), with the
transform looked up. A shmtf Buffer has no
callback to hook (the writer is another process), so one daemon thread per
Buffer polls the pending requests every millisecond while there are any, and
sleeps otherwise.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import Any

__all__ = ["TransformWaiter"]

_POLL_S = 0.001


#: A request's check: ``(True, result)`` once the transform is there, ``(False, None)`` before.
Check = Callable[[], tuple[bool, Any]]


class TransformWaiter:
    """Resolve futures with their check's result once the check says the lookup succeeds."""

    def __init__(self) -> None:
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

    def _run(self) -> None:
        while not self._closed:
            if not self.poll():
                self._wake.wait()
                self._wake.clear()
                continue
            time.sleep(_POLL_S)

    def poll(self) -> bool:
        """Check every pending request once, resolving those that are ready; whether any is left.

        The polling thread calls this; so does the Buffer right after ``set_transform``, so that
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
        """Stop polling; pending futures are cancelled."""
        self._closed = True
        self._wake.set()
        with self._lock:
            pending, self._pending = self._pending, []
        for future, *_ in pending:
            future.cancel()
