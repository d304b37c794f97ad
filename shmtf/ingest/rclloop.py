"""CTakeLoop: /tf and /tf_static taken, parsed and stored in C over rcl, without the GIL.

The C side is ``shmtf._rclloop`` (shmtf/core/rclloop.c).

Why: after the ingest thread (:mod:`shmtf.ingest.loop`) the writer's remaining cost was Python
per message (rclpy's wait and take, the message info dict, the loop itself). Here taking is C,
which never takes the GIL: each message is taken serialized with
``rcl_take_serialized_message``, parsed with the core's CDR parser and stored with
``store_set``, then waiting readers are woken. No Python runs per message. Two modes, the first
the default:

* **events**: where the rmw supports it (rmw_fastrtps does), messages are taken in the
  subscriptions' new-message callbacks, on the middleware's own receive thread: no hand-over to
  a thread of ours per message. A pthread of ours stays as a supervisor that takes nothing (the
  rmw calls the callback holding its reader's lock; a second taker would cross that lock order);
* **wait** (``SHMTF_TAKE_LOOP=wait``, or an rmw without those callbacks): the pthread waits on the
  two subscriptions and a guard condition with ``rcl_wait`` and takes what each wake-up finds.

The subscriptions stay rclpy's: they are created here exactly as :class:`IngestLoop` creates them
(on the node's rcl handle, so the graph, remappings and QoS are rclpy's), and only their rcl
pointers (``handle.pointer``, an internal interface of rclpy 7.1) are handed to C. The handles
are held "in use" (rclpy's context manager) while the thread runs, so rclpy cannot destroy them
under it. The Python node keeps the parameters, the heartbeat, ``/clock`` and the lifecycle.

Who published: the C loop matches each message's publisher GID against the graph's publishers
of the two topics and stores that node's name as the transforms' authority; a ``/tf_static``
message from a GID the graph does not name yet is held until it does (at most a second), so
that a one-shot static shows its publisher (see docs/writer.md, "Who publishes each frame").

In either mode the C thread also writes the heartbeat on system time (:meth:`set_beat`),
watched by the Python timer's :meth:`checkin`.

Health, as :class:`IngestLoop`: :meth:`problem` reports a dead loop, or one that has not come
round for ``stall_s``; the heartbeat is withheld meanwhile. Refused transforms are collected by
the C thread and logged from :meth:`report_rejections`, which the heartbeat tick calls.

:func:`unavailable` says why this path cannot run (no ``shmtf._rclloop`` built, an rclpy
version it was not tested with, ``SHMTF_TAKE_LOOP=python``); the writer then uses IngestLoop.
"""

from __future__ import annotations

import contextlib
import importlib.metadata
import logging
import os
import time
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any

from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy

if TYPE_CHECKING:
    from rclpy.node import Node
    from rclpy.qos import QoSProfile

__all__ = ["SUPPORTED_RCLPY", "CTakeLoop", "rclpy_version", "unavailable"]

log = logging.getLogger("shmtf.ingest.rclloop")

#: rclpy versions whose internal handles (``Subscription.pointer`` & co) this was tested with.
SUPPORTED_RCLPY = ("7.1.",)
WAIT_S = 0.1
STALL_S = 0.5
TAKE_LIMIT = 100


def rclpy_version() -> str | None:
    """The installed rclpy's version (wheel metadata, else its ament package.xml), or None."""
    for dist in ("ros-jazzy-rclpy", "rclpy"):
        with contextlib.suppress(importlib.metadata.PackageNotFoundError):
            return importlib.metadata.version(dist)
    for prefix in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        path = os.path.join(prefix, "share", "rclpy", "package.xml")
        with contextlib.suppress(OSError), open(path, encoding="utf-8") as f:
            text = f.read()
            start = text.find("<version>")
            if start >= 0:
                return text[start + 9 : text.find("</version>", start)].strip()
    return None


