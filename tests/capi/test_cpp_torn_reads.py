"""C++ readers (shmtf::Buffer) in their own processes never see a torn or mixed transform.

The writer of tests/seqlock_stress.py rewrites a self-checking chain as fast as it can (a small
ring, shuffled stamps, wrapping all the time); tests/c/torn_reader.cpp checks every C++ lookup,
exact, interpolated, latest and batched, against the derivation from its stamp.
"""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import pytest
from support.children import Child
from support.clib import compile_cpp
from support.paths import C_PROGRAMS, SUPPORT
from support.store import unique_name

SECONDS = float(os.environ.get("SHMTF_STRESS_SECONDS", "4"))


@pytest.fixture(scope="module")
def torn_reader(tmp_path_factory, clib_prefix):
    work = tmp_path_factory.mktemp("torn")
    return compile_cpp(clib_prefix, C_PROGRAMS / "torn_reader.cpp", work / "torn_reader")


def _run(torn_reader: Path, seconds: float, readers: int, skew: str = "1") -> list[dict]:
    name = unique_name()
    writer = Child(
        [sys.executable, SUPPORT / "seqlock_stress.py", "writer", "--name", name,
         "--seconds", str(seconds + 2.0)],
        name="writer", events=False,
    )  # fmt: skip
    procs: list[Child] = []
    try:
        writer.wait_line(lambda line: line.strip() == "ready", timeout=60.0)
        procs = [
            Child([torn_reader, name, str(seconds), str(i), skew], name=f"reader {i}")
            for i in range(readers)
        ]
        reports = []
        for p in procs:
            assert p.wait_exit(seconds * 4 + 60) == 0, p.why("failed")
            reports.append(json.loads(p.text("out").strip().splitlines()[-1]))
        assert writer.wait_exit(seconds * 4 + 60) == 0, writer.why("failed")
        return reports
    finally:
        for p in [writer, *procs]:
            p.kill()
        Path("/dev/shm", name).unlink(missing_ok=True)


def test_cpp_readers_never_see_a_torn_transform_while_the_writer_rewrites(torn_reader):
    reports = _run(torn_reader, SECONDS, readers=2)
    print(reports)
    assert sum(r["bad"] for r in reports) == 0, [r["example"] for r in reports]
    assert all(r["checked"] >= 1_000 for r in reports), reports


def test_cpp_torn_read_checks_fail_on_wrong_expectations(torn_reader):
    """The same run with every expected translation scaled by 1.001: the checks must all fail."""
    (report,) = _run(torn_reader, 1.0, readers=1, skew="1.001")
    assert report["checked"] == 0 and report["bad"] >= 100, report
