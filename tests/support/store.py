"""Helpers shared by the test modules: unique segment names and a store with a Buffer on it.

Test modules import these from here, not from conftest: with several conftest.py files in the
tree, ``import conftest`` would name whichever pytest loaded first.
"""

from __future__ import annotations

import contextlib
import uuid
from collections.abc import Iterator

S = 1_000_000_000
DEFAULT_STORE = {
    "max_frames": 64,
    "ring_capacity": 1024,
    "name_capacity": 128,
    "cache_time_ns": 10 * S,
}


def unique_name() -> str:
    return f"shmtf_test_{uuid.uuid4().hex[:16]}"


@contextlib.contextmanager
def open_store_and_buffer(**overrides: int) -> Iterator[tuple[object, object]]:
    """Create a store with a unique name, attach a Buffer to it, and clean both up."""
    import shmtf
    from shmtf import writer

    params = {**DEFAULT_STORE, **overrides}
    name = unique_name()
    store = writer.TransformStore.create(name=name, **params)
    buf = None
    try:
        buf = shmtf.Buffer(name=name, timeout=1.0)
        yield store, buf
    finally:
        if buf is not None and hasattr(buf, "close"):
            buf.close()
        store.close()
        store.unlink()
