"""tf2_py BufferCore's methods on shmtf.Buffer, against numbers from real tf2 0.36.4.

tests/buffer_core_scenario.py holds the calls; tests/tf2_buffer_core_expected.json what real
tf2_py answered (its docstring says how to regenerate it). Here the same calls run on a shmtf
Buffer: with every transform set on the Buffer (local), with the dynamic ones in the shared
segment and the static ones local (one chain mixing both), and with no writer at all.
"""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np
import pytest
from rclpy.duration import Duration
from rclpy.time import Time
from shmtf.writer import TransformStore
from support.buffer_core_scenario import (
    EXPECTED,
    FIXPOINTS,
    dynamic_edges,
    queries,
    run,
    static_edges,
)
from support.store import DEFAULT_STORE, unique_name

import shmtf

FIX = json.loads(FIXPOINTS.read_text())
TF2 = json.loads(EXPECTED.read_text())
TOL = 1e-12  # tf2's arithmetic, to rounding (values are of order 1)


def assert_like_tf2(got: dict[str, Any], keys: list[str] | None = None, note: bool = False) -> None:
    """Same errors (class and message) as tf2, same stamps, floats within TOL."""
    for key in keys if keys is not None else list(TF2):
        want, have = TF2[key], got[key]
        if isinstance(want[0], str) and want[0].endswith("Exception"):
            assert have[0] == want[0], key
            if note and "does not exist" in want[1]:
                assert have[1].startswith(want[1]) and "shmtf writer is not running" in have[1]
            else:
                assert have[1] == want[1], key
        elif isinstance(want[0], list) and len(want) == 4:  # a TransformStamped
            assert np.allclose([float(v) for v in have[0]], [float(v) for v in want[0]], 0, TOL), (
                key
            )
            assert have[1:] == want[1:], key
        elif isinstance(want[0], list):
            for w, h in zip(want, have, strict=True):
                assert np.allclose([float(v) for v in h], [float(v) for v in w], 0, TOL), key
        elif isinstance(want[0], bool) and note and not want[0] and "does not exist" in want[1]:
            assert have[0] is False and have[1].startswith(want[1]), key
        else:
            assert have == want, key


def fill(buf) -> None:
    """The scenario's transforms, all set on ``buf``, without its queries (which end in clear())."""
    for m in dynamic_edges(FIX):
        buf.set_transform(m, "node")
    for m in static_edges(FIX):
        buf.set_transform_static(m, "node")


@pytest.fixture
def shared():
    """An empty shared segment (a real store) and a Buffer attached to it."""
    name = unique_name()
    store = TransformStore.create(name=name, **DEFAULT_STORE)
    buf = shmtf.Buffer(name=name, timeout=1.0, require_writer=True)
    try:
        yield store, buf
    finally:
        buf.close()
        store.close()
        store.unlink()


def test_buffer_core_calls_on_local_transforms_answer_as_real_tf2(shared):
    _store, buf = shared
    assert_like_tf2(run(buf, FIX))


def test_buffer_core_calls_on_a_chain_mixing_shared_and_local_frames_answer_as_real_tf2(shared):
    store, buf = shared
    for m in dynamic_edges(FIX):  # map -> odom: the writer's
        store.set_transform(m, "writer")
    for m in static_edges(FIX):  # odom -> base -> camera, island -> rock: this Buffer's
        buf.set_transform_static(m, "node")
    got = queries(buf)
    assert_like_tf2(got, [k for k in TF2 if not k.startswith("after clear")])
    # clear() drops local dynamic data only: the shared map -> odom still answers
    assert got["after clear dynamic"][0] != "LookupException"
    assert got["after clear static"] == TF2["after clear static"]


def test_buffer_core_calls_without_a_writer_answer_as_tf2_and_say_the_writer_is_missing():
    buf = shmtf.Buffer(name=unique_name())
    try:
        assert not buf.attached
        assert_like_tf2(run(buf, FIX), note=True)
    finally:
        buf.close()


