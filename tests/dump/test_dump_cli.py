"""shmtf-dump as a command: exit codes, read-only access, terminals, colour, names, help."""

from __future__ import annotations

import fcntl
import json
import os
import pty
import re
import signal
import struct
import sys
import termios

import pytest
from shmtf.tools.dump.errors import ExitCode
from shmtf.tools.dump.term import cell_width
from support.children import Child, python_module, run_child
from support.dump import (
    IDENTITY,
    OFF_VERSION,
    S,
    clean_env,
    dump_child,
    fill_robot,
    make_stale,
    pinned,
    poke,
    run_dump,
    run_many,
    segment_bytes,
    store,
    unique_name,
)

# ---------------------------------------------------------------------- exit codes


def test_exit_0_with_a_live_writer():
    with store(heartbeat_hz=20) as st:
        fill_robot(st)
        proc = run_dump("--segment", st.name)
        assert proc.returncode == ExitCode.OK == 0, proc.stderr
        assert "alive" in proc.stdout and proc.stderr == ""


def test_exit_3_when_the_segment_is_missing_says_how_to_start_the_writer():
    name = unique_name()
    procs = run_many(
        {
            "text": ["--segment", name],
            "json": ["--segment", name, "--json"],
            "tree": ["--segment", name, "tree"],
        }
    )
    for proc in procs.values():
        assert proc.returncode == ExitCode.NOT_FOUND == 3
        assert "shmtf-writer" in proc.stderr and f"/{name}" in proc.stderr
    doc = json.loads(procs["json"].stdout)
    assert doc["view"] == "error" and doc["error"]["kind"] == "not_found"
    assert doc["exit_code"] == 3 and "shmtf-writer" in doc["error"]["message"]


def test_exit_3_names_where_the_default_name_came_from():
    env = clean_env(ROS_DOMAIN_ID="187")
    proc = run_dump(env=env)
    if proc.returncode != 3:
        pytest.skip("a segment for domain 187 exists on this machine")
    assert "'/shmtf_domain_187'" in proc.stderr and "ROS_DOMAIN_ID=187" in proc.stderr


def test_exit_4_when_the_writer_is_stale():
    with store() as st:
        fill_robot(st)
        make_stale(st.name, 5.0)
        procs = run_many(
            {
                "text": ["--segment", st.name],
                "yaml": ["--segment", st.name, "--yaml"],
                "json": ["--segment", st.name, "--json"],
            }
        )
        stale = re.compile(r"stale: no heartbeat for \d+\.\d s")
        for proc in procs.values():
            assert proc.returncode == ExitCode.STALE == 4
        for run in ("text", "yaml"):  # text views warn on stderr; --json in its document
            assert stale.search(procs[run].stderr), procs[run].stderr
        assert "stale" in procs["text"].stdout and "odom:" in procs["yaml"].stdout  # data shown
        doc = json.loads(procs["json"].stdout)
        assert doc["segment"]["writer"]["status"] == "stale" and stale.search(doc["warnings"][0])


def test_exit_5_when_the_writer_stopped_cleanly():
    import shmtf.writer as writer

    st = writer.TransformStore.create(unique_name(), heartbeat_hz=0, max_frames=8, ring_capacity=4)
    try:
        st.set_transform("map", "odom", 1 * S, (0, 0, 0), IDENTITY)
        st.close()
        proc = run_dump("--segment", st.name, "echo", "map", "odom")
        assert proc.returncode == ExitCode.CLOSED == 5
        assert "At time 1.000000000" in proc.stdout and "closed" in proc.stderr
    finally:
        st.unlink()


def test_exit_6_when_the_segment_is_corrupt():
    with store() as st:
        fill_robot(st)
        poke(st.name, 0, b"NOTSHMTF")
        proc = run_dump("--segment", st.name)
        assert proc.returncode == ExitCode.CORRUPT == 6
        assert "magic" in proc.stderr and proc.stdout == ""


def test_exit_4_for_a_segment_left_half_created():
    """An object of size 0 is a segment its writer has not sized yet; one that stays so is dead."""
    import posix_ipc

    name = "/" + unique_name()
    shm = posix_ipc.SharedMemory(name, flags=posix_ipc.O_CREX, size=0)
    try:
        proc = run_dump("--segment", name)
        assert proc.returncode == ExitCode.STALE, proc.stderr
        assert "being created" in proc.stderr and "shmtf-writer" in proc.stderr
    finally:
        shm.close_fd()
        shm.unlink()


