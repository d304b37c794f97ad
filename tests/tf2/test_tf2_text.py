"""allFramesAsString and allFramesAsYAML, byte for byte as tf2 prints them (TF2-FACTS.md)."""

from __future__ import annotations

from support.store import S

IDENTITY = (0.0, 0.0, 0.0, 1.0)


def put(store, parent, child, stamp_ns, static=False, authority="test"):
    return store.set_transform(
        parent, child, stamp_ns, (0.0, 0.0, 0.0), IDENTITY, static=static, authority=authority
    )


def test_all_frames_as_string_has_one_line_per_frame_with_a_cache(shm):
    store, buf = shm
    assert buf.all_frames_as_string() == ""
    put(store, "world", "base", 1 * S)
    put(store, "base", "laser", 0, static=True)
    assert buf.all_frames_as_string() == (
        "Frame base exists with parent world.\nFrame laser exists with parent base.\n"
    )


def test_all_frames_as_string_shows_the_latest_parent(shm):
    store, buf = shm
    put(store, "odom", "base", 1 * S)
    put(store, "map", "base", 2 * S)
    assert buf.all_frames_as_string() == "Frame base exists with parent map.\n"


def test_all_frames_as_string_after_clear_shows_no_parent_for_dynamic_frames(shm):
    """From tf2's source: a cleared dynamic frame still has a cache, with no data."""
    store, buf = shm
    put(store, "world", "base", 1 * S)
    put(store, "world", "map", 0, static=True)
    store.clear()
    assert buf.all_frames_as_string() == (
        "Frame base exists with parent NO_PARENT.\nFrame map exists with parent world.\n"
    )


def test_all_frames_as_yaml_of_an_empty_buffer_is_brackets(shm):
    _, buf = shm
    assert buf.all_frames_as_yaml() == "[]"


def test_all_frames_as_yaml_format_for_dynamic_frame(shm):
    store, buf = shm
    for t in (1, 2, 3):
        put(store, "world", "base", t * S + 250_000_000, authority="robot_state")
    assert buf.all_frames_as_yaml() == (
        "base: \n"
        "  parent: 'world'\n"
        "  broadcaster: 'robot_state'\n"
        "  rate: 1.500\n"
        "  most_recent_transform: 3.250000\n"
        "  oldest_transform: 1.250000\n"
        "  buffer_length: 2.000\n"
    )


def test_static_frame_yaml_rate_is_10000(shm):
    store, buf = shm
    put(store, "world", "map", 7 * S, static=True, authority="static_pub")
    assert buf.all_frames_as_yaml() == (
        "map: \n"
        "  parent: 'world'\n"
        "  broadcaster: 'static_pub'\n"
        "  rate: 10000.000\n"
        "  most_recent_transform: 0.000000\n"
        "  oldest_transform: 0.000000\n"
        "  buffer_length: 0.000\n"
    )


def test_yaml_rate_uses_100_microseconds_for_short_spans(shm):
    store, buf = shm
    put(store, "world", "a", 1 * S)
    put(store, "world", "b", 1 * S)
    put(store, "world", "b", 1 * S + 50_000)  # 50 us apart: 2 / 100 us
    assert buf.all_frames_as_yaml() == (
        "a: \n  parent: 'world'\n  broadcaster: 'test'\n  rate: 10000.000\n"
        "  most_recent_transform: 1.000000\n  oldest_transform: 1.000000\n  buffer_length: 0.000\n"
        "b: \n  parent: 'world'\n  broadcaster: 'test'\n  rate: 20000.000\n"
        "  most_recent_transform: 1.000050\n  oldest_transform: 1.000000\n  buffer_length: 0.000\n"
    )


def test_yaml_broadcaster_is_the_authority_of_the_last_accepted_sample(shm):
    store, buf = shm
    put(store, "world", "base", 1 * S, authority="first")
    put(store, "world", "base", 2 * S, authority="second")
    assert "  broadcaster: 'second'\n" in buf.all_frames_as_yaml()


def test_yaml_after_clear_lists_only_frames_that_still_have_data(shm):
    """From tf2's source: frames exist, so no '[]', but empty caches are skipped."""
    store, buf = shm
    put(store, "world", "base", 1 * S)
    assert buf.all_frames_as_yaml().startswith("base: \n")
    store.clear()
    assert buf.all_frames_as_yaml() == ""
    put(store, "world", "map", 0, static=True, authority="s")
    store.clear()
    assert buf.all_frames_as_yaml().startswith("map: \n")


def test_yaml_broadcaster_follows_a_duplicate_stamp_like_tf2(shm):
    """From tf2's source: setTransform records the authority whenever insertData returns true,
    which it does for a dropped duplicate too."""
    store, buf = shm
    put(store, "world", "base", 1 * S, authority="first")
    put(store, "world", "base", 1 * S, authority="second")
    assert "  broadcaster: 'second'\n" in buf.all_frames_as_yaml()


def test_yaml_times_are_printed_with_tf2_duration_to_sec(shm):
    store, buf = shm
    put(store, "world", "base", 1_185_500)
    assert "  most_recent_transform: 0.001186\n  oldest_transform: 0.001186\n" in (
        buf.all_frames_as_yaml()
    )


def test_yaml_prints_epoch_scale_stamps_to_the_nanosecond_split(shm):
    """A float fmod of 1.7e18 ns lost the nanoseconds and printed a second early."""
    store, buf = shm
    put(store, "world", "base", 1_700_000_623_357_348_000)
    assert "  most_recent_transform: 1700000623.357348\n" in buf.all_frames_as_yaml()


def test_time_text_splits_seconds_and_nanoseconds_in_integers_like_tf2():
    from shmtf import _core

    # at 1.7e18 a double holds multiples of 256 ns: a float split is off by a second here
    assert _core.time_text(1_700_000_623_357_348_000) == "1700000623.357348"
    assert _core.time_text(1_700_000_622_999_999_999) == "1700000623.000000"  # %.6f rounds up
    assert _core.time_text(0) == "0.000000"
    assert _core.time_text(-1_500_000_000) == "-1.500000"
    # tf2's durationToSec casts the whole seconds to int32_t: past 2038 they wrap
    assert _core.time_text(2**31 * 1_000_000_000) == "-2147483648.000000"


def test_dump_yaml_and_buffer_yaml_are_one_text(shm):
    from shmtf.reader.health import FrameInfo, frames_yaml

    store, buf = shm
    put(store, "world", "base", 1_700_000_623_357_348_000, authority="a")
    put(store, "base", "laser", 5, static=True, authority="b")
    frames = buf._frame_info()
    assert frames_yaml([FrameInfo(**f) for f in frames]) == buf.all_frames_as_yaml()
    assert frames_yaml([]) == "[]"
