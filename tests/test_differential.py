"""Differential test: random operation sequences applied to shmtf and to the tf2 reference model.

Each example builds random trees of up to 8 frames with static and dynamic edges, re-parenting,
static<->dynamic switches, out-of-order, duplicate and too-old stamps, clears, and queries at
time 0 and at times inside and outside the buffered windows (lookup, lookup_full, can_transform),
then compares the text outputs. Every outcome must agree: the same exception class and message,
or the same transform (translation within 1e-9, rotation within 1e-9 up to the sign of the
quaternion, identical stamp).

Profiles: the default one stays well under 30 s; ``SHMTF_HYPOTHESIS_PROFILE=long`` runs many more
examples. ``SHMTF_TF2_SEMANTICS=source`` switches the reference from TF2-FACTS.md to the tf2 source
behaviour for duplicate stamps and quaternion checks (see tests/reference_tf2.py).
"""

from __future__ import annotations

import math
import os

import numpy as np
import reference_tf2 as ref
from store_support import S, open_store_and_buffer
from hypothesis import event, given, note
from hypothesis import strategies as st

FRAMES = ["a", "b", "c", "d", "e", "f", "g", "h"]
TOL = 1e-9

if os.environ.get("SHMTF_TF2_SEMANTICS", "facts") == "source":
    POLICY = {"duplicate_policy": "exact", "quaternion_check": "after_matrix"}
else:
    POLICY = {}


def _normalize(q):
    n = math.sqrt(sum(v * v for v in q))
    return tuple(v / n for v in q)


def _yaw(deg):
    return (0.0, 0.0, math.sin(math.radians(deg) / 2), math.cos(math.radians(deg) / 2))


quaternions = st.one_of(
    st.just((0.0, 0.0, 0.0, 1.0)),
    st.just((0.0, 0.0, 0.0, -1.0)),
    st.sampled_from([30, 90, 179, 181, 270]).map(_yaw),
    st.tuples(*[st.integers(-9, 9) for _ in range(4)])
    .filter(any)
    .map(lambda q: _normalize([float(v) for v in q])),
)
translations = st.tuples(*[st.integers(-20, 20).map(lambda v: v / 2) for _ in range(3)])
grid_stamps = st.integers(0, 40).map(lambda k: k * S // 2)  # 0 .. 20 s in half seconds
# Stamps ending in 500 ns sit half-way between two printed microseconds: they check that times are
# printed with tf2's arithmetic (durationToSec) before rounding to six decimals.
half_microsecond_stamps = st.integers(0, 20_000_000).map(lambda k: k * 1000 + 500)
stamps = st.one_of(grid_stamps, grid_stamps, st.integers(0, 20 * S), half_microsecond_stamps)
query_times = st.one_of(
    st.just(0),
    grid_stamps,
    st.tuples(grid_stamps, st.sampled_from([-1, 1, S // 4, -S // 4])).map(
        lambda p: max(0, p[0] + p[1])
    ),
    st.integers(0, 25 * S),
    half_microsecond_stamps,
)


@st.composite
def scenarios(draw):
    n = draw(st.integers(2, len(FRAMES)))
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
        st.tuples(st.just("lookup"), query_frame, query_frame, query_times),
        st.tuples(st.just("lookup"), query_frame, query_frame, query_times),
        st.tuples(st.just("full"), query_frame, query_times, query_frame, query_times, query_frame),
        st.tuples(st.just("can"), query_frame, query_frame, query_times),
        st.just(("clear",)),
    )
    cache_time = draw(st.sampled_from([10 * S, 3 * S]))
    return cache_time, draw(st.lists(ops, min_size=1, max_size=40))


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


def _assert_same(step, op, expected, actual):
    context = f"step {step}: {op!r}\n  reference: {expected!r}\n  shmtf:     {actual!r}"
    assert expected[0] == actual[0], context
    if expected[0] == "err":
        assert expected[1:] == actual[1:], context
        return
    _, e_tr, e_rot, e_stamp = expected
    _, a_tr, a_rot, a_stamp = actual
    assert e_stamp == a_stamp, context
    assert np.allclose(a_tr, e_tr, rtol=0, atol=TOL, equal_nan=True), context
    if np.dot(a_rot, e_rot) < 0:
        a_rot = -a_rot
    assert np.allclose(a_rot, e_rot, rtol=0, atol=TOL, equal_nan=True), context


def _run(scenario, check):
    """Apply every operation of ``scenario`` to both sides; compare the outcomes named by ``check``.

    ``check`` is one of "lookup" (set_transform results, lookup and lookup_full), "can"
    (can_transform with its debug text) or "text" (all_frames_as_string/yaml after every step), so
    that a mismatch in one family does not hide the others.
    """
    cache_time, ops = scenario
    model = ref.ReferenceBufferCore(cache_time, **POLICY)
    with open_store_and_buffer(cache_time_ns=cache_time) as (store, buf):
        for step, op in enumerate(ops):
            note(f"{step}: {op!r}")
            kind = op[0]
            if kind == "set":
                _, parent, child, stamp, xyz, q, static, authority = op
                expected = model.set_transform(parent, child, stamp, xyz, q, static, authority)
                actual = store.set_transform(
                    parent, child, stamp, xyz, q, static=static, authority=authority
                )
                event(f"set: {model.last_tags[0]}")
                # The result for a dropped duplicate is pinned in test_tf2_rules instead.
                if check == "lookup" and model.last_tags != ["TF_DUPLICATE"]:
                    assert bool(actual) == expected, f"step {step}: {op!r} tags {model.last_tags}"
            elif kind == "clear":
                model.clear()
                store.clear()
            elif kind == "lookup" and check == "lookup":
                _, target, source, time = op
                expected = _outcome(model.lookup, target, source, time)
                event(f"lookup: {expected[1] if expected[0] == 'err' else 'ok'}")
                _assert_same(step, op, expected, _outcome(buf.lookup, target, source, time))
            elif kind == "full" and check == "lookup":
                _, target, target_time, source, source_time, fixed = op
                args = (target, target_time, source, source_time, fixed)
                expected = _outcome(model.lookup_full, *args)
                event(f"lookup_full: {expected[1] if expected[0] == 'err' else 'ok'}")
                _assert_same(step, op, expected, _outcome(buf.lookup_full, *args))
            elif kind == "can" and check == "can":
                _, target, source, time = op
                expected = model.can_transform(target, source, time)
                actual = buf.can_transform(target, source, time, return_debug_tuple=True)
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
