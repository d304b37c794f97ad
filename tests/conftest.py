"""Shared fixtures: a real shared-memory store and a reader attached to it.

Every store gets a unique name (uuid) and is unlinked afterwards, whatever the test did.
A test that needs shmtf fails, rather than skips, when shmtf does not import: a broken build must
not pass as skips.
"""

from __future__ import annotations

import os
from collections.abc import Iterator

import pytest
from support.children import Children
from support.lifecycle import WriterProc
from support.store import open_store_and_buffer


@pytest.fixture
def shm() -> Iterator[tuple[object, object]]:
    """(store, buffer) on a fresh segment with the default parameters of these tests."""
    with open_store_and_buffer() as pair:
        yield pair


@pytest.fixture
def writers() -> Iterator[list[WriterProc]]:
    """Store writer processes a test starts (``writers.append(WriterProc(name))``).

    Each is closed cleanly afterwards if it still runs, and killed and reaped whatever happens.
    """
    started: list[WriterProc] = []
    try:
        yield started
    finally:
        for w in started:
            w.close()


@pytest.fixture
def children() -> Iterator[Children]:
    """Children a test starts (``children.start(cmd)``), all stopped and reaped afterwards."""
    started = Children()
    try:
        yield started
    finally:
        started.kill_all()


@pytest.fixture
def shmtf_api():
    """The shmtf package (its writer imported too, so that a broken build fails here)."""
    import shmtf.writer

    import shmtf

    return shmtf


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


@pytest.fixture(scope="session")
def clib_prefix(tmp_path_factory):
    """libshmtf built by CMakeLists.txt with the system compiler, installed in a scratch prefix."""
    from support.clib import build_library

    return build_library(tmp_path_factory.mktemp("clib"))


def pytest_sessionfinish(session: pytest.Session, exitstatus: int) -> None:
    """Leave nothing in /dev/shm: Fast DDS files of this run's (killed or ended) participants."""
    try:
        from shmtf.tools.shmclean import remove_unused
    except ImportError:
        return
    remove_unused(min_age_s=0.5)
