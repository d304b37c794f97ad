"""Buffer(node, fallback=True): an in-process listener while no writer runs, then the segment."""

from __future__ import annotations

import glob
import time
import uuid

import pytest
from support.writer import S, needs_ros, wait_alive, wait_until

from shmtf.segment import segment_exists

pytestmark = [pytest.mark.slow, pytest.mark.ros, needs_ros]


def tf(parent, child, stamp_ns, xyz):
    return [parent, child, int(stamp_ns), list(xyz), [0.0, 0.0, 0.0, 1.0]]


def test_fallback_answers_from_an_in_process_listener_then_switches_to_a_writer(procs, segment):
    p = "t" + uuid.uuid4().hex[:6] + "_"
    pub = procs.role("pub", "shmtf_test_pub_fallback")
    pub.call("static", transforms=[tf(p + "base", p + "lidar", 0, (1.0, 0.0, 0.0))])

    fb = procs.role("fallback", segment)
    assert not segment_exists(segment)
    assert glob.glob(f"/dev/shm/shmtf_fallback_{fb.pid}_*") == []  # the private name is unlinked
    assert pub.call("wait_subs", topic="/tf", count=1)["count"] == 1

    def lookup(target: str, source: str, publish: bool = False) -> dict:
        if publish:
            pub.call("tf", transforms=[tf(p + "map", p + "base", 5 * S, (0.0, 2.0, 0.0))])
        return fb.call("lookup", target=target, source=source)

    r = wait_until(
        lambda: (r := lookup(p + "base", p + "lidar"))["ok"] and r, 15.0, "the static, latched"
    )
    assert r["fallback"] is True and r["translation"] == [1.0, 0.0, 0.0]
    r = wait_until(
        lambda: (r := lookup(p + "map", p + "lidar", publish=True))["ok"] and r,
        15.0,
        "the dynamic transform through the fallback",
    )
    assert r["fallback"] is True and r["translation"] == [1.0, 2.0, 0.0] and r["status"] == "alive"

    writer = procs.writer(segment)
    wait_alive(segment, writer)
    t0 = time.monotonic()
    r = wait_until(
        lambda: (
            (r := lookup(p + "map", p + "lidar", publish=True))["ok"] and not r["fallback"] and r
        ),
        20.0,
        "the switch back to the writer's segment",
    )
    switched_s = time.monotonic() - t0
    assert r["translation"] == [1.0, 2.0, 0.0] and r["status"] == "alive"
    assert switched_s < 10.0
    # the fallback's subscriptions are gone: only the writer's /tf subscription is left
    wait_until(
        lambda: pub.call("wait_subs", topic="/tf", count=0)["count"] == 1,
        10.0,
        "the fallback's subscription destroyed",
    )
    assert fb.alive() and writer.alive()
