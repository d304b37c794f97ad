"""Helpers of the writer tests: ROS availability, child processes, polling.

Kept out of conftest.py so that test modules import them by a name no other directory uses.
"""

from __future__ import annotations

import contextlib
import json
import os
import queue
import signal
import subprocess
import sys
import threading
import time
import zlib
from collections.abc import Callable
from typing import Any

import pytest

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


class Proc:
    """A child process: JSON events from stdout on a queue, stderr kept, JSON commands to stdin."""

    def __init__(self, name: str, cmd: list[str], env: dict[str, str]) -> None:
        self.name = name
        self.cmd = cmd
        self.events: queue.Queue[dict[str, Any]] = queue.Queue()
        self.out: list[str] = []
        self.err: list[str] = []
        self.started = time.monotonic()
        self.proc = subprocess.Popen(
            cmd,
            env=env,
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            start_new_session=True,
        )
        for stream, sink, parse in (
            (self.proc.stdout, self.out, True),
            (self.proc.stderr, self.err, False),
        ):
            threading.Thread(target=self._read, args=(stream, sink, parse), daemon=True).start()

    def _read(self, stream: Any, sink: list[str], parse: bool) -> None:
        for line in stream:
            if parse and line.startswith("{"):
                with contextlib.suppress(json.JSONDecodeError):
                    self.events.put(json.loads(line))
                    continue
            sink.append(line.rstrip("\n"))

    @property
    def pid(self) -> int:
        return self.proc.pid

    def alive(self) -> bool:
        return self.proc.poll() is None

    def output(self) -> str:
        return "\n".join(self.out + self.err)

    def wait_event(self, name: str, timeout: float = 20.0) -> dict[str, Any]:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            try:
                event = self.events.get(timeout=0.1)
            except queue.Empty:
                if not self.alive() and self.events.empty():
                    break
                continue
            if event.get("event") == name:
                return event
        raise AssertionError(
            f"{self.name}: no {name!r} event (rc={self.proc.poll()}); output:\n"
            + "\n".join((self.out + self.err)[-30:])
        )

    def send(self, op: str, **args: Any) -> None:
        """Send one command; its reply is the next ``reply`` event (:meth:`wait_event`)."""
        assert self.proc.stdin is not None
        self.proc.stdin.write(json.dumps({"op": op, **args}) + "\n")
        self.proc.stdin.flush()

    def call(self, op: str, timeout: float = 20.0, **args: Any) -> dict[str, Any]:
        """Send one command and return its reply."""
        self.send(op, **args)
        return self.wait_event("reply", timeout)

    def wait_exit(self, timeout: float = 15.0) -> int:
        try:
            return self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            raise AssertionError(f"{self.name} did not exit; output:\n{self.output()}") from None

    def signal(self, sig: int) -> None:
        with contextlib.suppress(ProcessLookupError):
            os.kill(self.pid, sig)

    def kill(self) -> None:
        """SIGKILL the child's whole process group and reap it."""
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(self.pid, signal.SIGKILL)
        with contextlib.suppress(subprocess.TimeoutExpired):
            self.proc.wait(5.0)
        for stream in (self.proc.stdin, self.proc.stdout, self.proc.stderr):
            with contextlib.suppress(Exception):
                stream.close()


class Procs:
    """Starts children in a ROS domain; :meth:`kill_all` runs in the fixture's finally."""

    def __init__(self, env: dict[str, str]) -> None:
        self.env = env
        self.children: list[Proc] = []
        self.segments: list[str] = []

    def start(self, name: str, cmd: list[str], env: dict[str, str] | None = None) -> Proc:
        proc = Proc(name, cmd, env or self.env)
        self.children.append(proc)
        return proc

    def role(self, role: str, *args: str, wait: bool = True) -> Proc:
        """Start a ``rosproc.py`` role and (unless ``wait=False``) wait until it is ready."""
        proc = self.start(f"{role}:{'/'.join(args)}", [sys.executable, str(ROSPROC), role, *args])
        if wait:
            proc.wait_event("ready", 30.0)
        return proc

    def writer(self, segment: str, **params: Any) -> Proc:
        """Start ``shmtf-writer`` on ``segment`` (not waiting for it)."""
        self.segments.append(segment)
        cmd = [sys.executable, "-m", "shmtf.writer.main", "--ros-args", "-p", f"segment:={segment}"]
        for key, value in params.items():
            text = str(value).lower() if isinstance(value, bool) else str(value)
            cmd += ["-p", f"{key}:={text}"]
        return self.start(f"writer:{segment}", cmd)

    def kill_all(self, grace_s: float = 3.0) -> None:
        """Stop every child: stdin closed (roles exit), SIGTERM (writers), then SIGKILL.

        Going politely first lets Fast DDS remove its shared-memory files; SIGKILL follows for
        whatever is still there after ``grace_s``.
        """
        for child in self.children:
            with contextlib.suppress(Exception):
                child.proc.stdin.close()
            if child.alive() and child.name.startswith("writer"):
                child.signal(signal.SIGTERM)
        deadline = time.monotonic() + grace_s
        for child in self.children:
            with contextlib.suppress(subprocess.TimeoutExpired):
                child.proc.wait(max(0.0, deadline - time.monotonic()))
        for child in self.children:
            child.kill()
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


def wait_alive(segment: str, writer: Proc, timeout: float = 20.0) -> Any:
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
