"""A reader looking up while a writer in another process keeps writing: no torn or mixed samples.

The writer publishes a frame whose pose is a known function of its stamp (x = t, y = -t in
seconds, yaw = t rad/s), so every value a lookup returns can be checked against its own stamp.
Bounded: about 1.5 s of lookups.
"""

from __future__ import annotations

import math
import multiprocessing
import time

import numpy as np
import pytest
from conftest import S, unique_name

pytest.importorskip("shmtf.writer")

RUN_SECONDS = 1.5
RATE_HZ = 1000


def _pose(stamp_ns: int):
    t = stamp_ns / 1e9
    return (t, -t, 1.0), (0.0, 0.0, math.sin(t / 2), math.cos(t / 2))


def _writer(name, ready, stop):
    from shmtf.writer import TransformStore

    store = TransformStore.create(
        name=name, max_frames=16, ring_capacity=4096, name_capacity=64, cache_time_ns=2 * S
    )
    try:
        store.set_transform(
            "world", "odom", 0, (5.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0), static=True, authority="w"
        )
        stamp = 1 * S
        xyz, q = _pose(stamp)
        store.set_transform("odom", "base", stamp, xyz, q, static=False, authority="w")
        ready.set()
        period = 1.0 / RATE_HZ
        while not stop.is_set():
            stamp += S // RATE_HZ
            xyz, q = _pose(stamp)
            store.set_transform("odom", "base", stamp, xyz, q, static=False, authority="w")
            time.sleep(period)
    finally:
        store.close()
        store.unlink()


def test_lookups_during_concurrent_writes_are_never_torn():
    import shmtf

    ctx = multiprocessing.get_context("spawn")
    ready, stop = ctx.Event(), ctx.Event()
    name = unique_name()
    proc = ctx.Process(target=_writer, args=(name, ready, stop))
    proc.start()
    try:
        assert ready.wait(30), "writer did not start"
        buf = shmtf.Buffer(name=name, timeout=1.0)
        rng = np.random.default_rng(0)
        checked = extrapolated = 0
        deadline = time.monotonic() + RUN_SECONDS
        while time.monotonic() < deadline:
            latest = buf.lookup("world", "base", 0)
            stamps = [latest.stamp_ns, latest.stamp_ns - int(rng.integers(0, S))]
            for stamp in stamps:
                try:
                    got = buf.lookup("world", "base", int(stamp))
                except shmtf.ExtrapolationException:
                    extrapolated += 1  # pruned meanwhile: a legitimate answer
                    continue
                xyz, q = _pose(got.stamp_ns)
                np.testing.assert_allclose(
                    got.translation, (xyz[0] + 5.0, xyz[1], xyz[2]), rtol=0, atol=1e-9
                )
                r = np.asarray(got.rotation)
                if np.dot(r, q) < 0:
                    r = -r
                np.testing.assert_allclose(r, q, rtol=0, atol=1e-9)
                checked += 1
        assert checked > 100
        assert extrapolated < checked
    finally:
        stop.set()
        proc.join(timeout=30)
    assert proc.exitcode == 0
