"""The demo end to end: a real shmtf-writer, the simulated robot and a reader, for about 5 s."""

from __future__ import annotations

import os
import sys

import pytest
from support.children import run_child


def _ros_missing() -> str | None:
    try:
        import rclpy  # noqa: F401
        import tf2_msgs.msg  # noqa: F401
    except (ImportError, OSError) as exc:
        return f"rclpy/tf2_msgs not importable ({exc}); run tools/dev/bootstrap.sh"
    return None


def _processes_mentioning(text: str) -> list[str]:
    found = []
    for pid in filter(str.isdigit, os.listdir("/proc")):
        try:
            with open(f"/proc/{pid}/cmdline", "rb") as f:
                cmdline = f.read().replace(b"\0", b" ").decode(errors="replace")
        except OSError:
            continue
        if text in cmdline and int(pid) != os.getpid():
            found.append(f"{pid}: {cmdline}")
    return found


@pytest.mark.skipif(_ros_missing() is not None, reason=str(_ros_missing()))
def test_demo_looks_transforms_up_and_leaves_nothing_running():
    segment = f"/shmtf_test_demo_{os.getpid()}"
    done = run_child(
        [sys.executable, "-m", "shmtf.tools.demo", "--duration", "5", "--segment", segment],
        timeout=120,
    )
    out = done.stdout
    assert done.returncode == 0, out + done.stderr
    assert "map<-base_link" in out and "lookup_many" in out
    assert " lookups, 0 failed" in out
    assert "writer alive" in out or "shmtf-dump" in out
    last = out.rstrip().splitlines()[-1]
    assert last.startswith("stopped writer, simrobot, reader; no process left"), last
    assert _processes_mentioning(segment) == []
    assert not os.path.exists(f"/dev/shm/{segment.lstrip('/')}")
