"""The tests' one process harness: a child in its own process group that always dies.

Every process a test starts goes through :class:`Child` (a child that runs alongside the test)
or :func:`run_child` (a child run to its end). A child gets a session, hence a process group, of
its own, so one ``killpg`` stops it and everything it started (a ROS node's helpers, a shell's
commands). Its stdout and stderr are read line by line on threads as they come, so a child never
blocks on a full pipe and a failing test can show what the child said. A stdout line that is a
JSON object with an ``"event"`` key is an *event* (the ready line of the tests' child scripts is
``{"event": "ready", ...}``); every other line is kept as output.

:class:`Children` is what a fixture holds: it starts children and, in the fixture's finally,
stops them all (stdin closed, then ``SIGTERM``, then ``SIGKILL`` to each process group) and
reaps them, whatever the test did. ``with Child(...) as c:`` does the same for one child.

A child script that imports ``support.*`` puts tests/ on its own ``sys.path`` (as the fuzz
children do): the children's environment is the test's, nothing added.
"""

from __future__ import annotations

import contextlib
import json
import os
import queue
import re
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import IO, Any

__all__ = ["Child", "Children", "python_module", "run_child"]

Match = str | re.Pattern[str] | Callable[[str], bool]
"""What a waited-for line must be: a substring, a regular expression (searched) or a predicate."""


def python_module(module: str, *args: str) -> list[str]:
    """The command line that runs ``python -m MODULE ARGS`` with this interpreter."""
    return [sys.executable, "-m", module, *args]


_SIGTERM = signal.SIGTERM  # (Child.signal, a method, hides the module in the class's body)


def _matches(line: str, match: Match) -> bool:
    if isinstance(match, str):
        return match in line
    if isinstance(match, re.Pattern):
        return match.search(line) is not None
    return match(line)


def _tail(lines: Sequence[str], n: int = 30) -> str:
    return "\n".join(f"    {line}" for line in lines[-n:])


