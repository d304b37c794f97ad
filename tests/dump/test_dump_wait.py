"""``shmtf-dump --watch`` and ``echo`` wait on the segment's notify word, not on a timer.

Each test runs shmtf-dump as a real process on a real segment that this test process writes
through ``TransformStore``, as the writer does (no heartbeat thread: nothing but the test
changes the segment). The intervals and timeouts are long (:data:`LONG_S`) so that only a
wake-up on the writer's store, not a timer, can produce what a test waits for within
:data:`WITHIN_S`; an idle child's wake-ups are counted from /proc, not timed.
"""

from __future__ import annotations

import json
import os
import signal
import threading
import time
from collections.abc import Iterator
from typing import Any

import pytest
from support.children import Child, python_module
from support.dump import IDENTITY, S, clean_env, fill_robot, pinned, store, unique_name

LONG_S = 30.0  # an interval or timeout no test waits out
WITHIN_S = 10.0  # what a wake-up must produce by (a third of LONG_S)


class DumpChild(Child):
    """shmtf-dump running in the background (a ``support.children.Child``), read by line."""

    def __init__(self, *args: str) -> None:
        super().__init__(
            python_module("shmtf.tools.dump", *args),
            name="shmtf-dump",
            env=clean_env(),
            events=False,
        )

    def line(self, stream: str = "out", within: float = WITHIN_S) -> str:
        """The next line on stdout (or stderr), waiting up to ``within`` seconds for it."""
        return self.next_line(stream, within)

    def asleep(self) -> None:
        """Wait until the child's (only Python) thread sleeps: it is in its wait by then."""
        deadline = time.monotonic() + WITHIN_S
        while time.monotonic() < deadline:
            if _task_stat(self.pid, self.pid)[0] == "S":
                time.sleep(0.1)  # and still asleep a moment later: not a passing block
                if _task_stat(self.pid, self.pid)[0] == "S":
                    return
            time.sleep(0.01)
        raise AssertionError("shmtf-dump never went to sleep")

    def finish(self, within: float = WITHIN_S) -> tuple[int, str, str]:
        """Wait for the child to end by itself; its exit code and the rest of its output."""
        code = self.wait_exit(within)
        return code, self.rest("out"), self.rest("err")


@pytest.fixture
def child() -> Iterator[Any]:
    started: list[DumpChild] = []

    def start(*args: str) -> DumpChild:
        c = DumpChild(*args)
        started.append(c)
        return c

    try:
        yield start
    finally:
        for c in started:
            c.stop(signal.SIGINT, WITHIN_S)


