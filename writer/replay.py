"""``shmtf-writer --bag FILE``: the live segment filled from a recording instead of from DDS.

Statics are stored first, as a transient-local ``/tf_static`` subscriber receives them on
joining; then the dynamic messages follow at their recorded pace (``--rate``, 0: as fast as
possible), from ``--start`` seconds into the bag, again and again with ``--loop`` (each new
round clears the dynamic history, as the writer does when ROS time jumps back). The segment's
clock is the bag's receive time (simulated time), so a node with ``use_sim_time`` reads the
recording's transforms with no ROS graph for tf; ``--clock`` also publishes ``/clock`` (needs
rclpy). No DDS subscription is made.
"""

from __future__ import annotations

import argparse
import logging
import signal
import sys
import threading
import time
from collections.abc import Sequence
from typing import Any

from shmtf.bag import DEFAULT_STATIC_TOPIC, DEFAULT_TF_TOPIC, BagError, BagSource
from shmtf.errors import WriterRunningError
from shmtf.ingest.store import TransformStore
from shmtf.naming import default_segment_name

__all__ = ["main", "replay"]

log = logging.getLogger("shmtf.writer")
PROG = "shmtf-writer"
_AUTHORITY = "bag"  # shmtf.bag's DEFAULT_AUTHORITY: one recording, one publisher name
_MAX_SLEEP_S = 0.25  # the longest sleep between checks for a stop request


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=PROG, description=__doc__.split("\n\n")[0])
    p.add_argument("--bag", required=True, metavar="FILE", help="the recording to replay")
    p.add_argument("--rate", type=float, default=1.0, help="playback rate (1.0; 0: no pacing)")
    p.add_argument("--loop", action="store_true", help="start over at the end")
    p.add_argument("--start", type=float, default=0.0, metavar="S", help="skip S seconds")
    p.add_argument("--segment", default=None, help="segment name (default: as the writer's)")
    p.add_argument("--clock", action="store_true", help="also publish /clock (needs rclpy)")
    p.add_argument("--tf-topic", default=DEFAULT_TF_TOPIC)
    p.add_argument("--static-topic", default=DEFAULT_STATIC_TOPIC)
    return p


class _ClockPublisher:
    """``/clock`` from the bag's time, on a node of its own (only with ``--clock``)."""

    def __init__(self) -> None:
        import rclpy
        from rclpy.utilities import try_shutdown
        from rosgraph_msgs.msg import Clock

        rclpy.init()
        self._shutdown = try_shutdown
        self._msg = Clock
        self.node = rclpy.create_node("shmtf_bag_clock")
        self.pub = self.node.create_publisher(Clock, "/clock", 10)

    def publish(self, ns: int) -> None:
        msg = self._msg()
        msg.clock.sec, msg.clock.nanosec = divmod(ns, 1_000_000_000)
        self.pub.publish(msg)

    def close(self) -> None:
        self.node.destroy_node()
        self._shutdown()


def replay(
    store: TransformStore,
    src: BagSource,
    *,
    rate: float = 1.0,
    loop: bool = False,
    start_s: float = 0.0,
    stop: threading.Event | None = None,
    clock: Any = None,
) -> int:
    """Replay ``src`` into ``store``; return the rounds played. Stops early when ``stop`` is set."""
    stop = stop or threading.Event()
    rounds = 0
    while not stop.is_set():
        first: int | None = None
        began = time.monotonic()
        for rec in src.records(statics_first=True):
            if stop.is_set():
                break
            if rec.cdr is None:
                continue
            if rec.static:  # all statics come first, at once
                if rounds == 0:
                    store.ingest_cdr(rec.cdr, static=True, authority=_AUTHORITY)
                continue
            if first is None:
                first = rec.bag_time_ns + int(start_s * 1e9)
            if rec.bag_time_ns < first:
                continue
            if rate > 0:
                due = began + (rec.bag_time_ns - first) / 1e9 / rate
                while not stop.is_set() and (left := due - time.monotonic()) > 0:
                    stop.wait(min(left, _MAX_SLEEP_S))
            store.set_clock(rec.bag_time_ns, sim=True)
            if clock is not None:
                clock.publish(rec.bag_time_ns)
            store.ingest_cdr(rec.cdr, static=False, authority=_AUTHORITY)
        rounds += 1
        if src.read_error:
            log.error("%s: %s", src.path, src.read_error)
        if not loop:
            break
        store.clear()  # time jumps back to the bag's start: tf2 drops the dynamic history
    return rounds


def main(argv: Sequence[str]) -> int:
    """``shmtf-writer --bag FILE [--rate R] [--loop] [--start S] [--clock]``; the exit code."""
    args = _parser().parse_args(list(argv))
    logging.basicConfig(level=logging.INFO, format=f"{PROG}: %(message)s")
    name = args.segment or default_segment_name()
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    try:
        with BagSource.open(
            args.bag, tf_topic=args.tf_topic, static_topic=args.static_topic
        ) as src:
            try:
                store = TransformStore.create(name)
            except WriterRunningError as exc:
                sys.stderr.write(f"{PROG}: {exc}\n")
                return 3
            clock = _ClockPublisher() if args.clock else None
            sys.stderr.write(
                f"{PROG}: replaying bag {args.bag} into segment {name} at rate {args.rate:g}"
                f"{', looping' if args.loop else ''}, from {args.start:g} s; clock: the bag's "
                f"(simulated time){', published on /clock' if clock else ', /clock not published'}"
                "; no DDS subscription\n"
            )
            try:
                replay(
                    store,
                    src,
                    rate=args.rate,
                    loop=args.loop,
                    start_s=args.start,
                    stop=stop,
                    clock=clock,
                )
            finally:
                counters = store.counters()
                store.close()
                if clock is not None:
                    clock.close()
            sys.stderr.write(
                f"{PROG}: replay done: segment {name} marked closed after "
                f"{counters['messages']} messages, {counters['stored']} transforms stored\n"
            )
    except BagError as exc:
        sys.stderr.write(f"{PROG}: {exc}\n")
        return 2
    return 0
