"""``shmtf-writer``: the program that runs the host's one writer node.

::

    shmtf-writer [--help] [--ros-args -p segment:=NAME -p use_sim_time:=true ...]

It checks that ROS is importable, starts rclpy with *its own* signal handling
(so that SIGINT and SIGTERM both end in a clean shutdown: the segment marked
closed, readers keep its last data), creates
:class:`~shmtf.writer.node.WriterNode` and spins it with a
single-threaded executor until a signal. The executor runs the heartbeat timer,
``/clock`` and the parameter services; /tf and /tf_static are taken by the
node's ingest thread, which the shutdown stops and joins before the segment is
marked closed. Under systemd (``Type=notify``) it sends ``READY=1`` once the node exists (the
segment created, both subscriptions made) and ``STOPPING=1`` on its way out; the node sends the
``STATUS=`` lines and ``WATCHDOG=1`` (:mod:`shmtf.writer.sdnotify`). An exception escaping a
callback, or from one message on the ingest thread (a message that rclpy cannot deserialize
on the generated-message path, say), is logged, rate-limited, and the writer goes on: one bad
publisher must not take every node's transforms away. If the ingest thread itself ends
with an error, the writer shuts down cleanly and exits with code 1, so that
systemd restarts it.

Exit codes (also in docs/writer.md; systemd's ``RestartPreventExitStatus`` uses them):

== ==============================================================================
0  stopped by SIGINT or SIGTERM; the segment was marked closed
1  unexpected error (see the log)
2  bad command line, unknown parameter (named with the nearest real one) or bad value
3  another writer owns the segment; the message names its pid; that writer is untouched
4  a ROS dependency does not import (rclpy, tf2_msgs): run tools/dev/bootstrap.sh
== ==============================================================================
"""

from __future__ import annotations

import contextlib
import enum
import os
import signal
import sys
import threading
from collections.abc import Iterator, Sequence
from types import FrameType
from typing import TYPE_CHECKING, Any

from shmtf.writer import testhooks

from shmtf.errors import RosDependencyError, WriterConfigError, WriterRunningError
from shmtf.ingest.throttle import ReportThrottle

if TYPE_CHECKING:
    from shmtf.writer.node import WriterNode

__all__ = ["ExitCode", "main"]

PROG = "shmtf-writer"
# How often the spin loop looks at the ingest thread's health while nothing else wakes it; a
# signal wakes it at once (see _signal_wakeup).
_SPIN_TIMEOUT_S = 1.0
_ERROR_REPORT_PERIOD_S = 5.0
_STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


class ExitCode(enum.IntEnum):
    """The writer's exit status."""

    OK = 0
    ERROR = 1
    USAGE = 2
    WRITER_RUNNING = 3
    ROS_MISSING = 4


def _usage() -> str:
    from shmtf.writer.config import parameters_help

    return (
        f"usage: {PROG} [-h] [--ros-args -p NAME:=VALUE ...]\n\n"
        "Subscribe to /tf and /tf_static and write every transform into the host's shmtf\n"
        "shared-memory segment, which every shmtf.Buffer reads. One writer per segment.\n"
        f"\n{parameters_help()}\n\n"
        "exit codes: 0 stopped by SIGINT/SIGTERM, 1 error, 2 bad usage or parameter,\n"
        "            3 another writer owns the segment,\n"
        "            4 rclpy/tf2_msgs missing (tools/dev/bootstrap.sh)\n"
        "docs: docs/writer.md\n"
    )


def _fail(code: ExitCode, message: str) -> int:
    sys.stderr.write(f"{PROG}: {message}\n")
    sys.stderr.flush()
    return int(code)


def _user_args(argv: Sequence[str]) -> list[str]:
    """The arguments that are not ROS's: rclpy's own ``remove_ros_args`` (program name dropped).

    Without rclpy (exit code 4 follows, with its message) the arguments before ``--ros-args``.
    """
    try:
        from rclpy.utilities import remove_ros_args
    except ImportError:
        rest = list(argv[1:])
        return rest[: rest.index("--ros-args")] if "--ros-args" in rest else rest
    try:
        return list(remove_ros_args(args=list(argv)))[1:]
    except Exception as exc:  # rcl's argument errors have no class of their own
        raise _Exit(ExitCode.USAGE, f"invalid ROS arguments: {exc}") from None


