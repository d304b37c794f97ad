"""Nothing is left in /dev/shm after a run whose children were killed.

The writer's segment is left in place on purpose when a writer crashes (readers keep reading
it); the test harness unlinks it. Fast DDS's own shared-memory files (its transport's
segments, port queues, locks and mutexes) stay behind when a participant is killed; the
harness removes those no live process uses (``shmtf.tools.shmclean``, run by the ``procs``
fixture and ``tools.procs.stop_all``). The machine is shared, so the check is on the files
these children had open or mapped, not on the whole directory.
"""

from __future__ import annotations

import os

import pytest
from support.writer import needs_ros, wait_alive

pytestmark = [pytest.mark.slow, pytest.mark.ros, needs_ros]


def _shm_files(pid: int) -> set[str]:
    """The /dev/shm files process ``pid`` has mapped or open."""
    out = set()
    with open(f"/proc/{pid}/maps") as f:
        for line in f:
            if "/dev/shm/" in line:
                out.add(line.split("/dev/shm/", 1)[1].strip().split(" (deleted)")[0])
    for fd in os.listdir(f"/proc/{pid}/fd"):
        try:
            target = os.readlink(f"/proc/{pid}/fd/{fd}")
        except OSError:
            continue
        if target.startswith("/dev/shm/"):
            out.add(target[len("/dev/shm/") :])
    return out


def test_children_killed_mid_run_leave_nothing_in_dev_shm(procs, segment):
    from shmtf.tools.shmclean import in_use, remove_unused

    from shmtf.segment import unlink_segment

    writer = procs.writer(segment)
    pub = procs.role("pub", "shmtf_test_shm_pub")
    wait_alive(segment, writer)
    assert pub.call("wait_subs", topic="/tf", count=1)["count"] >= 1
    pub.call("tf", transforms=[["map", "base", 10**9, [1.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]]])
    used = _shm_files(writer.pid) | _shm_files(pub.pid)
    used.add(segment.lstrip("/"))  # (the writer's maps name it by its creation-time name)
    assert any(f.startswith("fastrtps_") for f in used), used  # Fast DDS used its SHM transport
    for child in (writer, pub):
        child.kill()  # SIGKILL to its process group, reaped
    unlink_segment(segment)  # what the harness does with a crashed writer's segment
    remove_unused(min_age_s=0.0)
    left = {f for f in used if os.path.exists("/dev/shm/" + f)}
    shared = in_use() & left  # in use by some other live process (another run's): not ours
    assert left - shared - {f for f in left if f.startswith("lttng-ust")} == set()
