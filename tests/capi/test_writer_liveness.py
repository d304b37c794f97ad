"""The writer's liveness has one owner, the C core (liveness.c), and C and Python agree.

shmtf_get_writer_status (the C API) and shmtf.reader.health (Python's snapshot, Buffer) both
take the decision from liveness.c: the state word first, then the heartbeat's age against
SHMTF_WRITER_STALE_NS. Checked on real segments in /dev/shm whose state and heartbeat are
set by hand, read by the C probe in its own process and by Python.
"""

from __future__ import annotations

import mmap
import os
import struct
import time
from pathlib import Path

import pytest
from shmtf.reader import health
from support.clib import ask, compile_probe
from support.store import unique_name

from shmtf import _core


@pytest.fixture(scope="module")
def c_probe(tmp_path_factory, clib_prefix):
    return compile_probe(clib_prefix, tmp_path_factory.mktemp("liveness") / "probe_c", "c")


def _segment_file(state: int, heartbeat_age_s: float) -> str:
    """A formatted segment in /dev/shm with this state word and a heartbeat this old."""
    size = _core.segment_size(4, 32, 4)
    mem = mmap.mmap(-1, size)  # page-aligned, as a mapping is
    _core.format(mem, 4, 4, 32, 10**9, 1, os.getpid(), time.time_ns())
    beat = time.monotonic_ns() - int(heartbeat_age_s * 1e9)
    struct.pack_into("<Q", mem, _core.HEADER_OFFSETS["heartbeat_mono_ns"], beat)
    struct.pack_into("<I", mem, _core.HEADER_OFFSETS["state"], state)
    name = unique_name()
    Path("/dev/shm", name).write_bytes(bytes(mem))
    mem.close()
    return name


@pytest.mark.parametrize(
    ("state", "age_s", "expected"),
    [
        (_core.STATE_OPEN, 0.1, "alive"),
        (_core.STATE_OPEN, 5.0, "stale"),
        (_core.STATE_CLOSED, 0.1, "closed"),
        (_core.STATE_CLOSED, 5.0, "closed"),
        (_core.STATE_INITIALIZING, 5.0, "starting"),
    ],
)
def test_c_and_python_tell_the_same_writer_liveness(c_probe, state, age_s, expected):
    name = _segment_file(state, age_s)
    try:
        rep = ask(c_probe, [f"attach\t{name}", "status"])
        assert rep[0].ok, rep[0].fields
        assert rep[1].fields[0] == expected
        assert health.snapshot(name).status.value == expected
    finally:
        os.unlink(Path("/dev/shm", name))


def test_python_writer_status_is_the_cores_decision():
    assert health.STALE_AFTER_S * 1e9 == _core.WRITER_STALE_NS
    limit = _core.WRITER_STALE_NS
    for state in range(5):
        for age_ns in (0, limit - 1, limit, limit + 1, 10 * limit):
            code = _core.writer_liveness(state, age_ns)
            assert (
                health.writer_status(state, age_ns / 1e9).value == _core.WRITER_LIVENESS_NAMES[code]
            )
    assert _core.writer_liveness(_core.STATE_OPEN, limit) == 0  # at the limit: still alive
    assert _core.writer_liveness(_core.STATE_OPEN, limit + 1) == 1
    assert _core.writer_liveness(_core.STATE_SUPERSEDED, 0) == 3