class Child:
    """One child process in a session of its own, its output read on threads.

    Args:
        cmd: the command line.
        name: how messages name the child (default: the command's last part).
        env: its environment (default: this one's).
        cwd: its working directory.
        stdout: ``None`` to read stdout here (the default), or a file descriptor to give it
            instead (a terminal's, for a test that needs one).
        events: whether JSON lines with an ``"event"`` key are events (default) or output.
    """

    def __init__(
        self,
        cmd: Sequence[str | Path],
        *,
        name: str | None = None,
        env: dict[str, str] | None = None,
        cwd: str | Path | None = None,
        stdout: int | None = None,
        events: bool = True,
    ) -> None:
        self.cmd = [str(c) for c in cmd]
        self.name = name or Path(self.cmd[-1]).name
        self.parse_events = events
        self.events: queue.Queue[dict[str, Any]] = queue.Queue()
        self.out: list[str] = []
        """Every stdout line that was no event, in order."""
        self.err: list[str] = []
        """Every stderr line, in order."""
        self._lines: dict[str, queue.Queue[str | None]] = {
            "out": queue.Queue(),
            "err": queue.Queue(),
        }
        self._raw: dict[str, list[str]] = {"out": [], "err": []}
        self.started = time.monotonic()
        """When it was started (``time.monotonic()``)."""
        self.proc = subprocess.Popen(
            self.cmd,
            env=env,
            cwd=cwd,
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE if stdout is None else stdout,
            stderr=subprocess.PIPE,
            text=True,
            errors="replace",  # a child's bad bytes are shown, never a dead reader thread
            start_new_session=True,
        )
        self._readers: list[threading.Thread] = []
        self._streams: list[IO[str]] = []
        streams = [("err", self.proc.stderr)]
        if stdout is None:
            streams.insert(0, ("out", self.proc.stdout))
        else:
            self._lines["out"].put(None)
        for which, stream in streams:
            assert stream is not None
            self._streams.append(stream)
            thread = threading.Thread(
                target=self._read, args=(which, stream), daemon=True, name=f"{self.name}-{which}"
            )
            thread.start()
            self._readers.append(thread)

    def _read(self, which: str, stream: IO[str]) -> None:
        sink = self.out if which == "out" else self.err
        with contextlib.suppress(ValueError, OSError):  # the pipe closed under us in kill()
            for raw in stream:
                self._raw[which].append(raw)
                line = raw.rstrip("\n")
                if which == "out" and self.parse_events and line.startswith("{"):
                    with contextlib.suppress(json.JSONDecodeError):
                        event = json.loads(line)
                        if isinstance(event, dict) and "event" in event:
                            self.events.put(event)
                            continue
                sink.append(line)
                self._lines[which].put(line)
        self._lines[which].put(None)

    # ------------------------------------------------------------------ state and output

    @property
    def pid(self) -> int:
        """The child's pid, which is also its process group's and its session's id."""
        return self.proc.pid

    @property
    def returncode(self) -> int | None:
        """The exit status (negative: killed by that signal), or None while it runs."""
        return self.proc.poll()

    def alive(self) -> bool:
        """Whether the child has not exited yet."""
        return self.proc.poll() is None

    def output(self) -> str:
        """Everything the child printed so far that was no event: stdout, then stderr."""
        return "\n".join(self.out + self.err)

    def why(self, what: str) -> str:
        """A failure message: ``what`` happened to this child, then its last output."""
        tail = _tail(self.out + self.err)
        return f"{self.name} {what} (rc={self.proc.poll()})" + (
            f"; its last output:\n{tail}" if tail else ""
        )

    # ------------------------------------------------------------------ waiting

    def wait_event(self, name: str, timeout: float = 20.0) -> dict[str, Any]:
        """The next event called ``name`` (events of other names before it are dropped).

        Raises:
            AssertionError: the child exited first, or ``timeout`` seconds passed.
        """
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
        raise AssertionError(self.why(f"sent no {name!r} event within {timeout:g} s"))

    def wait_ready(self, timeout: float = 30.0) -> dict[str, Any]:
        """The child's ``{"event": "ready", ...}`` line: it is set up and takes commands."""
        return self.wait_event("ready", timeout)

    def next_line(self, stream: str = "out", timeout: float = 20.0) -> str:
        """The next line of output on ``stream`` (``"out"`` or ``"err"``) not yet taken here.

        Raises:
            AssertionError: the stream ended first, or ``timeout`` seconds passed.
        """
        try:
            line = self._lines[stream].get(timeout=timeout)
        except queue.Empty:
            raise AssertionError(
                self.why(f"printed no line on std{stream} within {timeout:g} s")
            ) from None
        if line is None:
            self._lines[stream].put(None)
            raise AssertionError(self.why(f"closed std{stream}"))
        return line

    def wait_line(self, match: Match, stream: str = "out", timeout: float = 20.0) -> str:
        """The next line on ``stream`` that ``match`` fits; lines before it are passed over."""
        deadline = time.monotonic() + timeout
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                raise AssertionError(self.why(f"printed no line fitting {match!r}"))
            line = self.next_line(stream, left)
            if _matches(line, match):
                return line

    def wait_exit(self, timeout: float = 15.0) -> int:
        """Wait for the child to exit by itself; its exit status, once its output is read.

        Raises:
            AssertionError: it still runs after ``timeout`` seconds.
        """
        try:
            code = self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            raise AssertionError(self.why(f"did not exit within {timeout:g} s")) from None
        for thread in self._readers:
            thread.join(5.0)
        return code

    def text(self, stream: str = "out") -> str:
        """All the child printed on ``stream`` so far, exactly (event lines included)."""
        return "".join(self._raw[stream])

    def rest(self, stream: str = "out") -> str:
        """The lines on ``stream`` not yet taken by :meth:`next_line`, once the stream ended."""
        lines = []
        while (line := self._lines[stream].get(timeout=5.0)) is not None:
            lines.append(line)
        self._lines[stream].put(None)
        return "".join(f"{line}\n" for line in lines)

    # ------------------------------------------------------------------ talking to it

    def write_line(self, text: str) -> None:
        """Write one line to the child's stdin."""
        assert self.proc.stdin is not None
        self.proc.stdin.write(text + "\n")
        self.proc.stdin.flush()

    def send(self, op: str, **args: Any) -> None:
        """Send one JSON command; its answer is the next ``reply`` event (:meth:`wait_event`)."""
        self.write_line(json.dumps({"op": op, **args}))

    def call(self, op: str, timeout: float = 20.0, **args: Any) -> dict[str, Any]:
        """Send one JSON command and return its ``reply`` event."""
        self.send(op, **args)
        return self.wait_event("reply", timeout)

    def close_stdin(self) -> None:
        """Close the child's stdin: the tests' child scripts end when it closes."""
        with contextlib.suppress(Exception):
            assert self.proc.stdin is not None
            self.proc.stdin.close()

    def signal(self, sig: int) -> None:
        """Send ``sig`` to the child itself (nothing if it is gone)."""
        with contextlib.suppress(ProcessLookupError):
            os.kill(self.pid, sig)

    def signal_group(self, sig: int) -> None:
        """Send ``sig`` to the child's whole process group (nothing if it is gone)."""
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(self.pid, sig)

    # ------------------------------------------------------------------ ending it

    def kill(self) -> None:
        """SIGKILL the child's whole process group, reap the child and close its pipes."""
        self.signal_group(signal.SIGKILL)
        with contextlib.suppress(subprocess.TimeoutExpired):
            self.proc.wait(10.0)
        self.close_stdin()
        for thread in self._readers:
            thread.join(2.0)
        # a pipe whose reader still reads (a process outside the group holds its other end) is
        # left to that daemon thread: closing it under the reader would block on its lock
        for stream, reader in zip(self._streams, self._readers, strict=True):
            if not reader.is_alive():
                with contextlib.suppress(Exception):
                    stream.close()

    def stop(self, sig: int | None = _SIGTERM, grace_s: float = 5.0) -> int | None:
        """End the child: stdin closed, ``sig`` (if any), ``grace_s`` to exit, then :meth:`kill`.

        Returns:
            Its exit status (negative: the signal that ended it).
        """
        self.close_stdin()
        if sig is not None and self.alive():
            self.signal(sig)
        with contextlib.suppress(subprocess.TimeoutExpired):
            self.proc.wait(grace_s)
        self.kill()
        return self.proc.poll()

    def __enter__(self) -> Child:
        return self

    def __exit__(self, *exc: object) -> None:
        self.kill()