class _Stop:
    """What the signal handlers set: the main loop checks it between spins."""

    def __init__(self) -> None:
        self.signal: int | None = None

    def __call__(self, signum: int, frame: FrameType | None) -> None:
        self.signal = signum


class _Exit(Exception):
    """Leave ``main`` with this exit code and message."""

    def __init__(self, code: ExitCode, message: str) -> None:
        super().__init__(message)
        self.code = code


def main(argv: Sequence[str] | None = None) -> int:
    """Run the writer until SIGINT or SIGTERM; return the exit code (see the module docstring)."""
    argv = list(sys.argv if argv is None else argv)
    if "--bag" in argv[1:]:  # a recording instead of DDS: writer/replay.py
        from shmtf.writer.replay import main as replay_main

        return replay_main(argv[1:])
    try:
        user = _user_args(argv)
        if any(a in ("-h", "--help") for a in user):
            sys.stdout.write(_usage())
            return int(ExitCode.OK)
        if user:
            raise _Exit(
                ExitCode.USAGE,
                f"unexpected arguments {user}; parameters go after --ros-args "
                f"(`{PROG} --ros-args -p segment:=my_segment`); see --help",
            )
        _run(argv)
    except _Exit as exc:
        return _fail(exc.code, str(exc))
    return int(ExitCode.OK)


def _import_ros() -> Any:
    """Import rclpy and tf2_msgs, or exit with code 4; return the rclpy module."""
    try:
        import rclpy  # imported here, not at the top, so that a missing ROS gives exit code 4

        from shmtf.ingest.listener import load_tfmessage

        load_tfmessage()
    except RosDependencyError as exc:
        raise _Exit(ExitCode.ROS_MISSING, str(exc)) from None
    except ImportError as exc:
        raise _Exit(
            ExitCode.ROS_MISSING,
            f"cannot import rclpy ({exc}): run tools/dev/bootstrap.sh, or source a ROS 2 install",
        ) from None
    return rclpy


def _run(argv: list[str]) -> None:
    """rclpy with our signal handling, the node, the spin loop, the clean shutdown."""
    rclpy = _import_ros()
    from rclpy.signals import SignalHandlerOptions
    from shmtf.writer.node import WriterNode

    stop = _Stop()
    previous = {sig: signal.signal(sig, stop) for sig in _STOP_SIGNALS}
    if testhooks.hang_store_seconds() is not None:  # a Python handler, so that it is relayed
        previous[testhooks.HANG_STORE_SIGNAL] = signal.signal(
            testhooks.HANG_STORE_SIGNAL, lambda signum, frame: None
        )
    try:
        try:
            rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
        except Exception as exc:  # rcl's argument errors have no class of their own
            raise _Exit(ExitCode.USAGE, f"invalid ROS arguments: {exc}") from None
        try:
            node = _start(WriterNode)
            node.notify_ready()
            try:
                _spin(node, stop)
            finally:
                _shutdown(node, stop)
        finally:
            rclpy.try_shutdown()
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def _start(node_class: type[WriterNode]) -> WriterNode:
    """Create the node (and the segment); map its failures to exit codes."""
    try:
        return node_class()
    except WriterConfigError as exc:
        raise _Exit(ExitCode.USAGE, str(exc)) from None
    except WriterRunningError as exc:
        raise _Exit(
            ExitCode.WRITER_RUNNING, f"{exc} (this process, pid {os.getpid()}, exits)"
        ) from None
    except Exception as exc:  # the exit code and the message are the interface
        raise _Exit(ExitCode.ERROR, f"cannot start: {type(exc).__name__}: {exc}") from None


