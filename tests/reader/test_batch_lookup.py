"""Batch lookups give, bit for bit, what one lookup per stamp gives, and fail as it fails.

``lookup_many`` and per-point ``transform_points`` walk the chain once per batch and run
tf2's arithmetic over blocks of stamps (``shmtf/core/batch.c``), falling back to one walk per
stamp when the chain's shape could change inside the batch. Either way each row must equal
``Buffer.lookup`` at that stamp exactly: same samples, same operations, same rounding.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from support.store import S, open_store_and_buffer

MS = 1_000_000


def axis_angle(axis: tuple[float, float, float], angle: float) -> tuple[float, float, float, float]:
    n = math.sqrt(sum(a * a for a in axis))
    s = math.sin(angle / 2) / n
    return (axis[0] * s, axis[1] * s, axis[2] * s, math.cos(angle / 2))


def per_stamp(buf, target: str, source: str, stamps: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """One scalar lookup per stamp: the definition a batch must match."""
    out_t = np.empty((len(stamps), 3))
    out_q = np.empty((len(stamps), 4))
    for i, stamp in enumerate(stamps):
        x = buf.lookup(target, source, int(stamp))
        out_t[i] = x.translation
        out_q[i] = x.rotation
    return out_t, out_q


def first_failure(buf, target: str, source: str, stamps: np.ndarray) -> type[Exception] | None:
    for stamp in stamps:
        try:
            buf.lookup(target, source, int(stamp))
        except Exception as exc:  # the type is what is compared
            return type(exc)
    return None


def batched(buf, target: str, source: str, stamps: np.ndarray) -> bool:
    """Whether the batch kernel answered (True) or the per-stamp walk (False)."""
    out_t = np.empty((len(stamps), 3))
    out_q = np.empty((len(stamps), 4))
    return buf._call(lambda r: r.lookup_many(target, source, stamps, out_t, out_q))


def assert_batch_matches(
    buf, target: str, source: str, stamps: np.ndarray, *, kernel: bool | None = True
) -> None:
    """Rows equal scalar lookups exactly; ``kernel`` says which path must have answered."""
    stamps = np.asarray(stamps, dtype=np.int64)
    failure = first_failure(buf, target, source, stamps)
    if failure is not None:
        with pytest.raises(failure):
            buf.lookup_many(target, source, stamps)
        return
    if kernel is not None:
        assert batched(buf, target, source, stamps) is kernel
    exp_t, exp_q = per_stamp(buf, target, source, stamps)
    got_t, got_q = buf.lookup_many(target, source, stamps)
    np.testing.assert_array_equal(got_t, exp_t)
    np.testing.assert_array_equal(got_q, exp_q)
    points = np.random.default_rng(len(stamps)).normal(size=(len(stamps), 3))
    got_p = buf.transform_points(points, target, source, stamps)
    for i, stamp in enumerate(stamps):
        one = buf.transform_points(points[i : i + 1], target, source, int(stamp))
        np.testing.assert_array_equal(got_p[i], one[0])


def robot(store, *, rate_hz: int = 100, seconds: float = 2.0, spin: float = 0.3) -> list[int]:
    """map -> odom -> base (dynamic, at rate_hz) -> laser (static) and -> cam -> optical (static).

    ``spin`` is the yaw change of ``base`` per sample (rad): above 1 rad the slerp between two
    samples is wide enough to leave the series sine for libm's. The camera's optical frame
    sits at 120 degrees, where tf2's matrix-to-quaternion takes its non-positive-trace branch.
    """
    period = S // rate_hz
    stamps = [S + i * period for i in range(int(seconds * rate_hz) + 1)]
    for i, t in enumerate(stamps):
        store.set_transform(
            "map", "odom", t + 3 * MS, (0.01 * i, 0.0, 0.0), axis_angle((0, 0, 1), 0.001 * i)
        )
        store.set_transform(
            "odom", "base", t, (0.1 * i, 0.02 * i, 0.0), axis_angle((0.1, 0.2, 1.0), spin * i)
        )
    store.set_transform(
        "base", "laser", 0, (0.2, 0.0, 0.3), axis_angle((1, 0, 0), 0.1), static=True
    )
    store.set_transform("base", "cam", 0, (0.3, 0.1, 0.5), axis_angle((0, 1, 0), 0.2), static=True)
    store.set_transform("cam", "optical", 0, (0.0, 0.0, 0.0), (-0.5, 0.5, -0.5, 0.5), static=True)
    return stamps


PAIRS = [
    ("map", "laser"),  # source side only, ending at the root
    ("map", "optical"),  # through a 120 degree static leg
    ("laser", "map"),  # target side only
    ("laser", "optical"),  # both sides, meeting at base
    ("odom", "laser"),  # target is an ancestor: tf2's TargetParentOfSource ending
    ("optical", "base"),  # source is an ancestor: SourceParentOfTarget
]


@pytest.mark.parametrize(("target", "source"), PAIRS)
@pytest.mark.parametrize("spin", [0.01, 1.5])
def test_a_sorted_sweep_equals_one_lookup_per_stamp(target: str, source: str, spin: float) -> None:
    with open_store_and_buffer() as (store, buf):
        robot(store, spin=spin)
        sweep = np.linspace(1 * S + 500 * MS, 1 * S + 600 * MS, 1000, endpoint=False).astype(
            np.int64
        )
        assert_batch_matches(buf, target, source, sweep)


@pytest.mark.parametrize(("target", "source"), PAIRS)
def test_unsorted_stamps_over_the_whole_window_equal_one_lookup_per_stamp(
    target: str, source: str
) -> None:
    with open_store_and_buffer() as (store, buf):
        stamps = robot(store)
        lo, hi = stamps[0] + 3 * MS, stamps[-1]  # the window both dynamic frames answer
        rnd = np.random.default_rng(5).integers(lo, hi + 1, 777, dtype=np.int64)
        # sample stamps exactly, and the window's two ends, which tf2 answers without interpolating
        rnd[::7] = np.array(stamps[1:-1])[np.arange(len(rnd[::7])) % (len(stamps) - 2)] + 3 * MS
        rnd[:2] = (lo, hi)
        assert_batch_matches(buf, target, source, rnd)


@pytest.mark.parametrize("spin", [0.01, 1.5])
def test_fewer_stamps_than_samples_equal_one_lookup_per_stamp(spin: float) -> None:
    # with fewer stamps than samples the plan leaves the slerp constants to the first stamp
    # that lands in each bracket
    with open_store_and_buffer() as (store, buf):
        stamps = robot(store, spin=spin)
        rnd = np.random.default_rng(11).integers(stamps[0] + 3 * MS, stamps[-1], 60, dtype=np.int64)
        assert_batch_matches(buf, "map", "optical", rnd)
        assert_batch_matches(buf, "map", "optical", np.sort(rnd))


@pytest.mark.parametrize("count", [2000, 40])
def test_quaternions_that_flip_sign_between_samples_equal_one_lookup_per_stamp(count: int) -> None:
    # q and -q are one rotation; tf2's slerp then takes the short arc with a negative sign.
    # 2000 stamps: constants planned up front; 40: made when a bracket is first used.
    with open_store_and_buffer() as (store, buf):
        times = [S + i * 10 * MS for i in range(200)]
        for i, t in enumerate(times):
            q = axis_angle((0.2, -0.5, 1.0), 0.05 * i)
            if i % 2:
                q = (-q[0], -q[1], -q[2], -q[3])
            store.set_transform("a", "b", t, (0.01 * i, 0.0, 0.0), q)
        rnd = np.random.default_rng(4).integers(times[0], times[-1] + 1, count, dtype=np.int64)
        assert_batch_matches(buf, "a", "b", rnd)
        assert_batch_matches(buf, "a", "b", np.sort(rnd))


def test_unevenly_spaced_samples_equal_one_lookup_per_stamp() -> None:
    # unsorted stamps are first guessed as if the samples were evenly spaced: bursts and gaps
    # make the guess wrong by one, by a few, and by far
    with open_store_and_buffer() as (store, buf):
        t, times = S, []
        gaps = [1 * MS] * 60 + [400 * MS] + [3 * MS] * 30 + [50 * MS] * 4 + [1 * MS] * 60
        for i, gap in enumerate(gaps):
            times.append(t)
            store.set_transform("a", "b", t, (0.1 * i, 0.0, 0.0), axis_angle((0, 0, 1), 0.02 * i))
            t += gap
        rnd = np.random.default_rng(3).integers(times[0], times[-1] + 1, 2000, dtype=np.int64)
        rnd[::9] = np.array(times)[np.arange(len(rnd[::9])) % len(times)]
        assert_batch_matches(buf, "a", "b", rnd)


def test_a_ring_that_has_wrapped_equals_one_lookup_per_stamp() -> None:
    # 150 samples through a ring of 64: the kept samples run to the ring's end and on from its start
    with open_store_and_buffer(ring_capacity=64) as (store, buf):
        times = [S + i * 10 * MS for i in range(150)]
        for i, t in enumerate(times):
            store.set_transform("a", "b", t, (0.1 * i, 0.0, 0.0), axis_angle((0, 0, 1), 0.02 * i))
        kept = times[-64:]
        rnd = np.random.default_rng(8).integers(kept[0], kept[-1] + 1, 500, dtype=np.int64)
        assert_batch_matches(buf, "a", "b", rnd)
        assert_batch_matches(buf, "a", "b", np.sort(rnd))


def test_a_span_of_over_52_days_is_looked_up_per_stamp() -> None:
    # the kernel converts stamp differences to double exactly only below 2^52 ns
    day = 86_400 * S
    with open_store_and_buffer(cache_time_ns=100 * day) as (store, buf):
        for i, t in enumerate((S, S + 30 * day, S + 60 * day)):
            store.set_transform("a", "b", t, (1.0 * i, 0.0, 0.0), axis_angle((0, 0, 1), 0.1 * i))
        stamps = np.linspace(S, S + 60 * day, 50).astype(np.int64)
        assert_batch_matches(buf, "a", "b", stamps, kernel=False)
        assert_batch_matches(buf, "a", "b", stamps[stamps >= S + 30 * day])


def test_stamps_at_the_oldest_and_newest_sample_are_taken_as_they_are() -> None:
    with open_store_and_buffer() as (store, buf):
        stamps = robot(store)
        odom = [t + 3 * MS for t in stamps]
        ends = np.array([odom[0]] * 5 + [odom[-1]] * 5 + odom[:20], dtype=np.int64)
        assert_batch_matches(buf, "map", "odom", ends)
        # odom is also the target of a chain that starts below it: tf2 does not need odom's
        # own sample there, so stamps outside odom's cache still answer (per stamp, here)
        base_ends = np.array([stamps[0]] * 5 + [stamps[-1]] * 5 + stamps[:20], dtype=np.int64)
        assert_batch_matches(buf, "odom", "base", base_ends, kernel=False)


def test_a_batch_across_a_reparented_frame_equals_one_lookup_per_stamp() -> None:
    with open_store_and_buffer() as (store, buf):
        for i in range(100):
            parent = "map" if i < 50 else "odom"
            store.set_transform(
                parent, "base", S + i * 10 * MS, (0.1 * i, 0, 0), axis_angle((0, 0, 1), 0.01 * i)
            )
        store.set_transform(
            "map", "odom", 0, (1.0, 2.0, 0.0), axis_angle((0, 0, 1), 0.5), static=True
        )
        sweep = np.arange(S, S + 990 * MS, 3 * MS, dtype=np.int64)
        assert_batch_matches(buf, "map", "base", sweep, kernel=False)
        assert_batch_matches(buf, "map", "base", sweep[sweep > S + 500 * MS])  # one parent again


def test_a_batch_fails_like_its_first_failing_stamp() -> None:
    with open_store_and_buffer() as (store, buf):
        stamps = robot(store)
        past = np.arange(stamps[0] - 50 * MS, stamps[0] + 50 * MS, MS, dtype=np.int64)
        future = np.arange(stamps[-1] - 50 * MS, stamps[-1] + 50 * MS, MS, dtype=np.int64)
        assert_batch_matches(buf, "map", "laser", past)
        assert_batch_matches(buf, "map", "laser", future[::-1].copy())
        inside = np.arange(stamps[10], stamps[30], MS, dtype=np.int64)
        inside[len(inside) // 2] = stamps[-1] + S  # one stamp in the future, mid-batch
        assert_batch_matches(buf, "map", "laser", inside)


def test_a_batch_with_time_zero_stamps_equals_one_lookup_per_stamp() -> None:
    with open_store_and_buffer() as (store, buf):
        stamps = robot(store)
        mixed = np.array([0, stamps[10], 0, stamps[20] + 1] * 4, dtype=np.int64)
        assert_batch_matches(buf, "map", "laser", mixed, kernel=False)


@given(
    spins=st.lists(st.floats(-3.0, 3.0), min_size=2, max_size=12),
    gaps_ms=st.lists(st.integers(1, 40), min_size=1, max_size=11),
    picks=st.lists(st.floats(0.0, 1.0), min_size=8, max_size=80),
    sort=st.booleans(),
)
def test_random_rings_and_stamps_batch_equals_one_lookup_per_stamp(
    spins, gaps_ms, picks, sort
) -> None:
    with open_store_and_buffer() as (store, buf):
        t = S
        times = []
        for i, angle in enumerate(spins):
            times.append(t)
            store.set_transform(
                "a", "b", t, (0.1 * i, -0.2 * i, 0.05), axis_angle((0.3, -0.4, 1.0), angle)
            )
            store.set_transform(
                "b", "c", t + MS // 2, (0.01, 0.02 * i, 0.0), axis_angle((1.0, 0.0, 0.2), -angle)
            )
            t += gaps_ms[i % len(gaps_ms)] * MS
        lo, hi = times[0] + MS // 2, times[-1]
        stamps = np.array([lo + int(p * (hi - lo)) for p in picks], dtype=np.int64)
        if sort:
            stamps.sort()
        assert_batch_matches(buf, "a", "c", stamps, kernel=None)
        assert_batch_matches(buf, "c", "a", stamps, kernel=None)
