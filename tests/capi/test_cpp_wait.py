"""C and C++ lookups with a timeout sleep on the segment's notify word (shmtf.h's shmtf_wait).

shmtf::Buffer's waiting calls (canTransform, lookupTransform with a timeout) try, then sleep
on the notify word the writer bumps after each store, as Python's Buffer does: a store from
another process wakes the wait within milliseconds, and while nothing arrives the thread
sleeps (a handful of wake-ups, where a 1 ms poll would make one per millisecond).
"""

from __future__ import annotations

import subprocess
import threading
import time

import pytest
from support.clib import PROBES, ask, compile_cpp, compile_probe
from support.store import S, odd_frame, open_store_and_buffer

IDENTITY = (0.0, 0.0, 0.0, 1.0)


@pytest.fixture(scope="module")
def waiter(tmp_path_factory, clib_prefix):
    out = tmp_path_factory.mktemp("wait") / "wait"
    return compile_cpp(clib_prefix, PROBES / "wait.cpp", out, ["-DSHMTF_NO_ROS_MESSAGES"])


def _start(program, name: str, timeout_ms: int) -> subprocess.Popen[str]:
    proc = subprocess.Popen(
        [str(program), name, "map", "late", str(timeout_ms)],
        stdout=subprocess.PIPE,
        text=True,
    )
    assert proc.stdout is not None
    assert proc.stdout.readline().strip() == "ready"
    return proc


def _result(proc: subprocess.Popen[str]) -> tuple[bool, int, float, int]:
    out, _ = proc.communicate(timeout=30)
    ok, end_ns, wall_ns, switches = out.split()
    return ok == "1", int(end_ns), int(wall_ns) / 1e9, int(switches)


def test_a_waiting_cpp_lookup_returns_soon_after_a_store_from_another_process(waiter):
    with open_store_and_buffer() as (store, _buf):
        store.set_transform("map", "base", 1 * S, (1.0, 0.0, 0.0), IDENTITY)
        proc = _start(waiter, store.name, 10_000)
        time.sleep(0.5)  # the C++ program waits meanwhile
        stored_ns = time.monotonic_ns()
        store.set_transform("map", "late", 2 * S, (0.0, 1.0, 0.0), IDENTITY)
        ok, end_ns, wall_s, switches = _result(proc)
    assert ok
    assert end_ns - stored_ns < 0.1e9  # woken by the store, not by the end of a timeout
    assert 0.4 < wall_s < 5.0
    assert switches < 50, f"{switches} sleeps in {wall_s:.3f} s: the wait polls"


def test_a_cpp_wait_that_nothing_answers_sleeps_until_its_timeout(waiter):
    with open_store_and_buffer() as (store, _buf):
        store.set_transform("map", "base", 1 * S, (1.0, 0.0, 0.0), IDENTITY)
        proc = _start(waiter, store.name, 600)
        ok, _end, wall_s, switches = _result(proc)
    assert not ok
    assert 0.55 < wall_s < 3.0
    assert switches < 50, f"{switches} sleeps in {wall_s:.3f} s: the wait polls"


def test_the_c_apis_wait_for_transform_returns_when_the_transform_is_stored(tmp_path, clib_prefix):
    probe = compile_probe(clib_prefix, tmp_path / "probe_c", "c")
    with open_store_and_buffer() as (store, _buf):
        store.set_transform("map", "base", 1 * S, (1.0, 0.0, 0.0), IDENTITY)
        timer = threading.Timer(
            0.4, lambda: store.set_transform("map", "late", 2 * S, (0.0, 1.0, 0.0), IDENTITY)
        )
        timer.start()
        t0 = time.monotonic()
        try:
            rep = ask(probe, [f"attach\t{store.name}", f"wait\tmap\tlate\t0\t{10 * S}"])
        finally:
            timer.join()
        waited = time.monotonic() - t0
        gone = ask(probe, [f"attach\t{store.name}", f"wait\tmap\tnever\t0\t{S // 2}"])
    assert rep[1].ok, rep[1].fields
    assert 0.35 < waited < 5.0
    assert not gone[1].ok and gone[1].exception == "LookupException"


def test_the_c_apis_wait_gives_up_on_a_frame_left_mid_write_within_its_timeout(
    tmp_path, clib_prefix
):
    """A frame whose seq stays odd (its writer died mid-insert) is waited out for what is left of
    the caller's timeout, not for the whole SHMTF_CONTENDED_NS (500 ms) of each try: the wait
    takes as long as one for a frame that does not exist."""
    probe = compile_probe(clib_prefix, tmp_path / "probe_c", "c")

    def timed_wait(name: str, source: str) -> tuple[bool, float]:
        t0 = time.monotonic()
        rep = ask(probe, [f"attach\t{name}", f"wait\tmap\t{source}\t0\t{S // 10}"])
        return rep[1].ok, time.monotonic() - t0

    with open_store_and_buffer() as (store, _buf):
        store.set_transform("map", "odom", 1 * S, (1.0, 0.0, 0.0), IDENTITY)
        store.set_transform("odom", "base", 1 * S, (0.0, 1.0, 0.0), IDENTITY)
        found, missing_s = timed_wait(store.name, "nowhere")
        assert not found
        with odd_frame(store.name, "odom"):
            found, busy_s = timed_wait(store.name, "base")
    assert not found
    assert busy_s < missing_s + 0.25, f"{busy_s:.3f} s against {missing_s:.3f} s"