def test_get_latest_common_time_returns_an_rclpy_time(shared):
    _store, buf = shared
    fill(buf)
    t = buf.get_latest_common_time("map", "camera@1700000000")
    assert isinstance(t, Time)
    assert t.nanoseconds == TF2["latest common time@1700000000"][1] == 1_700_000_004_000_000_000


def test_get_latest_common_time_raises_the_base_transform_exception_for_a_broken_walk(shared):
    _store, buf = shared
    fill(buf)
    with pytest.raises(shmtf.TransformException) as info:
        buf.get_latest_common_time("rock", "camera@0")
    assert type(info.value) is shmtf.TransformException  # tf2_py raises tf2.TransformException
    assert str(info.value) == TF2["latest common time disconnected"][1]


def test_can_transform_core_returns_ok_and_tf2s_message(shared):
    _store, buf = shared
    fill(buf)
    assert buf.can_transform_core("map", "camera@0", Time(nanoseconds=2 * 10**9)) == (True, "")
    ok, msg = buf.can_transform_core("map", "nowhere", Time())
    assert (ok, msg) == (False, TF2["can_transform_core unknown"][1])


def test_numpy_lookup_velocity_gives_lookup_velocity_cores_numbers(shared):
    _store, buf = shared
    fill(buf)
    key = "velocity camera odom 2500000000 200000000@0"
    lin, ang = buf.lookup_velocity("camera@0", "odom@0", 2_500_000_000, 0.2)
    assert isinstance(lin, np.ndarray) and lin.shape == ang.shape == (3,)
    assert np.allclose(lin, [float(v) for v in TF2[key][0]], 0, TOL)
    assert np.allclose(ang, [float(v) for v in TF2[key][1]], 0, TOL)
    full = buf.lookup_velocity(
        "camera@0",
        "map",
        Time(nanoseconds=2_500_000_000),
        Duration(nanoseconds=400_000_000),
        reference_frame="base@0",
        reference_point=(0.1, 0.2, 0.3),
        reference_point_frame="camera@0",
    )
    lin_w, ang_w = TF2["velocity full 1@0"]
    assert np.allclose(np.concatenate(full), [float(v) for v in [*lin_w, *ang_w]], 0, TOL)


def test_velocity_of_a_sliding_and_of_a_spinning_frame_is_their_rate(shared):
    """A sanity check of the arithmetic that does not lean on the recorded numbers."""
    store, buf = shared
    for k in range(21):
        stamp, yaw = 10**9 + k * 10**8, 0.5 * k / 10  # 2 m/s along x; 0.5 rad/s about z
        store.set_transform("map", "slider", stamp, (2.0 * k / 10, 0, 0), (0, 0, 0, 1))
        store.set_transform(
            "map", "spinner", stamp, (0, 0, 0), (0, 0, math.sin(yaw / 2), math.cos(yaw / 2))
        )
    at, interval = Time(seconds=2), Duration(seconds=0.4)
    lin, ang = buf.lookupVelocityCore("slider", "map", at, interval)
    assert np.allclose(lin, (2.0, 0.0, 0.0), atol=1e-9) and np.allclose(ang, 0.0, atol=1e-9)
    lin, ang = buf.lookupVelocityCore("spinner", "map", at, interval)
    assert np.allclose(lin, 0.0, atol=1e-9) and np.allclose(ang, (0.0, 0.0, 0.5), atol=1e-9)


def test_set_transform_returns_none_and_logs_what_tf2_refuses(shared, caplog):
    _store, buf = shared
    m = dynamic_edges(FIX)[0]
    m.child_frame_id = m.header.frame_id  # TF_SELF_TRANSFORM
    with caplog.at_level("ERROR", logger="shmtf.buffer"):
        assert buf.set_transform(m, "node") is None
    assert "TF_SELF_TRANSFORM" in caplog.text
    assert buf.frames() == []
