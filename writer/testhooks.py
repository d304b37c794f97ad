"""Test hooks of the writer program: switched on only by an environment variable.

``SHMTF_TEST_HANG_STORE_S=<seconds>``: SIGUSR2 makes the writer hold its store's lock (the C
writer's mutex, which every store call and the C loop's heartbeat take) for that long, from a
thread of its own, exactly as a store that does not return would. The tests use it to check that
a stuck store stops the heartbeat and systemd's ``WATCHDOG=1``. Without the variable SIGUSR2
keeps its default action; nothing here runs.
"""

from __future__ import annotations

import os
import signal
import threading
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from shmtf.ingest.store import TransformStore

__all__ = ["HANG_STORE_ENV", "HANG_STORE_SIGNAL", "hang_store", "hang_store_seconds"]

HANG_STORE_ENV = "SHMTF_TEST_HANG_STORE_S"
HANG_STORE_SIGNAL = signal.SIGUSR2


def hang_store_seconds() -> float | None:
    """How long SIGUSR2 holds the store's lock, or None when the hook is off."""
    text = os.environ.get(HANG_STORE_ENV, "").strip()
    if not text:
        return None
    seconds = float(text)
    return seconds if seconds > 0 else None


def hang_store(store: TransformStore | None, seconds: float) -> None:
    """Hold ``store``'s lock for ``seconds`` from a new thread (returns at once)."""
    if store is None:
        return
    writer = store.core_writer
    threading.Thread(
        target=writer._hold, args=(seconds,), name="shmtf-test-hang-store", daemon=True
    ).start()
