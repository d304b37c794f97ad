"""IngestLoop: /tf and /tf_static taken by a Python thread of their own, outside any executor.

The writer's third take path: it runs where the C take loop (:mod:`shmtf.ingest.rclloop`, in the
rmw's callbacks or on its own C thread) cannot (not built, an untested rclpy, ``raw=False``,
``SHMTF_TAKE_LOOP=python``). It came first, and is why the C loop looks as it does.

Why: rclpy's executor costs tens of microseconds of Python per wake-up (it rebuilds its wait
set from every node's entities, makes a task, runs it, and yields), and at 1000 /tf messages a
second that alone was ~55 % of a core in ``shmtf-writer``. Polling with ``take_message`` on a
timer costs a fraction of that but adds up to a period of latency. This loop keeps the wake-up
on data (no added latency) and drops the executor: a wait set on just the two subscriptions and
a guard condition (to stop it), and on every wake-up it takes what is queued on both and hands
each message to ``handle``. The executor that spins the node keeps the rest (parameter
services, the heartbeat timer, ``/clock``, the jump callback) and never wakes for ``/tf``.

How: the subscriptions are made on the node's rcl handle (``rclpy_implementation.Subscription``,
what ``Node.create_subscription`` itself calls) but not registered with the ``Node``, so no
executor collects them. They belong to the node in the ROS graph as before (same node name,
remappings and participant; ``ros2 topic info`` lists them under it), unlike a second node,
which would show in the graph and take ``__node:=`` remaps meant for the writer. The wait set,
guard condition and ``take_message`` are rclpy's own bindings, the ones its executor uses; rclpy
Jazzy has no public wait-set API. ``WaitSet.wait`` releases the GIL, so the executor thread
runs meanwhile.

Each pass takes at most ``take_limit`` messages from each subscription before it waits again
(which returns at once while data is queued), so that ``/tf_static`` is not starved by a
``/tf`` flood and :attr:`last_pass_ns` stays fresh. An exception from taking or handling one
message is logged (one line per 5 s, with a count of the others) and that message dropped;
the loop goes on. Anything else that ends the loop is kept in :attr:`error`.

Liveness: :meth:`problem` says when the thread has died or has not come round for
``stall_s`` seconds (it wakes at least every ``wait_s`` even with no traffic); the
listener's heartbeat asks it before every beat, so a stuck ingest thread shows as a stale
writer instead of being hidden by an executor that keeps beating.
"""

from __future__ import annotations

import contextlib
import logging
import threading
import time
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any

from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy

from shmtf.ingest.throttle import ReportThrottle

if TYPE_CHECKING:
    from rclpy.node import Node
    from rclpy.qos import QoSProfile

__all__ = ["IngestLoop"]

log = logging.getLogger("shmtf.ingest.loop")

#: Longest wait without traffic: how often an idle loop comes round to show it is alive.
WAIT_S = 0.1
#: The loop counts as stuck when it has not come round for this long.
STALL_S = 0.5
#: Messages taken from one subscription per pass before waiting again.
TAKE_LIMIT = 100
_ERROR_REPORT_PERIOD_S = 5.0


