"""shmtf-dump's pieces in-process: terminal rules, angles, times, the tree, table layout, watch."""

from __future__ import annotations

import io
import math

import numpy as np
import pytest
from shmtf.reader.health import FrameInfo, SegmentSnapshot
from shmtf.tools.dump.echo import parse_time, rpy_from_quaternion
from shmtf.tools.dump.model import build_tree, frame_rows
from shmtf.tools.dump.term import Terminal, cell_width, detect, elide, printable, wants_colour
from shmtf.tools.dump.views import Column, render_table
from shmtf.tools.dump.watch import WatchState

S = 1_000_000_000

# ---------------------------------------------------------------------- terminal conventions


@pytest.mark.parametrize(
    ("mode", "tty", "env", "expected"),
    [
        ("auto", True, {}, True),
        ("auto", False, {}, False),
        ("auto", True, {"NO_COLOR": "1"}, False),
        ("auto", True, {"NO_COLOR": ""}, True),  # set but empty: no effect (no-color.org)
        ("auto", False, {"FORCE_COLOR": "1"}, True),
        ("auto", False, {"FORCE_COLOR": "0"}, False),
        ("auto", False, {"FORCE_COLOR": "1", "NO_COLOR": "1"}, False),
        ("auto", True, {"TERM": "dumb"}, False),
        ("always", False, {"NO_COLOR": "1"}, True),
        ("never", True, {"FORCE_COLOR": "1"}, False),
    ],
)
def test_colour_rules(mode, tty, env, expected):
    assert wants_colour(mode, tty, env) is expected


def test_width_comes_from_columns_and_a_pipe_has_none():
    pipe = io.StringIO()
    assert detect(pipe, env={}).width is None
    assert detect(pipe, env={"COLUMNS": "72"}).width == 72
    assert detect(pipe, env={"COLUMNS": "wide"}).width is None
    assert detect(pipe, env={}).is_tty is False


def test_style_only_with_colour():
    assert Terminal(color=False).style("x", "red") == "x"
    assert Terminal(color=True).style("x", "red", "bold") == "\x1b[31;1mx\x1b[0m"


def test_elide_keeps_both_ends_and_the_width():
    name = "robot/arm/left/forearm_camera_optical_frame"
    short = elide(name, 20)
    assert cell_width(short) == 20 and short.startswith("robot/arm") and short.endswith("frame")
    assert elide("base_link", 20) == "base_link"
    wide = elide("カメラカメラカメラ_link", 10)
    assert cell_width(wide) <= 10 and wide.endswith("link")
    assert cell_width("カメラ") == 6 and cell_width("e\u0301") == 1


def test_printable_escapes_control_characters():
    assert printable("base_link") == "base_link"
    assert printable("a\x1b[2Jb\nc\td") == "a\\x1b[2Jb\\nc\\td"


# ---------------------------------------------------------------------- echo's numbers


def _matrix(roll: float, pitch: float, yaw: float) -> np.ndarray:
    cr, sr, cp, sp, cy, sy = (
        math.cos(roll),
        math.sin(roll),
        math.cos(pitch),
        math.sin(pitch),
        math.cos(yaw),
        math.sin(yaw),
    )
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    return rz @ ry @ rx


def _quaternion(m: np.ndarray) -> tuple[float, float, float, float]:
    w = math.sqrt(max(0.0, 1 + m[0, 0] + m[1, 1] + m[2, 2])) / 2
    return (
        (m[2, 1] - m[1, 2]) / (4 * w),
        (m[0, 2] - m[2, 0]) / (4 * w),
        (m[1, 0] - m[0, 1]) / (4 * w),
        w,
    )


@pytest.mark.parametrize("angles", [(0.3, -0.2, 1.1), (-1.2, 0.7, -2.9), (0.0, 0.0, math.pi / 2)])
def test_rpy_is_tf2s_fixed_axis_roll_pitch_yaw(angles):
    q = _quaternion(_matrix(*angles))
    np.testing.assert_allclose(rpy_from_quaternion(*q), angles, atol=1e-12)


def test_rpy_normalizes_and_handles_gimbal_lock():
    q = _quaternion(_matrix(0.1, 0.2, 0.3))
    doubled = rpy_from_quaternion(*(2 * c for c in q))
    np.testing.assert_allclose(doubled, (0.1, 0.2, 0.3), atol=1e-12)
    half = math.sqrt(0.5)
    roll, pitch, yaw = rpy_from_quaternion(0.0, half, 0.0, half)  # pitch +90 degrees
    assert pitch == pytest.approx(math.pi / 2) and yaw == 0.0 and roll == pytest.approx(0.0)


def test_parse_time_is_exact_decimal_seconds():
    assert parse_time("1.9") == 1_900_000_000
    assert parse_time("1712345678.123456789") == 1_712_345_678_123_456_789
    assert parse_time("0") == 0 and parse_time("2e3") == 2000 * S
    for bad in ("-1", "nan", "inf", "soon", ""):
        with pytest.raises(ValueError):
            parse_time(bad)


# ---------------------------------------------------------------------- the tree


def frame(
    name: str,
    parent: str | None,
    kind: str = "static",
    count: int = 1,
    newest: int = 0,
    oldest: int = 0,
    inserts: int = 1,
    last: int = 0,
) -> FrameInfo:
    return FrameInfo(name, parent, kind, count, newest, oldest, "", inserts, last)


