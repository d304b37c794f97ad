"""tf2's exceptions and their exact messages (str(exc)), one test per message in TF2-FACTS.md.

Messages are compared whole, including trailing spaces and the double space after
"extrapolation into the future." / "into the past.".
"""

from __future__ import annotations

import pytest
from support.store import S

IDENTITY = (0.0, 0.0, 0.0, 1.0)

SUFFIX = ", when looking up transform from frame [base] to frame [world]"


def put(store, parent, child, stamp_ns, xyz=(0.0, 0.0, 0.0), q=IDENTITY, static=False):
    return store.set_transform(parent, child, stamp_ns, xyz, q, static=static, authority="test")


def raises(buf, kind, *args):
    """Run buf.lookup(*args), assert it raises exactly ``kind``, return the message."""
    with pytest.raises(kind) as info:
        buf.lookup(*args)
    assert type(info.value) is kind, type(info.value)
    return str(info.value)


@pytest.fixture
def api(shmtf_api):
    return shmtf_api


def test_exceptions_derive_from_transform_exception(api):
    for name in (
        "ConnectivityException",
        "LookupException",
        "ExtrapolationException",
        "InvalidArgumentException",
        "TimeoutException",
    ):
        assert issubclass(getattr(api, name), api.TransformException), name
    assert issubclass(api.TransformException, Exception)


def test_empty_target_raises_invalid_argument_with_tf2_message(shm, api):
    store, buf = shm
    put(store, "world", "base", 1 * S)
    assert raises(buf, api.InvalidArgumentException, "", "base", 0) == (
        'Invalid argument "" passed to lookupTransform argument target_frame - '
        "in tf2 frame_ids cannot be empty"
    )


def test_empty_source_raises_invalid_argument_with_tf2_message(shm, api):
    store, buf = shm
    put(store, "world", "base", 1 * S)
    assert raises(buf, api.InvalidArgumentException, "world", "", 0) == (
        'Invalid argument "" passed to lookupTransform argument source_frame - '
        "in tf2 frame_ids cannot be empty"
    )


def test_leading_slash_target_raises_invalid_argument_with_tf2_message(shm, api):
    store, buf = shm
    put(store, "world", "base", 1 * S)
    assert raises(buf, api.InvalidArgumentException, "/world", "base", 0) == (
        'Invalid argument "/world" passed to lookupTransform argument target_frame - '
        "in tf2 frame_ids cannot start with a '/'"
    )


def test_leading_slash_source_raises_invalid_argument_with_tf2_message(shm, api):
    store, buf = shm
    put(store, "world", "base", 1 * S)
    assert raises(buf, api.InvalidArgumentException, "world", "/base", 0) == (
        'Invalid argument "/base" passed to lookupTransform argument source_frame - '
        "in tf2 frame_ids cannot start with a '/'"
    )


def test_unknown_source_raises_lookup_exception_with_trailing_space(shm, api):
    store, buf = shm
    put(store, "world", "base", 1 * S)
    assert raises(buf, api.LookupException, "world", "nope", 0) == (
        '"nope" passed to lookupTransform argument source_frame does not exist. '
    )


def test_unknown_target_raises_lookup_exception_with_trailing_space(shm, api):
    store, buf = shm
    put(store, "world", "base", 1 * S)
    assert raises(buf, api.LookupException, "nope", "base", 0) == (
        '"nope" passed to lookupTransform argument target_frame does not exist. '
    )


def test_unknown_frame_in_an_empty_buffer_raises_lookup_exception(shm, api):
    _, buf = shm
    assert raises(buf, api.LookupException, "a", "b", 1 * S) == (
        '"a" passed to lookupTransform argument target_frame does not exist. '
    )


def test_target_is_validated_completely_before_source(shm, api):
    store, buf = shm
    put(store, "world", "base", 1 * S)
    # Unknown target wins over an empty source; an empty target wins over an unknown source.
    assert raises(buf, api.LookupException, "nope", "", 0).startswith('"nope" passed to')
    assert raises(buf, api.InvalidArgumentException, "", "nope", 0).startswith(
        'Invalid argument "" passed to lookupTransform argument target_frame'
    )


def test_single_sample_at_another_stamp_raises_with_only_time_message(shm, api):
    store, buf = shm
    put(store, "world", "base", 2 * S)
    assert raises(buf, api.ExtrapolationException, "world", "base", 1 * S) == (
        "Lookup would require extrapolation at time 1.000000, but only time 2.000000 is in the "
        "buffer" + SUFFIX
    )


