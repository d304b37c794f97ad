"""Helpers shared by the test modules: unique segment names, a store with a Buffer on it, and a
frame held mid-write.

Test modules import these from here, not from conftest: with several conftest.py files in the
tree, ``import conftest`` would name whichever pytest loaded first.
"""

from __future__ import annotations

import contextlib
import mmap
import os
import struct
import uuid
from collections.abc import Iterator

from shmtf import _core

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


@contextlib.contextmanager
def odd_frame(name: str, frame: str) -> Iterator[None]:
    """Hold `frame`'s seqlock odd (a write begun, never ended) while inside."""
    fd = os.open(f"/dev/shm/{name}", os.O_RDWR)
    try:
        mem = mmap.mmap(fd, 0)
    finally:
        os.close(fd)
    try:
        reader = _core.Reader(mem)
        head = reader.header()
        frame_id = reader.frame_names().index(frame) + 1
        reader.release()
        (frames_at,) = struct.unpack_from("<Q", mem, _core.HEADER_OFFSETS["frames_offset"])
        at = frames_at + (frame_id - 1) * head["frame_stride"]  # the frame's seq is its first word
        (seq,) = struct.unpack_from("<Q", mem, at)
        struct.pack_into("<Q", mem, at, seq + 1)
        try:
            yield
        finally:
            struct.pack_into("<Q", mem, at, seq + 2)  # the write "ends"
    finally:
        mem.close()
