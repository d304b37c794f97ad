"""Helpers of the writer tests: ROS availability, writer and ROS children, polling.

Kept out of conftest.py so that test modules import them by a name no other directory uses.
The children are :mod:`support.children`'s; :class:`Procs` adds what a writer test starts.
"""

from __future__ import annotations

import os
import signal
import sys
import time
import zlib
from collections.abc import Callable
from typing import Any

import pytest
from shmtf.tools.procs import writer_command

from support.children import Child, Children
from support.paths import SUPPORT

ROSPROC = SUPPORT / "rosproc.py"
S = 1_000_000_000


def ros_missing() -> str | None:
    """Why the ROS side cannot run here, or None."""
    try:
        import rclpy  # noqa: F401
        from tf2_msgs.msg import TFMessage  # noqa: F401
    except ImportError as exc:
        return f"ROS not importable ({exc}); run tools/dev/bootstrap.sh"
    return None


needs_ros = pytest.mark.skipif(ros_missing() is not None, reason=str(ros_missing()))


class Procs(Children):
    """The children of one writer test, in its ROS domain: ``rosproc.py`` roles and writers.

    :meth:`kill_all` (the ``procs`` fixture's finally) closes every child's stdin (roles end),
    sends writers SIGTERM (they close their segment), SIGKILLs what is left and unlinks the
    segments the writers were given.
    """

    def __init__(self, env: dict[str, str]) -> None:
        super().__init__(env)
        self.segments: list[str] = []

    def role(self, role: str, *args: str, wait: bool = True) -> Child:
        """Start a ``rosproc.py`` role and (unless ``wait=False``) wait until it is ready."""
        proc = self.start([sys.executable, ROSPROC, role, *args], name=f"{role}:{'/'.join(args)}")
        if wait:
            proc.wait_ready(30.0)
        return proc

    def writer(self, segment: str, **params: Any) -> Child:
        """Start ``shmtf-writer`` on ``segment`` with ROS parameters (not waiting for it)."""
        self.segments.append(segment)
        return self.start(writer_command(segment, **params), name=f"writer:{segment}")

    def polite(self, child: Child) -> int | None:
        """SIGTERM for a writer (it closes its segment); roles end when their stdin closes."""
        return signal.SIGTERM if child.name.startswith("writer") else None

    def kill_all(self, grace_s: float = 3.0) -> None:
        super().kill_all(grace_s)
        from shmtf.segment import unlink_segment

        for name in self.segments:
            unlink_segment(name)


def module_domain(module: str) -> int:
    """A ROS_DOMAIN_ID in 150..232 derived from this pid and the test module."""
    return 150 + (os.getpid() * 31 + zlib.crc32(module.encode())) % 83


def wait_until(pred: Callable[[], Any], timeout: float = 15.0, what: str = "condition") -> Any:
    """Poll ``pred`` until it returns something truthy; return that, or fail after ``timeout``."""
    deadline = time.monotonic() + timeout
    last_exc: BaseException | None = None
    while time.monotonic() < deadline:
        try:
            value = pred()
            if value:
                return value
        except Exception as exc:
            last_exc = exc
        time.sleep(0.02)
    raise AssertionError(
        f"timed out after {timeout} s waiting for {what}"
        + (f" (last error: {last_exc!r})" if last_exc else "")
    )


def wait_alive(segment: str, writer: Child, timeout: float = 20.0) -> Any:
    """Wait until ``writer`` has created ``segment`` and its heartbeat is fresh; the snapshot."""
    from shmtf.reader import WriterStatus, snapshot

    def ready() -> Any:
        if not writer.alive():
            raise AssertionError(f"writer exited ({writer.proc.returncode}):\n{writer.output()}")
        snap = snapshot(segment)
        return (
            snap
            if snap.status is WriterStatus.ALIVE and snap.header["writer_pid"] == writer.pid
            else None
        )

    try:
        return wait_until(ready, timeout, f"writer pid {writer.pid} alive on {segment}")
    except AssertionError as exc:
        raise AssertionError(f"{exc}\nwriter output:\n{writer.output()}") from None