def test_lookup_after_newest_raises_future_extrapolation_with_tf2_message(shm, api):
    store, buf = shm
    put(store, "world", "base", 1 * S)
    put(store, "world", "base", 2 * S)
    assert raises(buf, api.ExtrapolationException, "world", "base", 2 * S + 500_000_000) == (
        "Lookup would require extrapolation into the future.  Requested time 2.500000 but the "
        "latest data is at time 2.000000" + SUFFIX
    )


def test_lookup_before_oldest_raises_past_extrapolation_with_tf2_message(shm, api):
    store, buf = shm
    put(store, "world", "base", 1 * S)
    put(store, "world", "base", 2 * S)
    assert raises(buf, api.ExtrapolationException, "world", "base", 123_456_789) == (
        "Lookup would require extrapolation into the past.  Requested time 0.123457 but the "
        "earliest data is at time 1.000000" + SUFFIX
    )


def test_extrapolation_on_the_target_branch_names_source_then_target(shm, api):
    """The suffix always reads 'from frame [SOURCE] to frame [TARGET]', whichever branch failed."""
    store, buf = shm
    for t in (1, 2):
        put(store, "world", "a", t * S)
    for t in (5, 6):
        put(store, "world", "b", t * S)
    # source a is fine at 1.5 s; the target branch (b) fails.
    assert raises(buf, api.ExtrapolationException, "b", "a", 1 * S + S // 2) == (
        "Lookup would require extrapolation into the past.  Requested time 1.500000 but the "
        "earliest data is at time 5.000000, when looking up transform from frame [a] to frame [b]"
    )
    # both branches fail at 3 s: tf2 reports the target branch's error.
    assert raises(buf, api.ExtrapolationException, "b", "a", 3 * S) == (
        "Lookup would require extrapolation into the past.  Requested time 3.000000 but the "
        "earliest data is at time 5.000000, when looking up transform from frame [a] to frame [b]"
    )
    # only the source branch fails at 5.5 s.
    assert raises(buf, api.ExtrapolationException, "b", "a", 5 * S + S // 2) == (
        "Lookup would require extrapolation into the future.  Requested time 5.500000 but the "
        "latest data is at time 2.000000, when looking up transform from frame [a] to frame [b]"
    )


def test_time_zero_latest_common_time_can_still_extrapolate(shm, api):
    store, buf = shm
    for t in (50, 60):
        put(store, "world", "a", t * S)
    for t in (10, 20):
        put(store, "world", "b", t * S)
    assert raises(buf, api.ExtrapolationException, "b", "a", 0) == (
        "Lookup would require extrapolation into the past.  Requested time 20.000000 but the "
        "earliest data is at time 50.000000, when looking up transform from frame [a] to frame [b]"
    )


def test_unconnected_trees_raise_connectivity_exception_with_tf2_message(shm, api):
    store, buf = shm
    put(store, "world", "base", 1 * S)
    put(store, "island", "rock", 1 * S)
    expected = (
        "Could not find a connection between 'world' and 'rock' because they are not part of the "
        "same tree.Tf has two or more unconnected trees."
    )
    assert raises(buf, api.ConnectivityException, "world", "rock", 0) == expected
    assert raises(buf, api.ConnectivityException, "world", "rock", 1 * S) == expected


def _make_loop(store):
    put(store, "a", "b", 1 * S)
    put(store, "b", "a", 1 * S)
    put(store, "a", "c", 1 * S)
    put(store, "x", "y", 1 * S)
    return (
        "Frame b exists with parent a.\nFrame a exists with parent b.\n"
        "Frame c exists with parent a.\nFrame y exists with parent x.\n"
    )


@pytest.mark.parametrize("time", [0, 1 * S])
def test_loop_raises_lookup_exception_with_header_and_all_frames(shm, api, time):
    store, buf = shm
    frames = _make_loop(store)
    assert buf.all_frames_as_string() == frames
    message = raises(buf, api.LookupException, "y", "c", time)
    assert message.startswith("The tf tree is invalid because it contains a loop.\n" + frames)


@pytest.mark.parametrize("time", [0, 1 * S])
def test_loop_message_ends_with_an_extra_newline_after_the_frames(shm, api, time):
    """From tf2's source: the loop text is streamed as header, endl, allFramesAsString, endl."""
    store, buf = shm
    frames = _make_loop(store)
    message = raises(buf, api.LookupException, "y", "c", time)
    assert message == "The tf tree is invalid because it contains a loop.\n" + frames + "\n"