def unavailable() -> str | None:
    """Why the C take loop cannot run here, or None when it can."""
    if os.environ.get("SHMTF_TAKE_LOOP", "").lower() == "python":
        return "SHMTF_TAKE_LOOP=python"
    try:
        from shmtf import _rclloop  # noqa: F401
    except ImportError as exc:
        return f"shmtf._rclloop does not load ({exc})"
    version = rclpy_version()
    if version is None or not version.startswith(SUPPORTED_RCLPY):
        return f"rclpy {version or '(unknown version)'} is not one the C loop was tested with"
    for cls in ("Subscription", "Node", "Context", "GuardCondition"):
        if not hasattr(getattr(_rclpy, cls, None), "pointer"):
            return f"rclpy's {cls} handle has no pointer"
    return None


class CTakeLoop:
    """The writer's /tf and /tf_static subscriptions, taken and stored by ``shmtf._rclloop``.

    Args:
        node: the node whose rcl handle owns the subscriptions (and whose context they use).
        msg_type: the message class (its type support must be imported).
        topics: ``(topic, qos, static)`` per subscription.
        writer: the ``_core.Writer`` the loop stores into (serialised with Python's calls by
            the writer's own mutex).
        on_rejection: ``on_rejection(reason, child, parent, all_reasons, why)`` for every
            refused transform, called from :meth:`report_rejections` (a Python thread).
        on_unlisted: ``on_unlisted(reason, count)``: refusals of that reason the C thread's report
            ring had no room to list (it keeps at least one of every reason), so that the log can
            still give their count.

    Call :meth:`start`, and :meth:`close` to stop the thread, join it and destroy the
    subscriptions (before the node is destroyed).
    """

    @property
    def path(self) -> str:
        """What the writer's start-up line says of this path."""
        how = {
            "events": "taken in the rmw's new-message callbacks",
            "wait": "taken by a thread waiting on rcl_wait",
        }.get(self.mode, self.mode)
        return f"C take loop (rcl, no Python per message; {how})"

    def __init__(
        self,
        node: Node,
        msg_type: type[Any],
        topics: Sequence[tuple[str, QoSProfile, bool]],
        writer: Any,
        on_rejection: Callable[[int, bytes, bytes, int, str], None],
        *,
        on_unlisted: Callable[[int, int], None] | None = None,
        wait_s: float = WAIT_S,
        stall_s: float = STALL_S,
        take_limit: int = TAKE_LIMIT,
    ) -> None:
        from shmtf import _rclloop

        context: Any = node.context.handle
        if context is None:
            raise RuntimeError("the node's rclpy context is not initialised")
        self._context = context
        self._node_handle: Any = node.handle
        self._on_rejection = on_rejection
        self._on_unlisted = on_unlisted
        self._stall_ns = int(stall_s * 1e9)
        self._closed = False
        self._hold = contextlib.ExitStack()
        self._subs: list[Any] = []
        self._guard: Any = None
        self._error: str | None = None
        try:
            for topic, qos, _ in topics:
                with node.handle:
                    self._subs.append(
                        _rclpy.Subscription(node.handle, msg_type, topic, qos.get_c_qos_profile())
                    )
            with context:
                self._guard = _rclpy.GuardCondition(context)
            # Held "in use" for the thread's life: rclpy destroys none of these under it.
            for handle in (context, node.handle, self._guard, *self._subs):
                self._hold.enter_context(handle)
            self._loop = _rclloop.Loop(
                writer,
                (context, node.handle, self._guard, *self._subs),
                context.pointer,
                node.handle.pointer,
                self._guard.pointer,
                [
                    (sub.pointer, topic, bool(static))
                    for sub, (topic, _, static) in zip(self._subs, topics, strict=True)
                ],
                int(wait_s * 1e9),
                int(take_limit),
                os.environ.get("SHMTF_TAKE_LOOP", "").lower() != "wait",
                self._stall_ns,
            )
        except BaseException:
            self._destroy()
            raise

    def start(self) -> None:
        """Start the C thread."""
        self._loop.start()

    # ------------------------------------------------------------------ health

    def stats(self) -> dict[str, Any]:
        """The loop's counters: taken, stored, malformed, unknown_publisher, ..., running, error."""
        return dict(self._loop.stats())

    @property
    def error(self) -> BaseException | None:
        """What ended the thread (as an exception, like IngestLoop's), or None."""
        text = self._loop.stats()["error"]
        return None if text is None else RuntimeError(str(text))

    @property
    def taken(self) -> int:
        """Messages taken so far."""
        return int(self._loop.stats()["taken"])

    @property
    def alive(self) -> bool:
        """Whether the thread is running."""
        return bool(self._loop.stats()["running"])

    @property
    def last_pass_ns(self) -> int:
        """CLOCK_MONOTONIC time of the thread's last pass."""
        return int(self._loop.stats()["last_pass_ns"])

    def problem(self) -> str | None:
        """Why the loop is not healthy (dead, or not come round for ``stall_s``), or None."""
        s = self._loop.stats()
        if s["error"] is not None:
            return f"the C /tf take loop stopped ({s['error']})"
        if not s["running"]:
            return "the C /tf take loop is not running"
        stalled = time.monotonic_ns() - int(s["last_pass_ns"])
        if stalled > self._stall_ns:
            return f"the C /tf take loop has not come round for {stalled / 1e9:.1f} s"
        return None

    def report_rejections(self) -> None:
        """Hand the refusals the C thread collected to ``on_rejection`` (then they are logged)."""
        rejects, unlisted = self._loop.take_rejections()
        for reason, child, parent, every, why in rejects:
            self._on_rejection(int(reason), bytes(child), bytes(parent), int(every), str(why))
        for reason, count in enumerate(unlisted):  # the ring kept one of each reason, not all
            if count and self._on_unlisted is not None:
                self._on_unlisted(reason, int(count))
            elif count:
                log.warning(
                    "%d refused transforms (reason %d) were not reported in detail", count, reason
                )

    def set_beat(self, period_s: float, watchdog_s: float) -> None:
        """Have the C thread write the heartbeat (system time) every ``period_s`` (0: never),
        while :meth:`checkin` was called within ``watchdog_s``."""
        self._loop.set_beat(int(period_s * 1e9), int(watchdog_s * 1e9))

    def checkin(self) -> None:
        """Tell the C thread that the Python timer is alive (its heartbeat's watchdog)."""
        self._loop.checkin()

    @property
    def mode(self) -> str:
        """How messages are taken: "events" (in the rmw's new-message callbacks) or "wait".

        The thread chooses as it starts: this waits up to a second for that (else "starting").
        """
        deadline = time.monotonic() + 1.0
        while (mode := str(self._loop.stats()["mode"])) == "starting" and self.alive:
            if time.monotonic() > deadline:
                break
            time.sleep(0.002)
        return mode

    def publishers(self) -> dict[bytes, str]:
        """The loop's table of publisher GIDs to node names (diagnostics, tests)."""
        return dict(self._loop.publishers())

    # ------------------------------------------------------------------ lifetime

    def close(self, timeout_s: float = 2.0) -> bool:
        """Stop the thread, join it, destroy the subscriptions; return whether it joined."""
        if self._closed:
            return True
        self._closed = True
        joined = bool(self._loop.stop(timeout_s))
        if not joined:
            log.error("the C /tf take loop did not stop within %.1f s", timeout_s)
            return False  # keep every handle alive: the thread may still use them
        with contextlib.suppress(Exception):
            self.report_rejections()
        self._destroy()
        return True

    def _destroy(self) -> None:
        self._hold.close()
        for sub in self._subs:
            sub.destroy_when_not_in_use()
        self._subs = []
        if self._guard is not None:
            self._guard.destroy_when_not_in_use()
            self._guard = None