def test_exit_7_for_another_format_version_names_both_versions():
    with store() as st:
        fill_robot(st)
        poke(st.name, OFF_VERSION, struct.pack("<I", 3))
        procs = run_many({"text": ["--segment", st.name], "json": ["--segment", st.name, "--json"]})
        for proc in procs.values():
            assert proc.returncode == ExitCode.VERSION == 7
            assert "format version 3" in proc.stderr and "reads version 2" in proc.stderr
        assert json.loads(procs["json"].stdout)["error"]["kind"] == "version"


def test_exit_8_when_echo_cannot_compute_the_transform():
    with store() as st:
        fill_robot(st)
        proc = run_dump(*pinned(st), "echo", "map", "nowhere")
        assert proc.returncode == ExitCode.NO_TRANSFORM == 8
        assert "LookupException" in proc.stderr and proc.stdout == ""


BAD_COMMAND_LINES = {
    "two formats": ["--json", "--yaml"],
    "render without dot": ["--render", "x.pdf"],
    "echo without source": ["echo", "map"],
    "echo as yaml": ["echo", "map", "odom", "--yaml"],
    "watch a tree": ["tree", "--watch"],
    "watch as dot": ["--watch", "--dot"],
    "zero interval": ["--interval", "0"],
    "a time in words": ["echo", "a", "b", "--time", "yesterday"],
    "a slash in the name": ["--segment", "a/b"],
    "unknown option": ["--no-such-option"],
}


def test_exit_2_for_a_bad_command_line():
    procs = run_many(BAD_COMMAND_LINES)
    for case, proc in procs.items():
        assert proc.returncode == ExitCode.USAGE == 2, case
        assert "usage:" in proc.stderr and "Traceback" not in proc.stderr, case


def test_exit_2_for_a_bad_ros_domain_id():
    proc = run_dump(env=clean_env(ROS_DOMAIN_ID="seven"))
    assert proc.returncode == 2 and "ROS_DOMAIN_ID" in proc.stderr


def test_exit_1_when_render_has_no_graphviz(tmp_path):
    with store() as st:
        fill_robot(st)
        env = clean_env(PATH=os.path.dirname(sys.executable))  # a PATH without dot
        proc = run_dump(*pinned(st), "--dot", "--render", str(tmp_path / "f.pdf"), env=env)
        assert proc.returncode == ExitCode.ERROR == 1
        assert "Graphviz" in proc.stderr and "apt install graphviz" in proc.stderr


# ---------------------------------------------------------------------- read-only, always


def test_no_view_writes_to_the_segment():
    """Byte for byte the same after every view (the store has no heartbeat thread)."""
    with store() as st:
        fill_robot(st)
        before = segment_bytes(st.name)
        args = pinned(st)
        runs = {
            "table": [],
            "tree": ["tree"],
            "json": ["--json"],
            "yaml": ["--yaml"],
            "dot": ["--dot"],
            "echo": ["echo", "odom", "laser", "--rate", "100", "--count", "3"],
            "watch": ["--watch", "--count", "3", "--interval", "0.01"],
            "tree_json": ["tree", "--json"],
        }
        procs = run_many({k: [*args, *v] for k, v in runs.items()})
        assert {k: p.returncode for k, p in procs.items()} == dict.fromkeys(runs, 0)
        assert segment_bytes(st.name) == before


def _read(path: str) -> str:
    with open(path) as f:
        return f.read()


def test_the_mapping_and_descriptor_are_read_only_and_ctrl_c_ends_watch():
    with store() as st:
        fill_robot(st)
        with dump_child(*pinned(st), "--watch", "--interval", "0.05") as proc:
            proc.next_line()
            maps = [
                line
                for line in _read(f"/proc/{proc.pid}/maps").splitlines()
                if st.name.lstrip("/") in line
            ]
            # between refreshes the segment may be unmapped; what is mapped is never writable
            assert all(line.split()[1].startswith("r-") for line in maps), maps
            proc.signal(signal.SIGINT)
            code = proc.wait_exit(20.0)
        err = "\n".join(proc.err)
        assert code == 0, err
        assert "Traceback" not in err


def test_echo_opens_the_segment_read_only():
    with store() as st:
        fill_robot(st)
        with dump_child(*pinned(st), "echo", "odom", "laser", "--rate", "20") as proc:
            proc.next_line()
            shm = f"/dev/shm/{st.name.lstrip('/')}"
            fds = [
                fd
                for fd in os.listdir(f"/proc/{proc.pid}/fd")
                if os.path.realpath(f"/proc/{proc.pid}/fd/{fd}") == shm
            ]
            assert fds, "echo keeps the segment open while it repeats"
            for fd in fds:
                flags = _read(f"/proc/{proc.pid}/fdinfo/{fd}").split("flags:")[1].split()[0]
                assert int(flags, 8) & os.O_ACCMODE == os.O_RDONLY
            maps = [line for line in _read(f"/proc/{proc.pid}/maps").splitlines() if shm in line]
            assert maps and all(line.split()[1] == "r--s" for line in maps), maps
            proc.signal(signal.SIGINT)
            code = proc.wait_exit(20.0)
        assert code == 0, proc.output()