def test_tree_roots_children_and_depth_first_order():
    frames = [
        frame("odom", "map"),
        frame("map", None, "none", 0),
        frame("base", "odom"),
        frame("laser", "base"),
        frame("cam", "base"),
        frame("sun", "world"),
        frame("world", None, "none", 0),
    ]
    tree = build_tree(frames)
    assert tree.roots == ["map", "world"] and tree.loops == []
    assert [(line.name, line.depth) for line in tree.lines] == [
        ("map", 0),
        ("odom", 1),
        ("base", 2),
        ("laser", 3),
        ("cam", 3),
        ("world", 0),
        ("sun", 1),
    ]
    assert [line.last for line in tree.lines if line.depth == 3] == [False, True]
    assert tree.depth == 3


def test_tree_finds_loops_and_what_hangs_under_them():
    frames = [
        frame("a", "c"),
        frame("b", "a"),
        frame("c", "b"),
        frame("leaf", "b"),
        frame("x", None, "none", 0),
    ]
    tree = build_tree(frames)
    assert tree.roots == ["x"]
    assert tree.loops == [("a", "c", "b")]  # from the lowest id, in parent order
    assert {line.name for line in tree.lines} == {"a", "b", "c", "leaf", "x"}


def test_a_chain_of_1000_frames_needs_no_recursion():
    frames = [frame(f"f{i + 1}", f"f{i}") for i in range(1000)]
    frames.append(frame("f0", None, "none", 0))
    tree = build_tree(frames)
    assert tree.depth == 1000 and len(tree.lines) == 1001


# ---------------------------------------------------------------------- table layout


COLS = (
    Column("NAME", elastic=True),
    Column("A", ">"),
    Column("B", ">", drop=1),
    Column("C", ">", drop=2),
)


def _rows(name: str) -> list[list[tuple[str, tuple[str, ...]]]]:
    return [[(name, ()), ("1.000", ()), ("2.000", ()), ("3.000", ())]]


def test_table_without_a_width_keeps_names_whole():
    lines = render_table(COLS, _rows("n" * 80), Terminal(width=None))
    assert "n" * 80 in lines[1]


def test_table_drops_optional_columns_in_order_then_elides():
    name = "x" * 30
    full = render_table(COLS, _rows(name), Terminal(width=200))
    assert full[0].split() == ["NAME", "A", "B", "C"]
    one_gone = render_table(COLS, _rows(name), Terminal(width=32))
    assert one_gone[0].split() == ["NAME", "A", "B"] and one_gone[-1] == "(left out to fit: C)"
    tight = render_table(COLS, _rows(name), Terminal(width=20))
    assert tight[0].split() == ["NAME", "A"] and all(cell_width(x) <= 20 for x in tight[:2])


# ---------------------------------------------------------------------- watch


def _snap(inserts: int, incarnation: int = 7) -> SegmentSnapshot:
    header = {
        "writer_time_ns": 10 * S,
        "heartbeat_mono_ns": 500 * S,
        "incarnation": incarnation,
        "state": 1,
        "clock_kind": 0,
    }
    frames = [
        frame(
            "base",
            "odom",
            "dynamic",
            10,
            newest=9 * S + 900_000_000,
            oldest=9 * S,
            inserts=inserts,
            last=500 * S - 50_000_000,
        )
    ]
    return SegmentSnapshot("/x", 4096, header, frames, 500 * S)


def test_watch_counts_samples_between_refreshes_and_keeps_the_worst_delay():
    state = WatchState()
    first = frame_rows(_snap(100))
    state.update(_snap(100), first, now_ns=1 * S)
    assert first[0].observed_hz is None
    # arrived 50 ms before the heartbeat, i.e. at writer time 9.95 s, stamped 9.9 s: 50 ms late
    assert first[0].delay_s == pytest.approx(0.05) == first[0].max_delay_s
    second = frame_rows(_snap(150))
    state.update(_snap(150), second, now_ns=3 * S)
    assert second[0].observed_hz == pytest.approx(25.0)
    restarted = frame_rows(_snap(5, incarnation=8))
    state.update(_snap(5, incarnation=8), restarted, now_ns=4 * S)
    assert restarted[0].observed_hz is None  # a new writer: counting starts again


def test_watch_measures_a_refresh_soon_after_the_previous_from_an_earlier_one():
    """An early redraw (a quiet segment changed) does not show one sample over milliseconds."""
    state = WatchState(min_window_s=0.5)
    state.update(_snap(100), frame_rows(_snap(100)), now_ns=10 * S)
    state.update(_snap(110), frame_rows(_snap(110)), now_ns=11 * S)
    soon = frame_rows(_snap(111))
    state.update(_snap(111), soon, now_ns=11 * S + 10_000_000)  # 10 ms later: from 10 s on
    assert soon[0].observed_hz == pytest.approx(11 / 1.01)
    alone = WatchState(min_window_s=0.5)
    alone.update(_snap(100), frame_rows(_snap(100)), now_ns=10 * S)
    early = frame_rows(_snap(101))
    alone.update(_snap(101), early, now_ns=10 * S + 10_000_000)
    assert early[0].observed_hz is None  # no refresh old enough to measure from
