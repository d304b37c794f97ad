"""Shared fixtures: a real shared-memory store and a reader attached to it.

Every store gets a unique name (uuid) and is unlinked afterwards, whatever the test did.
Tests that need shmtf skip while ``shmtf.writer`` cannot be imported, so the reference model's own
tests run on their own.
"""

from __future__ import annotations

import contextlib
import os
import sys
import uuid
from collections.abc import Iterator

import pytest

sys.path.insert(0, os.path.dirname(__file__))  # so that tests can `import reference_tf2`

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
    writer = pytest.importorskip("shmtf.writer")
    shmtf = pytest.importorskip("shmtf")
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


@pytest.fixture
def shm() -> Iterator[tuple[object, object]]:
    """(store, buffer) on a fresh segment with the default parameters of these tests."""
    with open_store_and_buffer() as pair:
        yield pair


@pytest.fixture
def shmtf_api():
    """The shmtf package, skipping the test when it cannot be imported yet."""
    pytest.importorskip("shmtf.writer")
    return pytest.importorskip("shmtf")


# Hypothesis profiles: the default keeps the suite quick; SHMTF_HYPOTHESIS_PROFILE=long digs deeper.
from hypothesis import HealthCheck, settings  # noqa: E402

settings.register_profile(
    "shmtf_default",
    max_examples=150,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
settings.register_profile(
    "long",
    max_examples=5000,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
settings.load_profile(os.environ.get("SHMTF_HYPOTHESIS_PROFILE", "shmtf_default"))