def _task_stat(pid: int, tid: int) -> tuple[str, int]:
    """A thread's state letter and its CPU time in clock ticks (user + system)."""
    with open(f"/proc/{pid}/task/{tid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return fields[0], int(fields[11]) + int(fields[12])


def _wakeups(pid: int) -> tuple[int, int]:
    """Every thread's voluntary context switches (each sleep that ended) and CPU ticks, summed."""
    switches = ticks = 0
    for tid in os.listdir(f"/proc/{pid}/task"):
        with open(f"/proc/{pid}/task/{tid}/status") as f:
            for line in f:
                if line.startswith("voluntary_ctxt_switches:"):
                    switches += int(line.split()[1])
        ticks += _task_stat(pid, int(tid))[1]
    return switches, ticks


def _frames(doc: str | dict[str, Any]) -> set[str]:
    """The frame names of a JSON document (an error document has none)."""
    parsed = json.loads(doc) if isinstance(doc, str) else doc
    return {f["name"] for f in parsed.get("frames", [])}


# ---------------------------------------------------------------------- --watch


def test_watch_redraws_as_soon_as_a_quiet_segment_changes_not_after_its_interval(child):
    with store() as st:
        fill_robot(st)
        watch = child(*pinned(st), "--watch", "--json", "--interval", str(LONG_S))
        assert "late" not in _frames(watch.line())
        watch.asleep()
        st.set_transform("map", "late", 103 * S, (1.0, 0.0, 0.0), IDENTITY)
        second = json.loads(watch.line())  # within WITHIN_S: the interval (30 s) cannot be it
        assert "late" in {f["name"] for f in second["frames"]}
        assert second["view"] == "watch"


def test_an_idle_watch_sleeps_through_its_interval_instead_of_polling(child):
    """Over 3 s with nothing stored, the child's threads wake a handful of times at most.

    Polling the word every 50 ms would be ~60 wake-ups, every millisecond ~3000.
    """
    with store() as st:
        fill_robot(st)
        watch = child(*pinned(st), "--watch", "--interval", str(LONG_S))
        watch.line()
        watch.asleep()
        switches0, ticks0 = _wakeups(watch.proc.pid)
        time.sleep(3.0)
        switches, ticks = _wakeups(watch.proc.pid)
        assert watch.proc.poll() is None
    assert switches - switches0 <= 5, f"{switches - switches0} wake-ups in 3 s of idle watching"
    assert ticks - ticks0 <= 5, f"{ticks - ticks0} clock ticks of CPU in 3 s of idle watching"


def test_a_busy_segment_is_redrawn_once_per_interval_not_on_every_store(child):
    """A writer storing at ~200 Hz: the table follows --interval, the rates are over it."""
    with store() as st:
        fill_robot(st)
        stop = threading.Event()

        def publish() -> None:
            k = 0
            while not stop.is_set():
                k += 1
                st.set_transform(
                    "odom", "base_link", 104 * S + k * 1_000_000, (k * 1e-3, 0, 0), IDENTITY
                )
                time.sleep(0.005)

        writer = threading.Thread(target=publish)
        writer.start()
        try:
            watch = child(*pinned(st), "--watch", "--json", "--interval", "1")
            docs = [json.loads(watch.line())]
            t0 = time.monotonic()
            while time.monotonic() - t0 < 3.0:
                docs.append(json.loads(watch.line()))
        finally:
            stop.set()
            writer.join()
    # 3 s at 1 s per refresh: 4 or 5 documents; a redraw per store (or per 20 ms burst) is 100s
    assert len(docs) <= 6, f"{len(docs)} refreshes in 3 s with --interval 1"
    hz = [next(f["observed_hz"] for f in d["frames"] if f["name"] == "base_link") for d in docs[1:]]
    assert all(h is not None and h > 20 for h in hz), hz


def test_watch_shows_each_event_at_once_a_writer_stopping_its_successor_and_a_new_frame(child):
    """One event at a time on a quiet segment: each is shown at once, not an interval later."""
    import shmtf.writer as writer

    name = unique_name()
    caps = {"heartbeat_hz": 0, "max_frames": 8, "ring_capacity": 4}
    old = writer.TransformStore.create(name, **caps)
    new = None
    try:
        old.set_transform("map", "odom", 1 * S, (0.0, 0.0, 0.0), IDENTITY)
        watch = child("--segment", name, "--watch", "--json", "--interval", str(LONG_S))
        assert _frames(watch.line()) == {"map", "odom"}
        watch.asleep()
        old.close()  # stops cleanly: the segment stays, marked closed
        assert json.loads(watch.line())["segment"]["writer"]["status"] == "closed"
        watch.asleep()
        new = writer.TransformStore.create(name, **caps)  # replaces it (marked superseded)
        assert _frames(watch.line()) == set()
        watch.asleep()
        new.set_transform("map", "late", 2 * S, (0.0, 0.0, 0.0), IDENTITY)
        assert _frames(watch.line()) == {"map", "late"}
    finally:
        for st in (old, new):
            if st is not None:
                st.close()
        (new or old).unlink()


def test_watch_started_before_the_writer_shows_its_segment_once_it_is_created(child):
    """No segment, no word to sleep on: a timed retry finds it, long before the interval."""
    import shmtf.writer as writer

    name = unique_name()
    watch = child("--segment", name, "--watch", "--json", "--interval", str(LONG_S))
    first = json.loads(watch.line())
    assert first["error"]["kind"] == "not_found", first
    st = writer.TransformStore.create(name, heartbeat_hz=0, max_frames=8, ring_capacity=4)
    try:
        st.set_transform("map", "odom", 1 * S, (0.0, 0.0, 0.0), IDENTITY)
        doc = json.loads(watch.line())
        while "odom" not in _frames(doc):  # found while being filled: the store wakes it again
            doc = json.loads(watch.line())
    finally:
        st.close()
        st.unlink()


# ---------------------------------------------------------------------- echo


def test_echo_started_before_its_frame_exists_prints_it_once_another_process_stores_it(child):
    with store() as st:
        fill_robot(st)
        echo = child(*pinned(st), "echo", "map", "late", "--timeout", str(LONG_S))
        waiting = echo.line("err")
        assert "waiting for the transform from late into map" in waiting
        assert "LookupException" in waiting and f"up to {LONG_S:g} s" in waiting
        st.set_transform("odom", "late", 102 * S, (0.0, 5.0, 0.0), IDENTITY)
        code, out, err = echo.finish()  # within WITHIN_S: the timeout (30 s) cannot be it
    assert "At time 102.000000000" in out, err
    assert "- Translation: [1.000, 5.000, 0.000]" in out, out  # map->odom is (1, 0, 0) at 102 s
    assert code == 0, err


def test_echo_gives_up_with_tf2s_error_when_its_timeout_passes(child):
    with store() as st:
        fill_robot(st)
        echo = child(*pinned(st), "echo", "map", "never", "--timeout", "0.5", "--json")
        code, out, err = echo.finish()
    assert code == 8
    assert "waiting for the transform from never into map (up to 0.5 s" in err
    doc = json.loads(out)
    assert doc["transform"] is None and doc["error"]["type"] == "LookupException"


def test_echo_rate_waits_for_its_first_transform_like_tf2_echo_then_repeats(child):
    """No --timeout: tf2_echo waits until the transform is there; so does echo --rate."""
    with store() as st:
        fill_robot(st)
        echo = child(*pinned(st), "echo", "map", "late", "--rate", "20", "--count", "3", "--json")
        assert "(Ctrl-C to stop)" in echo.line("err")
        echo.asleep()
        _, ticks0 = _wakeups(echo.proc.pid)
        time.sleep(1.0)
        _, ticks = _wakeups(echo.proc.pid)
        st.set_transform("odom", "late", 102 * S, (0.0, 5.0, 0.0), IDENTITY)
        code, out, err = echo.finish()
    docs = [json.loads(line) for line in out.splitlines()]
    assert len(docs) == 3 and all(d["transform"] is not None for d in docs), out
    assert code == 0, err
    # a second of waiting: a spinning retry would be ~100 ticks (1 tick = 10 ms of CPU)
    assert ticks - ticks0 <= 10, f"{ticks - ticks0} clock ticks of CPU in 1 s of waiting"


def test_echo_rate_sleeps_between_its_lookups(child):
    with store() as st:
        fill_robot(st)
        echo = child(*pinned(st), "echo", "odom", "laser", "--rate", "4", "--count", "6", "--json")
        assert json.loads(echo.line())["transform"] is not None
        _, ticks0 = _wakeups(echo.proc.pid)
        for _ in range(4):  # a second of the schedule
            assert json.loads(echo.line())["transform"] is not None
        _, ticks = _wakeups(echo.proc.pid)
        code, _, err = echo.finish()
    assert code == 0, err
    assert ticks - ticks0 <= 10, f"{ticks - ticks0} clock ticks of CPU over 4 repeats at 4 Hz"


def test_echo_waits_for_a_writer_that_is_not_running_yet(child):
    """No segment yet: echo retries on a timer until the writer creates it, then waits on it."""
    import shmtf.writer as writer

    name = unique_name()
    echo = child("--segment", name, "echo", "map", "odom", "--timeout", str(LONG_S))
    note = echo.line("err")
    assert "waiting for the writer" in note and "shmtf-writer" in note
    st = writer.TransformStore.create(name, heartbeat_hz=0, max_frames=8, ring_capacity=4)
    try:
        time.sleep(0.5)  # the echo finds the empty segment and waits for the transform on it
        st.set_transform("map", "odom", 7 * S, (3.0, 0.0, 0.0), IDENTITY)
        code, out, err = echo.finish()
    finally:
        st.close()
        st.unlink()
    assert "At time 7.000000000" in out and "- Translation: [3.000, 0.000, 0.000]" in out, err
    assert code in (0, 4), err  # 4 once the store, which has no heartbeat, is 1 s old
