"""Fixtures for the writer tests: a ROS domain per module, child processes that always die.

Every process a test starts goes through the ``procs`` fixture (``support.writer.Procs``, made
of ``support.children``), which stops what is still running (politely, then SIGKILL to its
process group) and reaps it in a finally, whatever the test did. Segments get unique names and
are unlinked afterwards. Tests that start ROS processes are marked ``slow`` and ``ros``;
``-m "not slow"`` leaves the in-process ones. Helpers live in ``support/writer.py``.
"""

from __future__ import annotations

import os
import uuid
from collections.abc import Iterator

import pytest
from shmtf.tools.procs import ros_env as ros_env_for
from support.writer import Procs, module_domain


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
