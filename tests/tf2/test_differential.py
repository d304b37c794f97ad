"""Differential test: random operation sequences applied to shmtf and to the tf2 reference model.

The reference (tools/tf2check/reference.py) follows tf2 0.36.4's source; tools/tf2check holds it and
shmtf to a real build of tf2 as well. Each example builds random trees of up to 8 frames with
static and dynamic edges, re-parenting, static<->dynamic switches, several samples at one stamp
and exact copies of earlier samples, quaternions off unit norm (and zero, and overflowing),
out-of-order and too-old stamps, pruning past the cache time, clears, and queries at time 0 and at
times inside and outside the buffered windows (lookup, lookup_full, can_transform, batch
lookups), then compares the text outputs. Stamps are small or epoch-scale (about 1.7e18 ns, as
robots send). Every outcome must agree: the same exception class and message, or the same
transform (translation within 1e-9, rotation within 1e-9 up to the sign of the quaternion,
identical stamp).

Profiles: the default one stays well under 30 s; ``SHMTF_HYPOTHESIS_PROFILE=long`` runs many more
examples.
"""

from __future__ import annotations

import math

import numpy as np
import shmtf.tools.tf2check.reference as ref
from hypothesis import event, given, note
from hypothesis import strategies as st
from support.store import S, open_store_and_buffer

FRAMES = ["a", "b", "c", "d", "e", "f", "g", "h"]
TOL = 1e-9
EPOCH = 1_700_000_000 * S


def _normalize(q):
    n = math.sqrt(sum(v * v for v in q))
    return tuple(v / n for v in q)


def _yaw(deg):
    return (0.0, 0.0, math.sin(math.radians(deg) / 2), math.cos(math.radians(deg) / 2))