def test_lookup_into_a_cleared_frame_raises_extrapolation_with_only_the_suffix(shm, api):
    """From tf2's source: an empty cache gives no message of its own, only the chain suffix."""
    store, buf = shm
    put(store, "world", "base", 1 * S)
    store.clear()
    assert raises(buf, api.ExtrapolationException, "world", "base", 1 * S) == SUFFIX


def test_time_zero_lookup_into_a_cleared_frame_raises_connectivity(shm, api):
    """From tf2's source: getLatestCommonTime stops at an empty cache and finds no connection."""
    store, buf = shm
    put(store, "world", "base", 1 * S)
    store.clear()
    assert raises(buf, api.ConnectivityException, "world", "base", 0) == (
        "Could not find a connection between 'world' and 'base' because they are not part of the "
        "same tree.Tf has two or more unconnected trees."
    )


def test_lookup_full_validates_target_source_and_fixed_frame(shm, api):
    store, buf = shm
    put(store, "odom", "base", 1 * S)
    with pytest.raises(api.LookupException) as info:
        buf.lookup_full("base", 1 * S, "base", 1 * S, "map")
    assert (
        str(info.value) == '"map" passed to lookupTransform argument fixed_frame does not exist. '
    )
    with pytest.raises(api.InvalidArgumentException) as info:
        buf.lookup_full("base", 1 * S, "base", 1 * S, "/odom")
    assert str(info.value) == (
        'Invalid argument "/odom" passed to lookupTransform argument fixed_frame - '
        "in tf2 frame_ids cannot start with a '/'"
    )
    # No identity short cut in the full form: equal unknown target and source still raise.
    with pytest.raises(api.LookupException) as info:
        buf.lookup_full("nope", 1 * S, "nope", 1 * S, "odom")
    assert (
        str(info.value) == '"nope" passed to lookupTransform argument target_frame does not exist. '
    )


def test_lookup_full_extrapolation_comes_from_the_failing_leg(shm, api):
    store, buf = shm
    for t in (1, 2):
        put(store, "odom", "base", t * S)
    with pytest.raises(api.ExtrapolationException) as info:
        buf.lookup_full("odom", 1 * S, "base", 5 * S, "odom")
    assert str(info.value) == (
        "Lookup would require extrapolation into the future.  Requested time 5.000000 but the "
        "latest data is at time 2.000000, when looking up transform from frame [base] to "
        "frame [odom]"
    )


def test_can_transform_same_frame_is_true_even_for_unknown_or_empty_names(shm):
    """tf2 compares the two strings before validating them."""
    _, buf = shm
    for name in ("nope", "", "/x"):
        assert tuple(buf.can_transform(name, name, 0, return_debug_tuple=True)) == (True, ""), name


def test_can_transform_returns_false_and_tf2_message_in_debug_tuple(shm):
    store, buf = shm
    put(store, "world", "base", 1 * S)
    put(store, "world", "base", 2 * S)
    assert buf.can_transform("world", "base", 1 * S)
    assert tuple(buf.can_transform("world", "base", 1 * S, return_debug_tuple=True)) == (True, "")
    cases = {
        ("world", "nope", 0): 'Invalid frame ID "nope" passed to canTransform argument '
        "source_frame - frame does not exist",
        ("", "base", 0): 'Invalid frame ID "" passed to canTransform argument target_frame - '
        "in tf2 frame_ids cannot be empty",
        ("world", "/base", 0): 'Invalid frame ID "/base" passed to canTransform argument '
        "source_frame - in tf2 frame_ids cannot start with a '/'",
        ("world", "base", 3 * S): "Lookup would require extrapolation into the future.  "
        "Requested time 3.000000 but the latest data is at time 2.000000" + SUFFIX,
    }
    for args, message in cases.items():
        ok, text = buf.can_transform(*args, return_debug_tuple=True)
        assert not ok, args
        assert text == message, args
        assert not buf.can_transform(*args)


def test_times_in_messages_are_printed_with_tf2_duration_to_sec(shm, api):
    """tf2 prints sec + 1e-9 * nsec (tf2::durationToSec) with six decimals; 1185500 ns gives
    0.0011855000000000001, which rounds up, where 1185500 / 1e9 would round down."""
    store, buf = shm
    put(store, "world", "base", 2 * S)
    assert raises(buf, api.ExtrapolationException, "world", "base", 1_185_500) == (
        "Lookup would require extrapolation at time 0.001186, but only time 2.000000 is in the "
        "buffer" + SUFFIX
    )
