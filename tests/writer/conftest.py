"""Fixtures for the writer tests: a ROS domain per module, child processes that always die.

Every process a test starts goes through the ``procs`` fixture, which kills what is still
running (SIGKILL to its process group, then reaps) in a finally, whatever the test did.
Segments get unique names and are unlinked afterwards. Tests that start ROS processes are
marked ``slow`` and ``ros``; ``-m "not slow"`` leaves the in-process ones. Helpers live in
``writer_helpers.py``.
"""

from __future__ import annotations

import os
import uuid
from collections.abc import Iterator

import pytest
from support.writer import Procs, module_domain


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line("markers", "slow: starts ROS processes (seconds each)")
    config.addinivalue_line("markers", "ros: needs rclpy and tf2_msgs")


@pytest.fixture(scope="module")
def ros_env(request: pytest.FixtureRequest) -> dict[str, str]:
    env = dict(os.environ)
    env.pop("_ROS_WHEELS_BOOTSTRAP_COMPLETE", None)  # children start as from a shell
    env.pop("SHMTF_SEGMENT", None)
    env["ROS_DOMAIN_ID"] = str(module_domain(request.module.__name__))
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env.setdefault("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
    env["PYTHONUNBUFFERED"] = "1"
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
