"""StoreListener: shmtf's TransformListener, feeding a TransformStore from /tf and /tf_static.

Used twice: by the writer node (``shmtf-writer``), which feeds the shared
segment, and by a Buffer's in-process fallback (``reader/fallback.py``), which
feeds a private one while no writer runs. Both therefore subscribe with
exactly tf2_ros TransformListener's QoS and apply the same time rules:

* ``/tf``: depth 100, reliable, volatile; ``/tf_static``: depth 100, reliable,
  transient local, so static transforms published before we started (by any
  number of static broadcasters) still arrive;
* the fast path takes the serialized CDR bytes (``raw=True``) and lets the C
  core parse them straight into the segment; ``raw=False`` takes generated
  messages instead (a checked fallback: both must give the same segment);
* a steady-clock timer (so that it keeps beating while sim time is paused)
  publishes the node's ROS time into the header with ``set_clock``, which is
  also the heartbeat readers judge the writer's health by;
* ROS time jumping back by more than a second clears the dynamic history, as
  tf2_ros does; the jump is caught by an rclpy clock jump callback the moment
  ``/clock`` jumps, and by comparing successive timer readings otherwise.

How the messages are taken (docs/writer.md, "How messages are taken"; docs/design.md, "The
take paths"):

* ``thread=False`` (the fallback's): ordinary subscriptions on the node, whose
  executor runs a callback per wake-up; each callback also takes what is
  already queued on its subscription;
* ``thread=True`` (the writer's): subscriptions that no executor sees, taken outside the
  executor by the first of these that can run:

  1. the C take loop (:class:`~shmtf.ingest.rclloop.CTakeLoop`, with ``raw=True``), by
     default in the rmw's new-message callbacks, on the middleware's own receive thread, with
     a C supervisor thread that takes nothing;
  2. the same C take loop's own thread waiting on the subscriptions (``SHMTF_TAKE_LOOP=wait``,
     or an rmw without those callbacks);
  3. a Python thread (:class:`~shmtf.ingest.loop.IngestLoop`) waiting with rclpy's wait-set
     bindings, where the C loop cannot run (:func:`~shmtf.ingest.rclloop.unavailable` says
     why: not built, an untested rclpy, ``SHMTF_TAKE_LOOP=python``) or with ``raw=False``.

  The executor keeps the timer, ``/clock``, the jump callback and the parameter services,
  and never wakes per message. The heartbeat then also stands for the take path: a tick
  skips the beat while it is dead or has not come round for half a second, so readers see
  the writer stale (on system time the C loop writes the beat itself, watched by the tick).

Either way every store call goes through :class:`TransformStore`, which
serialises them with its lock (one writer at a time for the seqlocks, whatever
thread calls).

rclpy and tf2_msgs are imported when this module is, so only ROS-side code
imports it.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from rclpy.clock import Clock, ClockChange, JumpThreshold, TimeJump
from rclpy.clock_type import ClockType
from rclpy.duration import Duration
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from shmtf.errors import RosDependencyError
from shmtf.ingest.clock import DEFAULT_JUMP_THRESHOLD_NS, BackwardJumpDetector
from shmtf.ingest.loop import IngestLoop
from shmtf.ingest.rclloop import CTakeLoop, unavailable
from shmtf.ingest.store import DEFAULT_HEARTBEAT_HZ
from shmtf.ingest.throttle import ReportThrottle

if TYPE_CHECKING:
    from rclpy.node import Node

    from shmtf.ingest.store import TransformStore

__all__ = [
    "AUTHORITY",
    "DEFAULT_HEARTBEAT_HZ",
    "StoreListener",
    "load_tfmessage",
    "tf_qos",
    "tf_static_qos",
]

log = logging.getLogger("shmtf.ingest.listener")

#: Messages one callback takes from its subscription's queue beyond the one it was called with.
_DRAIN_LIMIT = 256

#: The authority tf2_ros's C++ TransformListener records (DDS does not tell who published).
AUTHORITY = "Authority undetectable"

#: Seconds between log lines saying the heartbeat is withheld because ingest is unhealthy.
_WITHHELD_REPORT_PERIOD_S = 5.0

#: The Python timer's period while the C take loop writes the heartbeat itself (system time): it
#: still logs refusals, notices backward jumps of the system clock and checks in with the loop.
_SLOW_TICK_S = 1.0

#: How long the C loop keeps beating after the Python timer last checked in: a hung executor
#: shows as a stale writer after this.
_WATCHDOG_S = 3.0


def tf_qos() -> QoSProfile:
    """tf2_ros's ``DynamicListenerQoS``: keep last 100, reliable, volatile."""
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=100,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.VOLATILE,
    )