@contextlib.contextmanager
def _signal_wakeup(node: WriterNode, stop: _Stop) -> Iterator[None]:
    """Wake the executor the moment SIGINT or SIGTERM arrives.

    Python runs a signal handler only once the main thread is back in Python, and the main
    thread sits in ``spin_once``; so the C-level handler's wake-up byte (``set_wakeup_fd``) is
    read by a small thread, which records the signal and triggers a guard condition the
    executor waits on. The spin loop then needs no short timeout to notice a signal, and an
    idle writer's executor wakes about once a second instead of ten times. The test hook's
    signal (:mod:`shmtf.writer.testhooks`) is relayed too, to hang the store.
    """
    read_fd, write_fd = os.pipe()
    os.set_blocking(write_fd, False)
    guard = node.create_guard_condition(lambda: None)

    hang_s = testhooks.hang_store_seconds()

    def relay() -> None:
        while data := os.read(read_fd, 64):
            for signum in data:
                if signum in _STOP_SIGNALS:
                    stop.signal = signum
                    guard.trigger()
                elif hang_s is not None and signum == testhooks.HANG_STORE_SIGNAL:
                    testhooks.hang_store(node.store, hang_s)

    previous = signal.set_wakeup_fd(write_fd, warn_on_full_buffer=False)
    thread = threading.Thread(target=relay, name="shmtf-signal-wakeup", daemon=True)
    thread.start()
    try:
        yield
    finally:
        signal.set_wakeup_fd(previous)
        os.close(write_fd)  # the relay reads end-of-file and returns
        thread.join(timeout=1.0)
        os.close(read_fd)
        node.destroy_guard_condition(guard)


def _spin(node: WriterNode, stop: _Stop) -> None:
    """Spin until a signal; log (rate-limited) and survive exceptions from callbacks."""
    from rclpy.executors import SingleThreadedExecutor

    executor = SingleThreadedExecutor(context=node.context)
    executor.add_node(node)
    throttle = ReportThrottle(_ERROR_REPORT_PERIOD_S)
    try:
        with _signal_wakeup(node, stop):
            _spin_until_stopped(node, stop, executor, throttle)
    finally:
        executor.remove_node(node)
        executor.shutdown(timeout_sec=1.0)


def _spin_until_stopped(
    node: WriterNode, stop: _Stop, executor: Any, throttle: ReportThrottle
) -> None:
    """The spin loop proper: one ``spin_once`` at a time until a signal or a dead ingest."""
    from rclpy.executors import ExternalShutdownException

    logger = node.get_logger()
    while stop.signal is None:
        ingest = node.listener.ingest if node.listener is not None else None
        if ingest is not None and ingest.error is not None:
            raise _Exit(
                ExitCode.ERROR,
                f"the /tf ingest thread stopped: {type(ingest.error).__name__}: {ingest.error}",
            )
        try:
            executor.spin_once(timeout_sec=_SPIN_TIMEOUT_S)
        except (ExternalShutdownException, KeyboardInterrupt):
            break
        except Exception as exc:
            extra = throttle.admit()
            if extra is not None:
                logger.error(
                    f"dropped a message: {type(exc).__name__}: {exc}{extra}; still running"
                )


def _shutdown(node: WriterNode, stop: _Stop) -> None:
    """Mark the segment closed, then leave the ROS graph."""
    name = node.store.name if node.store is not None else "?"
    counters = node.store.counters() if node.store is not None else {}
    ingest = node.listener.ingest if node.listener is not None else None
    if stop.signal is not None:
        why = signal.Signals(stop.signal).name
    elif ingest is not None and ingest.error is not None:
        why = "the /tf ingest thread failed"
    else:
        why = "ROS shutdown"
    node.notifier.stopping(f"stopping ({why})")
    node.close()
    node.get_logger().info(
        f"{why}: segment {name} marked closed after {counters.get('messages', 0)} messages, "
        f"{counters.get('stored', 0)} transforms stored"
    )
    node.destroy_node()


if __name__ == "__main__":
    sys.exit(main())