class IngestLoop:
    """Subscriptions on ``node`` that a thread of their own takes from, not an executor.

    Args:
        node: the node whose rcl handle owns the subscriptions (and whose context they use).
        msg_type: the message class (its type support must be imported).
        topics: ``(topic, qos, key)`` per subscription; ``key`` is passed to ``handle``.
        handle: ``handle(message, key)`` for every message taken, on the loop's thread.
        raw: take serialized bytes (``True``) or generated messages.
        name: the thread's name.

    Call :meth:`start`, and :meth:`close` to stop the thread, join it and destroy the
    subscriptions (before the node is destroyed).
    """

    path = "Python ingest thread (rclpy take)"

    def __init__(
        self,
        node: Node,
        msg_type: type[Any],
        topics: Sequence[tuple[str, QoSProfile, Any]],
        handle: Callable[[Any, Any], None],
        *,
        raw: bool,
        name: str = "shmtf-ingest",
        wait_s: float = WAIT_S,
        stall_s: float = STALL_S,
        take_limit: int = TAKE_LIMIT,
    ) -> None:
        context = node.context.handle
        if context is None:
            raise RuntimeError("the node's rclpy context is not initialised")
        self._context: Any = context
        self._msg_type = msg_type
        self._handle = handle
        self._raw = raw
        self._wait_ns = int(wait_s * 1e9)
        self._stall_ns = int(stall_s * 1e9)
        self._take_limit = int(take_limit)
        self._stopping = False
        self._closed = False
        self.error: BaseException | None = None
        self.last_pass_ns = time.monotonic_ns()
        self.taken = 0
        self._subs: list[tuple[Any, Any]] = []
        try:
            for topic, qos, key in topics:
                with node.handle:
                    sub = _rclpy.Subscription(node.handle, msg_type, topic, qos.get_c_qos_profile())
                self._subs.append((sub, key))
            with context:
                self._guard = _rclpy.GuardCondition(context)
        except BaseException:
            self._destroy()
            raise
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)

    # ------------------------------------------------------------------ the thread

    def start(self) -> None:
        """Start taking messages."""
        self._thread.start()

    def _run(self) -> None:
        try:
            with contextlib.ExitStack() as hold:  # keep every handle valid while we use it
                hold.enter_context(self._context)
                hold.enter_context(self._guard)
                for sub, _ in self._subs:
                    hold.enter_context(sub)
                wait_set = _rclpy.WaitSet(len(self._subs), 1, 0, 0, 0, 0, self._context)
                self._loop(wait_set)
        except BaseException as exc:  # kept for problem() and the writer's exit code
            if not self._stopping:
                self.error = exc
                log.error("the /tf ingest thread stopped: %s: %s", type(exc).__name__, exc)

    def _loop(self, wait_set: Any) -> None:
        subs, guard = self._subs, self._guard
        msg_type, raw, handle, limit = self._msg_type, self._raw, self._handle, self._take_limit
        throttle = ReportThrottle(_ERROR_REPORT_PERIOD_S)
        while not self._stopping:
            self.last_pass_ns = time.monotonic_ns()
            wait_set.clear_entities()
            for sub, _ in subs:
                wait_set.add_subscription(sub)
            wait_set.add_guard_condition(guard)
            wait_set.wait(self._wait_ns)
            for sub, key in subs:
                for _ in range(limit):
                    if self._stopping:
                        return
                    try:
                        taken = sub.take_message(msg_type, raw)
                        if taken is None:
                            break
                        self.taken += 1
                        handle(taken[0], key)
                    except Exception as exc:  # one message's trouble never stops the writer
                        extra = throttle.admit()
                        if extra is not None:
                            log.error(
                                "dropped a message: %s: %s%s; still running",
                                type(exc).__name__,
                                exc,
                                extra,
                            )

    # ------------------------------------------------------------------ health

    @property
    def alive(self) -> bool:
        """Whether the thread is running."""
        return self._thread.is_alive()

    def problem(self) -> str | None:
        """Why the loop is not healthy (dead, or not come round for ``stall_s``), or None."""
        if self.error is not None:
            return f"the /tf ingest thread stopped ({type(self.error).__name__}: {self.error})"
        if not self._thread.is_alive():
            return "the /tf ingest thread is not running"
        stalled = time.monotonic_ns() - self.last_pass_ns
        if stalled > self._stall_ns:
            return f"the /tf ingest thread has not come round for {stalled / 1e9:.1f} s"
        return None

    # ------------------------------------------------------------------ lifetime

    def close(self, timeout_s: float = 2.0) -> bool:
        """Stop the thread, join it, destroy the subscriptions; return whether it joined."""
        if self._closed:
            return True
        self._closed = True
        self._stopping = True
        joined = True
        if self._thread.is_alive():
            with contextlib.suppress(Exception):  # a context already shut down
                self._guard.trigger_guard_condition()
            self._thread.join(timeout_s)
            joined = not self._thread.is_alive()
            if not joined:
                log.error("the /tf ingest thread did not stop within %.1f s", timeout_s)
        self._destroy()
        return joined

    def _destroy(self) -> None:
        # destroy_when_not_in_use: if the thread is still inside a take, rclpy waits for it.
        for sub, _ in self._subs:
            sub.destroy_when_not_in_use()
        self._subs = []
        guard = getattr(self, "_guard", None)
        if guard is not None:
            guard.destroy_when_not_in_use()