def tf_static_qos() -> QoSProfile:
    """tf2_ros's ``StaticListenerQoS``: keep last 100, reliable, transient local (latched)."""
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=100,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL,
    )


def load_tfmessage() -> type[Any]:
    """Import ``tf2_msgs.msg.TFMessage`` and its type support, or say how to get it.

    On a sourced ROS 2 install the system tf2_msgs is found; in the project's
    venv, ``tools/dev/bootstrap.sh`` builds ours (no wheel provides it).

    Raises:
        RosDependencyError: tf2_msgs is missing or its C type support does not load.
    """
    try:
        from tf2_msgs.msg import TFMessage  # type: ignore[import-untyped]

        TFMessage.__class__.__import_type_support__()
    except (ImportError, AttributeError, OSError) as exc:
        raise RosDependencyError(
            f"cannot import tf2_msgs.msg.TFMessage ({exc}): no ROS wheel provides tf2_msgs; "
            "run tools/dev/bootstrap.sh to build it into the venv, or source a ROS 2 install"
        ) from exc
    return TFMessage  # type: ignore[no-any-return]


class StoreListener:
    """Subscribe to /tf and /tf_static on ``node`` and write what arrives into ``store``.

    Args:
        node: the rclpy node that owns the subscriptions and timer (it must be spun).
        store: where transforms go; the listener does not own it (``close`` leaves it open).
        raw: take serialized bytes and parse them in C (fast), or generated messages.
        thread: take /tf and /tf_static on a thread of their own instead of in the node's
            executor (see the module docstring); ``close`` joins it.
        heartbeat_hz: rate at which the node's ROS time is written into the header.
        authority: recorded as each sample's publisher (the "broadcaster" of allFramesAsYAML).
        jump_threshold_ns: clear the dynamic history when ROS time jumps back by more.
        on_beat: called by every tick that found the ingest healthy and beat (or checked in
            with the C loop's beat): the writer's systemd watchdog keep-alive hangs off it.
        slow_tick_s: the tick's period while the C take loop beats (at most 1 s).
    """

    def __init__(
        self,
        node: Node,
        store: TransformStore,
        *,
        raw: bool = True,
        thread: bool = False,
        heartbeat_hz: float = DEFAULT_HEARTBEAT_HZ,
        authority: str = AUTHORITY,
        jump_threshold_ns: int = DEFAULT_JUMP_THRESHOLD_NS,
        on_beat: Callable[[], None] | None = None,
        slow_tick_s: float = _SLOW_TICK_S,
    ) -> None:
        if heartbeat_hz <= 0:
            raise ValueError(f"heartbeat_hz must be positive, got {heartbeat_hz}")
        tf_message = load_tfmessage()
        self.node = node
        self.store = store
        self.raw = raw
        self.authority = authority
        self._clock = node.get_clock()
        self._detector = BackwardJumpDetector(jump_threshold_ns)
        self._closed = False
        self._can_drain = True
        self._withheld_report = ReportThrottle(_WITHHELD_REPORT_PERIOD_S)
        self._subs: list[Any] = []
        self.ingest: IngestLoop | CTakeLoop | None = None
        #: Why the C take loop does not run (None when it does, or without a thread).
        self.c_loop_unavailable: str | None = None
        if thread and raw:
            self.c_loop_unavailable = unavailable()
        if thread and raw and self.c_loop_unavailable is None:
            self.ingest = CTakeLoop(
                node,
                tf_message,
                [("/tf", tf_qos(), False), ("/tf_static", tf_static_qos(), True)],
                store.core_writer,
                store.report_refusal,
                on_unlisted=store.report_unlisted,
            )
        elif thread:
            self.ingest = IngestLoop(
                node,
                tf_message,
                [("/tf", tf_qos(), False), ("/tf_static", tf_static_qos(), True)],
                self._on_taken,
                raw=raw,
            )
        else:
            on_tf, on_static = (
                (self._on_tf_raw, self._on_static_raw)
                if raw
                else (self._on_tf_typed, self._on_static_typed)
            )
            self._subs = [
                node.create_subscription(tf_message, "/tf", on_tf, tf_qos(), raw=raw),
                node.create_subscription(
                    tf_message, "/tf_static", on_static, tf_static_qos(), raw=raw
                ),
            ]
        self._heartbeat_hz = heartbeat_hz
        self._on_beat = on_beat
        self._slow_tick_s = min(slow_tick_s, _SLOW_TICK_S)
        #: Whether the C take loop writes the heartbeat (system time), not this node's timer.
        self.c_beats = False
        try:
            self._timer = self._make_timer(1.0 / heartbeat_hz)
            self._jump_handle = self._clock.create_jump_callback(
                JumpThreshold(
                    min_forward=None,
                    min_backward=Duration(nanoseconds=-int(jump_threshold_ns)),
                    on_clock_change=True,
                ),
                post_callback=self._on_jump,
            )
        except BaseException:
            if self.ingest is not None:  # its subscriptions are not the node's to destroy
                self.ingest.close()
            raise
        if self.ingest is not None:
            self.ingest.start()
        self.tick()

    # ------------------------------------------------------------------ ingest

    def _on_taken(self, msg: Any, static: bool) -> None:
        """The ingest thread's handler: one message, raw bytes or generated."""
        if self.raw:
            self.store.ingest_cdr(msg, static=static, authority=self.authority)
        else:
            self.store.set_transforms(msg.transforms, self.authority, static=static)

    # A callback already taken by another executor thread may run just after close() (and the
    # store's): that one message is dropped, quietly. Any other error propagates.
    #
    # rclpy's executor takes one message per wake-up, and a wake-up costs far more than storing
    # a message. Under a /tf flood the subscription's queue (depth 100) then fills and stays
    # full, and every transform waits behind a hundred others: latency of queue depth / rate.
    # So each callback also takes what is already queued on its subscription, up to
    # _DRAIN_LIMIT messages (so that the heartbeat timer still gets its turn).

    def _on_tf_raw(self, data: bytes) -> None:
        self._ingest(data, static=False)
        self._drain(0, static=False)

    def _on_static_raw(self, data: bytes) -> None:
        self._ingest(data, static=True)
        self._drain(1, static=True)

    def _on_tf_typed(self, msg: Any) -> None:
        self._ingest(msg, static=False)
        self._drain(0, static=False)

    def _on_static_typed(self, msg: Any) -> None:
        self._ingest(msg, static=True)
        self._drain(1, static=True)

    def _ingest(self, msg: Any, *, static: bool) -> None:
        try:
            if self.raw:
                self.store.ingest_cdr(msg, static=static, authority=self.authority)
            else:
                self.store.set_transforms(msg.transforms, self.authority, static=static)
        except ValueError:
            if not self._closed:
                raise

    def _drain(self, which: int, *, static: bool) -> None:
        if not self._can_drain or which >= len(self._subs):
            return
        sub = self._subs[which]
        for _ in range(_DRAIN_LIMIT):
            if self._closed:
                return
            try:
                with sub.handle:
                    taken = sub.handle.take_message(sub.msg_type, sub.raw)
            except AttributeError:  # an rclpy without this internal API: one per wake-up
                self._can_drain = False
                return
            except Exception:
                return
            if taken is None:
                return
            self._ingest(taken[0], static=static)

    # ------------------------------------------------------------------ time

    def now_ns(self) -> tuple[int, bool]:
        """The node's ROS time in nanoseconds, and whether it is simulated (``/clock``)."""
        ros_active = bool(getattr(self._clock, "ros_time_is_active", False))
        return int(self._clock.now().nanoseconds), ros_active

    def ingest_problem(self) -> str | None:
        """Why the ingest thread is unhealthy (dead, or stuck), or None (also without one)."""
        return None if self.ingest is None else self.ingest.problem()

    def _make_timer(self, period_s: float) -> Any:
        # A steady timer: a node timer would run on ROS time and stop while a simulation is
        # paused.
        return self.node.create_timer(
            period_s, self.tick, clock=Clock(clock_type=ClockType.STEADY_TIME)
        )

    def _choose_beater(self, sim: bool) -> None:
        """Let the C take loop write the heartbeat with system time, or take it back for /clock.

        With system time the C thread beats at ``heartbeat_hz`` and this node's timer only
        needs to come round every :data:`_SLOW_TICK_S` (so the executor no longer wakes at the
        heartbeat's rate); simulated time is known only here, so then the timer beats.
        """
        c_beats = isinstance(self.ingest, CTakeLoop) and not sim
        if c_beats == self.c_beats:
            return
        assert isinstance(self.ingest, CTakeLoop)
        self.c_beats = c_beats
        self.ingest.set_beat(1.0 / self._heartbeat_hz if c_beats else 0.0, _WATCHDOG_S)
        self.node.destroy_timer(self._timer)
        self._timer = self._make_timer(self._slow_tick_s if c_beats else 1.0 / self._heartbeat_hz)

    def tick(self) -> None:
        """Write the node's ROS time and a heartbeat into the header; notice backward jumps.

        With an ingest thread, no heartbeat is written while :meth:`ingest_problem` reports one
        (logged every 5 s), so that readers see the writer stale. With the C take loop on system
        time, the loop writes the heartbeat and this tick checks in with it instead.
        """
        if self._closed:
            return
        if isinstance(self.ingest, CTakeLoop):
            self.ingest.report_rejections()
        self.store.periodic_reports()
        problem = self.ingest_problem()
        if problem is not None:
            if self._withheld_report.admit() is not None:
                log.error("%s: heartbeat withheld, readers will see this writer stale", problem)
            return
        now, sim = self.now_ns()
        jump = self._detector.observe(now)
        try:
            if jump is not None:
                self._clear(jump.describe())
            self._choose_beater(sim)
            if self.c_beats:
                assert isinstance(self.ingest, CTakeLoop)
                self.ingest.checkin()
            else:
                self.store.set_clock(now, sim=sim)
        except ValueError:
            if not self._closed:
                raise
            return
        if self._on_beat is not None:
            self._on_beat()

    def _on_jump(self, jump: TimeJump) -> None:
        """rclpy's clock jump callback: runs inside the /clock callback that moved time."""
        if self._closed:
            return
        if jump.clock_change in (ClockChange.ROS_TIME_ACTIVATED, ClockChange.ROS_TIME_DEACTIVATED):
            what = (
                "activated"
                if jump.clock_change == ClockChange.ROS_TIME_ACTIVATED
                else "deactivated"
            )
            self._clear(f"simulated time (use_sim_time) was {what}")
            self._choose_beater(jump.clock_change == ClockChange.ROS_TIME_ACTIVATED)
        elif -jump.delta.nanoseconds > self._detector.threshold_ns:
            self._clear(f"ROS time jumped back by {-jump.delta.nanoseconds / 1e9:.3f} s")
        else:
            return
        self._detector.reset()  # handled: the next tick must not count it again

    def _clear(self, why: str) -> None:
        self.store.clear()
        log.warning(
            "%s: cleared the dynamic transform history, as tf2_ros does (static transforms kept)",
            why,
        )

    # ------------------------------------------------------------------ lifetime

    def close(self) -> None:
        """Stop and join the ingest thread (if any), destroy the subscriptions, timer and jump
        callback; the store stays open."""
        if self._closed:
            return
        self._closed = True
        if self.ingest is not None:
            self.ingest.close()
        self._jump_handle.unregister()
        self.node.destroy_timer(self._timer)
        for sub in self._subs:
            self.node.destroy_subscription(sub)
        self._subs = []
