"""Shared fixtures of every room: a real shared-memory store and a reader attached to it, ROS
processes on a domain of the module's own.

Every store gets a unique name (uuid) and is unlinked afterwards, whatever the test did.
A test that needs shmtf fails, rather than skips, when shmtf does not import: a broken build must
not pass as skips.
"""

from __future__ import annotations

import os
import uuid
from collections.abc import Iterator

import pytest
from shmtf.tools.procs import ros_env as ros_env_for
from support.children import Children
from support.lifecycle import WriterProc
from support.store import open_store_and_buffer
from support.writer import Procs, module_domain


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
    """Leave nothing in /dev/shm: Fast DDS files of this run's (killed or ended) participants,
    and the lock files of writers killed after their segment was removed."""
    try:
        from shmtf.tools.shmclean import remove_unused

        from shmtf.segment import remove_orphaned_locks
    except ImportError:
        return
    remove_unused(min_age_s=0.5)
    remove_orphaned_locks()


# ---------------------------------------------------------------- ROS processes (every room)
# A ROS domain per test module; every process a test starts goes through ``procs``
# (support.writer.Procs, made of support.children), which stops what is still running
# (politely, then SIGKILL to its process group) and reaps it, whatever the test did. Tests that
# start ROS processes are marked ``slow`` and ``ros``; ``-m "not slow"`` leaves the others.


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line("markers", "slow: starts ROS processes (seconds each)")
    config.addinivalue_line("markers", "ros: needs rclpy and tf2_msgs")


@pytest.fixture(scope="module")
def ros_env(request: pytest.FixtureRequest) -> dict[str, str]:
    """This environment on the module's ROS domain (``shmtf.tools.procs.ros_env``), as a shell's."""
    env = ros_env_for(module_domain(request.module.__name__))
    env.pop("_ROS_WHEELS_BOOTSTRAP_COMPLETE", None)  # children start as from a shell
    env.pop("SHMTF_SEGMENT", None)
    return env


@pytest.fixture
def procs(ros_env: dict[str, str]) -> Iterator[Procs]:
    p = Procs(ros_env)
    try:
        yield p
    finally:
        p.kill_all()
        # a killed child leaves Fast DDS's /dev/shm files behind: remove what nobody uses now
        from shmtf.tools.shmclean import remove_unused

        remove_unused(min_age_s=0.5)


@pytest.fixture
def segment() -> Iterator[str]:
    name = f"/shmtf_wtest_{os.getpid()}_{uuid.uuid4().hex[:10]}"
    try:
        yield name
    finally:
        from shmtf.segment import unlink_segment

        unlink_segment(name)


@pytest.fixture
def ros_context(request: pytest.FixtureRequest) -> Iterator[object]:
    """An rclpy context of its own on the test module's ROS domain, shut down afterwards."""
    import rclpy
    from rclpy.context import Context

    ctx = Context()
    domain = module_domain(request.module.__name__)
    rclpy.init(context=ctx, domain_id=domain, signal_handler_options=None)
    try:
        yield ctx
    finally:
        rclpy.try_shutdown(context=ctx)