# ---------------------------------------------------------------------- terminals and colour


def test_colour_follows_no_color_force_color_and_the_flag():
    with store() as st:
        fill_robot(st)
        make_stale(st.name)  # so that there is something red to draw
        args = ["--segment", st.name]
        results = run_many(
            {
                "pipe": (args, clean_env()),
                "force": (args, clean_env(FORCE_COLOR="1")),
                "force0": (args, clean_env(FORCE_COLOR="0")),
                "no_color_wins": (args, clean_env(FORCE_COLOR="1", NO_COLOR="1")),
                "flag_wins": ([*args, "--color", "always"], clean_env(NO_COLOR="1")),
                "flag_never": ([*args, "--color", "never"], clean_env(FORCE_COLOR="1")),
            }
        )
        coloured = {k: "\x1b[" in p.stdout + p.stderr for k, p in results.items()}
        assert coloured == {
            "pipe": False,
            "force": True,
            "force0": False,
            "no_color_wins": False,
            "flag_wins": True,
            "flag_never": False,
        }


def test_columns_sets_the_width():
    with store(name_capacity=128) as st:
        fill_robot(st)
        st.set_transform(
            "laser",
            "a_frame_name_long_enough_to_need_eliding_at_sixty_columns",
            0,
            (0, 0, 0),
            IDENTITY,
            static=True,
        )
        proc = run_dump(*pinned(st), env=clean_env(COLUMNS="60"))
        assert proc.returncode == 0
        assert all(cell_width(line) <= 60 for line in proc.stdout.splitlines()), proc.stdout


def test_on_a_terminal_colour_is_on_and_the_width_is_the_terminals():
    with store(name_capacity=128) as st:
        fill_robot(st)
        master, slave = pty.openpty()
        fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 40, 70, 0, 0))
        proc = Child(
            python_module("shmtf.tools.dump", *pinned(st)), stdout=slave, env=clean_env(COLUMNS="")
        )
        try:
            os.close(slave)
            chunks = []
            while True:
                try:
                    data = os.read(master, 65536)
                except OSError:  # EIO: the child closed the terminal
                    break
                if not data:
                    break
                chunks.append(data)
            code = proc.wait_exit(20.0)
        finally:
            os.close(master)
            proc.kill()
        text = b"".join(chunks).decode()
        assert code == 0, proc.output()
        assert "\x1b[" in text
        plain = [line for line in text.replace("\r", "").splitlines() if "\x1b" not in line]
        assert plain and all(cell_width(line) <= 70 for line in plain)


# ---------------------------------------------------------------------- names and help


def test_shmtf_segment_chooses_the_default_segment():
    with store() as st:
        fill_robot(st)
        hb = pinned(st)[2:]
        proc = run_dump(*hb, env=clean_env(SHMTF_SEGMENT=st.name.lstrip("/")))
        assert proc.returncode == 0 and st.name in proc.stdout


def test_help_reads_well():
    procs = run_many({"main": ["--help"], "echo": ["echo", "--help"], "tree": ["tree", "--help"]})
    assert all(p.returncode == 0 for p in procs.values())
    main = procs["main"].stdout
    for needle in (
        "shmtf-dump [OPTIONS] [table]",
        "tree",
        "echo TARGET SOURCE",
        "exit codes:",
        "3  no segment",
        "NO_COLOR",
        "--watch",
        "--json",
        "--yaml",
        "--dot",
        "--render",
        "--segment",
    ):
        assert needle in main, needle
    assert "--now-mono" not in main  # a test hook, hidden
    assert "--time T" in procs["echo"].stdout and "--rate HZ" in procs["echo"].stdout
    assert "--timeout S" in procs["echo"].stdout and "notify word" in procs["echo"].stdout
    assert "notify word" in procs["main"].stdout and "examples:" in procs["main"].stdout
    assert "--yaml" not in procs["echo"].stdout  # echo's help lists what echo takes


def test_console_script_is_installed():
    script = os.path.join(os.path.dirname(sys.executable), "shmtf-dump")
    if not os.path.exists(script):
        pytest.skip("shmtf-dump is not installed in this environment")
    proc = run_child([script, "--help"], timeout=30)
    assert proc.returncode == 0 and "exit codes:" in proc.stdout
