"""Two writers started at the same moment on one segment: one wins, the other exits cleanly.

The loser must raise ``WriterRunningError`` naming the winner's pid (``shmtf-writer`` maps it to
exit code 3), and must never unlink the winner's name. Each pair is two processes forked from
this one (no interpreter start-up, no ROS: the race is in segment creation), released together
through a pipe. Half of the pairs start on a fresh name, half on the segment a dead writer of the
previous pair left behind (the replacement path).
"""

from __future__ import annotations

import contextlib
import os
import select

from shmtf.writer import TransformStore
from support.store import unique_name

import shmtf
from shmtf.segment import unlink_segment

PAIRS = 500
CAPS = {"max_frames": 4, "ring_capacity": 2, "name_capacity": 8, "heartbeat_hz": 0}
_PID_OFFSET = 64


def _contender(name: str, go: int, report: int, leave: int) -> None:
    """A forked child: wait for the start, try to create, report, and (winner) hold it."""
    code = 0
    try:
        os.read(go, 1)
        try:
            store = TransformStore.create(name, **CAPS)
        except shmtf.WriterRunningError as exc:
            os.write(report, f"L {os.getpid()} {exc}\n".encode())
        except BaseException as exc:
            os.write(report, f"E {os.getpid()} {type(exc).__name__}: {exc}\n".encode())
        else:
            os.write(report, f"W {os.getpid()}\n".encode())
            os.read(leave, 1)  # live until the parent has checked the name
            del store  # dies holding the segment: the next pair may replace a dead writer's
    except BaseException:
        code = 1
    os._exit(code)


def _read_lines(fd: int, n: int, timeout_s: float = 20.0) -> list[str]:
    data = b""
    while data.count(b"\n") < n:
        ready, _, _ = select.select([fd], [], [], timeout_s)
        if not ready:
            raise AssertionError(f"contenders did not report in time: {data!r}")
        chunk = os.read(fd, 4096)
        if not chunk:
            break
        data += chunk
    return data.decode().splitlines()


def _header_pid(name: str) -> int:
    with open("/dev/shm/" + name.lstrip("/"), "rb") as f:
        head = f.read(72)
    assert head[:8] == b"SHMTFSEG", "the name points at something that is not a complete segment"
    return int.from_bytes(head[_PID_OFFSET : _PID_OFFSET + 4], "little")


def test_two_writers_started_at_once_one_wins_and_the_loser_names_it_and_unlinks_nothing():
    name = unique_name()
    failures: list[str] = []
    try:
        for i in range(PAIRS):
            if i % 2 == 0:
                unlink_segment(name)  # odd pairs race over the dead writer's segment instead
            go_r, go_w = os.pipe()
            rep_r, rep_w = os.pipe()
            leave_r, leave_w = os.pipe()
            pids = []
            for _ in range(2):
                pid = os.fork()
                if pid == 0:
                    _contender(name, go_r, rep_w, leave_r)
                pids.append(pid)
            os.write(go_w, b"gg")
            try:
                lines = _read_lines(rep_r, 2)
                kinds = sorted(line.split(" ", 2)[0] for line in lines)
                winner = [int(line.split()[1]) for line in lines if line.startswith("W ")]
                loser = [line for line in lines if line.startswith("L ")]
                if kinds != ["L", "W"]:
                    failures.append(f"pair {i}: {lines}")
                elif f"pid {winner[0]}" not in loser[0]:
                    failures.append(f"pair {i}: the loser does not name the winner: {lines}")
                elif _header_pid(name) != winner[0]:
                    failures.append(f"pair {i}: the name is not the winner's after the loser left")
            finally:
                os.write(leave_w, b"xx")
                for pid in pids:
                    os.waitpid(pid, 0)
                for fd in (go_r, go_w, rep_r, rep_w, leave_r, leave_w):
                    os.close(fd)
            if len(failures) > 5:
                break
        assert failures == [], failures
        base = name.lstrip("/")
        left = [f for f in os.listdir("/dev/shm") if f.startswith(base) and f != base]
        assert left == [], f"half-made incarnations left in /dev/shm: {left}"
    finally:
        with contextlib.suppress(Exception):
            unlink_segment(name)