class Children:
    """The children of one test: started here, all stopped and reaped by :meth:`kill_all`.

    Args:
        env: the environment children get unless :meth:`start` is given another.
    """

    def __init__(self, env: dict[str, str] | None = None) -> None:
        self.env = env
        self.children: list[Child] = []

    def start(self, cmd: Sequence[str | Path], **kw: Any) -> Child:
        """Start a :class:`Child` (arguments as its); it is stopped by :meth:`kill_all`."""
        kw.setdefault("env", self.env)
        child = Child(cmd, **kw)
        self.children.append(child)
        return child

    def polite(self, child: Child) -> int | None:
        """The signal that asks ``child`` to end when its stdin closes (None: closing is enough)."""
        return signal.SIGTERM

    def kill_all(self, grace_s: float = 3.0) -> None:
        """Stop every child: stdin closed, the polite signal, ``grace_s`` to go, then SIGKILL.

        Going politely first lets a ROS node remove its Fast DDS files in /dev/shm and a store
        close its segment; SIGKILL to the process group follows for whatever is still there.
        """
        for child in self.children:
            child.close_stdin()
            sig = self.polite(child)
            if sig is not None and child.alive():
                child.signal(sig)
        deadline = time.monotonic() + grace_s
        for child in self.children:
            with contextlib.suppress(subprocess.TimeoutExpired):
                child.proc.wait(max(0.0, deadline - time.monotonic()))
        for child in self.children:
            child.kill()

    def __iter__(self) -> Iterator[Child]:
        return iter(self.children)


def run_child(
    cmd: Sequence[str | Path],
    *,
    timeout: float = 60.0,
    env: dict[str, str] | None = None,
    cwd: str | Path | None = None,
    stdin_text: str | None = None,
    check: bool = False,
) -> subprocess.CompletedProcess[str]:
    """Run a child to its end in a process group of its own; stdout and stderr captured.

    The answer is :func:`subprocess.run`'s, so a test reads ``.returncode``, ``.stdout`` and
    ``.stderr`` as it would there; ``stdin_text`` is written to the child's stdin, which is then
    closed.

    Past ``timeout`` the whole group is killed and reaped and the test fails with the child's
    output so far. ``check=True`` fails the test on a non-zero exit status as well.
    """
    child = Child(cmd, env=env, cwd=cwd, events=False)
    try:
        if stdin_text is not None:
            with contextlib.suppress(BrokenPipeError):
                assert child.proc.stdin is not None
                child.proc.stdin.write(stdin_text)
        child.close_stdin()
        code = child.wait_exit(timeout)
    finally:
        child.kill()
    done = subprocess.CompletedProcess(child.cmd, code, child.text("out"), child.text("err"))
    if check and code != 0:
        raise AssertionError(child.why(f"exited with {code}: {' '.join(child.cmd)}"))
    return done
