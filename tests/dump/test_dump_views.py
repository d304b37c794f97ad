"""shmtf-dump's text views, as a subprocess, against goldens in tests/golden/dump/.

Each golden holds the exit code, stdout and stderr of one run on a segment the
test writes, with the run-to-run values (segment name, pid, incarnation,
creation time) masked and the heartbeat's age pinned with ``--now-mono``.
``SHMTF_REGEN_GOLDEN=1`` rewrites them.
"""

from __future__ import annotations

import pytest
from shmtf.tools.dump.term import cell_width
from support.dump import (
    IDENTITY,
    S,
    check_golden,
    clean_env,
    fill_robot,
    pinned,
    run_many,
    segment_bytes,
    store,
    transcript,
    yaw,
)

#: The runs on the robot segment, by golden name: they are started together (see robot_runs).
ROBOT_RUNS = {
    "table": [],
    "table_sorted": ["--sort", "name"],
    "tree": ["tree"],
    "echo": ["echo", "odom", "camera_optical_frame"],
    "echo_time": ["echo", "odom", "base_link", "--time", "102.45", "--precision", "4"],
    "echo_error": ["echo", "map", "base_link", "--time", "99"],
    "echo_rate": ["echo", "odom", "laser", "--rate", "50", "--count", "3"],
    "watch": ["--watch", "--count", "2", "--interval", "0.05"],
}


def runs_of(st, cases: dict[str, list[str]], env=None) -> dict[str, str]:
    """Run each case on ``st``'s segment (at once); return their masked transcripts by name."""
    procs = run_many({k: [*pinned(st), *args] for k, args in cases.items()}, env=env)
    return {k: transcript(procs[k], st, " ".join(cases[k])) for k in cases}


def run_one(st, *args: str, env=None) -> str:
    return runs_of(st, {"one": list(args)}, env)["one"]


@pytest.fixture(scope="module")
def robot():
    """Transcripts of ROBOT_RUNS on the robot of dump_support.fill_robot; none may change it."""
    with store() as st:
        fill_robot(st)
        before = segment_bytes(st.name)
        runs = runs_of(st, ROBOT_RUNS)
        assert segment_bytes(st.name) == before, "a view changed the segment"
        yield runs


def test_default_view_shows_summary_then_one_row_per_frame(robot):
    text = robot["table"]
    check_golden("table.txt", text)
    assert "exit: 0" in text
    for needle in (
        "format version 2",
        "pid <PID>",
        "alive, heartbeat 0.250 s ago",
        "<INCARNATION>",
        "6 of 16",
        "8 of 8 samples",
        "4 overwritten",
        "TF_SELF_TRANSFORM 1",
        "TF_NAN_INPUT 1",
        "TF_OLD_DATA 1",
    ):
        assert needle in text, needle


def test_table_sorted_by_name(robot):
    check_golden("table_sorted.txt", robot["table_sorted"])


def test_tree_view_draws_one_tree_per_root(robot):
    text = robot["tree"]
    check_golden("tree.txt", text)
    assert "└── odom" in text and "warning" not in text


def test_echo_prints_the_transform_like_tf2_echo(robot):
    text = robot["echo"]
    check_golden("echo.txt", text)
    assert "At time 103.100000000" in text  # tf2's latest common time: base_link's newest


def test_echo_at_a_given_time_interpolates(robot):
    text = robot["echo_time"]
    check_golden("echo_time.txt", text)
    assert "At time 102.450000000" in text and "[1.4500, 2.0000, 0.0000]" in text


def test_echo_failure_prints_tf2s_error_and_exits_8(robot):
    text = robot["echo_error"]
    check_golden("echo_error.txt", text)
    assert "exit: 8" in text and "extrapolation into the past" in text


def test_echo_repeats_at_a_rate(robot):
    text = robot["echo_rate"]
    assert "exit: 0" in text, text
    assert text.count("At time ") == 3


def _mask_delays(text: str) -> str:
    """Blank the DELAY columns of --watch: they depend on when the test process ran."""
    out, cut = [], None
    for line in text.splitlines(keepends=True):
        if line.startswith("FRAME"):
            cut = line.index("AGE(s)") + len("AGE(s)")
        elif cut is not None and not line.strip():
            cut = None
        elif cut is not None and len(line) > cut and any(c.isdigit() for c in line[cut:]):
            out.append(line[:cut] + "  <delays>\n")
            continue
        out.append(line)
    return "".join(out)