unit_quaternions = st.one_of(
    st.just((0.0, 0.0, 0.0, 1.0)),
    st.just((0.0, 0.0, 0.0, -1.0)),
    st.sampled_from([30, 90, 179, 181, 270]).map(_yaw),
    st.tuples(*[st.integers(-9, 9) for _ in range(4)])
    .filter(any)
    .map(lambda q: _normalize([float(v) for v in q])),
)
# tf2 stores what it reads back from its rotation matrix: off-norm ones normalised, zero refused,
# an overflowing squared norm taken as the identity.
quaternions = st.one_of(
    unit_quaternions,
    unit_quaternions,
    st.tuples(unit_quaternions, st.sampled_from([0.5, 0.995, 1.004, 1.2, 3.0])).map(
        lambda p: tuple(v * p[1] for v in p[0])
    ),
    st.sampled_from([(0.0, 0.0, 0.0, 0.0), (1e200, 0.0, 0.0, 1e200), (0.0, 0.0, 0.0, 1.004)]),
)
translations = st.tuples(*[st.integers(-20, 20).map(lambda v: v / 2) for _ in range(3)])
grid_stamps = st.integers(0, 40).map(lambda k: k * S // 2)  # 0 .. 20 s in half seconds
# Stamps ending in 500 ns sit half-way between two printed microseconds: they check that times are
# printed with tf2's arithmetic (durationToSec) before rounding to six decimals.
half_microsecond_stamps = st.integers(0, 20_000_000).map(lambda k: k * 1000 + 500)
stamps = st.one_of(grid_stamps, grid_stamps, st.integers(0, 20 * S), half_microsecond_stamps)
offsets = st.one_of(
    grid_stamps,
    st.tuples(grid_stamps, st.sampled_from([-1, 1, S // 4, -S // 4])).map(
        lambda p: max(0, p[0] + p[1])
    ),
    st.integers(0, 25 * S),
    half_microsecond_stamps,
)
query_times = st.one_of(st.just(None), offsets)  # None: time 0, "latest"


@st.composite
def scenarios(draw):
    n = draw(st.integers(3, len(FRAMES)))
    frames = FRAMES[:n]
    frame = st.sampled_from(frames)
    odd_name = st.sampled_from(["", "/a", "zz"])
    query_frame = st.one_of(frame, frame, frame, odd_name)
    set_frame = st.one_of(frame, frame, frame, frame.map(lambda f: "/" + f))
    set_op = st.tuples(
        st.just("set"),
        set_frame,
        set_frame,
        stamps,
        translations,
        quaternions,
        st.booleans(),
        st.sampled_from(["w1", "w2"]),
    )
    ops = st.one_of(
        set_op,
        set_op,
        set_op,
        # the same as an earlier set (an exact copy when it was stored), or the same stamp again
        st.tuples(
            st.just("again"), st.integers(0, 1000), st.booleans(), st.sampled_from(["w1", "w3"])
        ),
        st.tuples(st.just("lookup"), query_frame, query_frame, query_times),
        st.tuples(st.just("lookup"), query_frame, query_frame, query_times),
        st.tuples(st.just("full"), query_frame, query_times, query_frame, query_times, query_frame),
        st.tuples(st.just("can"), query_frame, query_frame, query_times),
        st.tuples(st.just("many"), frame, frame, st.lists(offsets, min_size=1, max_size=24)),
        st.just(("clear",)),
    )
    again_op = st.tuples(
        st.just("again"), st.integers(0, 1000), st.booleans(), st.sampled_from(["w1", "w3"])
    )
    cache_time = draw(st.sampled_from([10 * S, 3 * S]))
    base = draw(st.sampled_from([0, EPOCH]))
    # a tree first (so that lookups have something to find), then anything
    tree = draw(st.lists(st.one_of(set_op, set_op, again_op), min_size=2, max_size=30))
    return cache_time, base, tree + draw(st.lists(ops, min_size=1, max_size=40))


def _outcome(fn, *args):
    """('ok', translation, rotation, stamp) or ('err', class name, message)."""
    try:
        t = fn(*args)
    except Exception as e:
        return ("err", type(e).__name__, str(e))
    return (
        "ok",
        np.asarray(t.translation, dtype=float),
        np.asarray(t.rotation, dtype=float),
        int(t.stamp_ns),
    )


def _assert_close(context, e_tr, e_rot, a_tr, a_rot):
    a_rot = np.asarray(a_rot, dtype=float)
    assert np.allclose(a_tr, e_tr, rtol=0, atol=TOL, equal_nan=True), context
    if np.dot(a_rot, e_rot) < 0:
        a_rot = -a_rot
    assert np.allclose(a_rot, e_rot, rtol=0, atol=TOL, equal_nan=True), context


def _assert_same(step, op, expected, actual):
    context = f"step {step}: {op!r}\n  reference: {expected!r}\n  shmtf:     {actual!r}"
    assert expected[0] == actual[0], context
    if expected[0] == "err":
        assert expected[1:] == actual[1:], context
        return
    _, e_tr, e_rot, e_stamp = expected
    _, a_tr, a_rot, a_stamp = actual
    assert e_stamp == a_stamp, context
    _assert_close(context, e_tr, e_rot, a_tr, a_rot)


def _check_many(step, op, model, buf, target, source, times):
    """Buffer.lookup_many against the reference, stamp by stamp; errors: the first stamp's."""
    expected = [_outcome(model.lookup, target, source, t) for t in times]
    event(f"many: {'ok' if all(x[0] == 'ok' for x in expected) else 'err'}")
    try:
        out_t, out_q = buf.lookup_many(target, source, np.array(times, dtype=np.int64))
    except Exception as e:
        first = next((x for x in expected if x[0] == "err"), None)
        assert first is not None and first[1:] == (type(e).__name__, str(e)), (
            f"step {step}: {op!r}: shmtf raised {e!r}, reference {first!r}"
        )
        return
    assert all(x[0] == "ok" for x in expected), f"step {step}: {op!r}: reference {expected!r}"
    for i, x in enumerate(expected):
        _assert_close(f"step {step}: {op!r} row {i}: {x!r}", x[1], x[2], out_t[i], out_q[i])


def _run(scenario, check):
    """Apply every operation of ``scenario`` to both sides; compare the outcomes named by ``check``.

    ``check`` is one of "lookup" (set_transform results, lookup, lookup_full and lookup_many),
    "can" (can_transform with its debug text) or "text" (all_frames_as_string/yaml after every
    step), so that a mismatch in one family does not hide the others.
    """
    cache_time, base, ops = scenario

    def at(t):
        return 0 if t is None else base + t

    model = ref.ReferenceBufferCore(cache_time)
    sets = []
    with open_store_and_buffer(cache_time_ns=cache_time) as (store, buf):
        for step, drawn in enumerate(ops):
            note(f"{step}: {drawn!r}")
            op, kind = drawn, drawn[0]
            if kind == "again":
                if not sets:
                    continue
                _, which, same_values, authority = op
                prev = sets[which % len(sets)]
                # the same sample again, or new values at the same stamp
                moved = (prev[4][0] + 1.0, prev[4][1], prev[4][2])
                op = (*prev[:4], prev[4] if same_values else moved, *prev[5:7], authority)
                kind = "set"
            if kind == "set":
                sets.append(op)
                _, parent, child, stamp, xyz, q, static, authority = op
                stamp = base + stamp
                expected = model.set_transform(parent, child, stamp, xyz, q, static, authority)
                actual = store.set_transform(
                    parent, child, stamp, xyz, q, static=static, authority=authority
                )
                event(f"set: {model.last_tags[0]}")
                if check == "lookup":
                    assert bool(actual) == expected, f"step {step}: {op!r} tags {model.last_tags}"
            elif kind == "clear":
                model.clear()
                store.clear()
            elif kind == "lookup" and check == "lookup":
                _, target, source, time = op
                expected = _outcome(model.lookup, target, source, at(time))
                event(f"lookup: {expected[1] if expected[0] == 'err' else 'ok'}")
                _assert_same(step, op, expected, _outcome(buf.lookup, target, source, at(time)))
            elif kind == "full" and check == "lookup":
                _, target, target_time, source, source_time, fixed = op
                args = (target, at(target_time), source, at(source_time), fixed)
                expected = _outcome(model.lookup_full, *args)
                event(f"lookup_full: {expected[1] if expected[0] == 'err' else 'ok'}")
                _assert_same(step, op, expected, _outcome(buf.lookup_full, *args))
            elif kind == "many" and check == "lookup":
                _, target, source, times = op
                _check_many(step, op, model, buf, target, source, [base + t for t in times])
            elif kind == "can" and check == "can":
                _, target, source, time = op
                expected = model.can_transform(target, source, at(time))
                actual = buf.can_transform(target, source, at(time), return_debug_tuple=True)
                assert (bool(actual[0]), actual[1]) == expected, f"step {step}: {op!r}"
            if check == "text":
                assert buf.all_frames_as_string() == model.all_frames_as_string(), f"step {step}"
                assert buf.all_frames_as_yaml() == model.all_frames_as_yaml(), f"step {step}"


@given(scenario=scenarios())
def test_lookups_agree_with_the_tf2_reference(scenario):
    _run(scenario, "lookup")


@given(scenario=scenarios())
def test_can_transform_agrees_with_the_tf2_reference(scenario):
    _run(scenario, "can")


@given(scenario=scenarios())
def test_frame_listings_agree_with_the_tf2_reference(scenario):
    _run(scenario, "text")