def test_watch_redraws_with_rates_and_delays(robot):
    text = robot["watch"]
    check_golden("watch.txt", _mask_delays(text))
    assert text.count("refresh ") == 2 and "SEEN(Hz)" in text and "MAX DELAY(s)" in text


def test_empty_segment_gives_readable_output():
    with store() as st:
        st.set_clock(5 * S)
        runs = runs_of(st, {"table": [], "tree": ["tree"], "yaml": ["--yaml"], "dot": ["--dot"]})
        text = "".join(runs.values())
        check_golden("empty.txt", text)
        assert "no frames yet" in text and "[]--- stderr" in text


def test_several_roots_and_a_loop_are_warned_about():
    with store() as st:
        st.set_transform("map", "odom", 1 * S, (0, 0, 0), IDENTITY, authority="a")
        st.set_transform("world", "sun", 1 * S, (0, 0, 0), IDENTITY, authority="b")
        st.set_transform("b", "a", 1 * S, (0, 0, 0), IDENTITY, authority="c")
        st.set_transform("a", "b", 1 * S, (0, 0, 0), IDENTITY, authority="c")
        st.set_transform("b", "under_the_loop", 0, (0, 0, 0), IDENTITY, static=True)
        st.set_clock(2 * S)
        text = run_one(st, "tree")
        check_golden("tree_roots_loop.txt", text)
        assert "2 separate trees (roots: map, world)" in text
        assert "frames in a loop: a -> b -> a" in text


LONG = "robot/arm_assembly/left/very_long_link_name_that_goes_on_and_on_forever_link"


def _fill_long(st) -> None:
    st.set_transform("map", LONG, 1 * S, (0, 0, 0), IDENTITY, authority="x")
    st.set_transform("map", LONG, 2 * S, (0, 0, 0), IDENTITY, authority="x")
    st.set_transform(LONG, LONG + "/child", 0, (0, 0, 0), IDENTITY, static=True)
    st.set_transform("map", "evil\x1b[31mred\nname", 0, (0, 0, 0), IDENTITY, static=True)
    st.set_transform("map", "カメラ_link", 0, (0, 0, 0), yaw(30), static=True)
    st.set_clock(3 * S)


def test_long_names_are_elided_to_fit_the_terminal_and_control_characters_escaped():
    with store(name_capacity=128) as st:
        _fill_long(st)
        text = run_one(st, env=clean_env(COLUMNS="80"))
        check_golden("long_names_80.txt", text)
        table = text.split("--- stdout\n")[1].split("\n\n")[1].split("--- stderr")[0]
        assert all(cell_width(line) <= 80 for line in table.splitlines()), table
        assert "\x1b" not in text and "evil\\x1b[31mred\\nname" in text


def test_long_names_are_kept_whole_in_a_pipe_without_columns():
    with store(name_capacity=128) as st:
        _fill_long(st)
        text = run_one(st, env=clean_env(COLUMNS=""))
        check_golden("long_names_pipe.txt", text)
        assert f"{LONG}/child" in text


def test_deep_tree_shows_depths_past_what_the_width_can_indent():
    with store(max_frames=64) as st:
        for i in range(40):
            st.set_transform(f"f{i}", f"f{i + 1}", 0, (1, 0, 0), IDENTITY, static=True)
        st.set_clock(1 * S)
        text = run_one(st, "tree", env=clean_env(COLUMNS="60"))
        check_golden("tree_deep_60.txt", text)
        body = text.split("--- stdout\n")[1].split("--- stderr")[0]
        assert all(cell_width(line) <= 60 for line in body.splitlines())
        assert "[40] f40" in text


def test_huge_tree_stays_readable_and_quick():
    """A 1000-frame chain (tf2's depth limit) and 200 siblings: every line fits, all frames show."""
    with store(max_frames=1300, ring_capacity=2, name_capacity=16) as st:
        for i in range(1000):
            st.set_transform(f"c{i}", f"c{i + 1}", 0, (0, 0, 0), IDENTITY, static=True)
        for i in range(200):
            st.set_transform("c0", f"s{i}", 0, (0, 0, 0), IDENTITY, static=True)
        env = clean_env(COLUMNS="100")
        procs = run_many({"tree": [*pinned(st), "tree"], "table": pinned(st)}, env=env)
        tree, table = procs["tree"], procs["table"]
        for proc in (tree, table):
            assert proc.returncode == 0, proc.stderr
            assert all(cell_width(line) <= 100 for line in proc.stdout.splitlines())
        assert len(tree.stdout.splitlines()) == 1201 and "[1000] c1000" in tree.stdout
        assert "1201 of 1300" in table.stdout
