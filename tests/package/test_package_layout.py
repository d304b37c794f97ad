"""Which side imports what: the reader never pulls in the writer, and ``import shmtf`` no ROS."""

from __future__ import annotations

import sys

import pytest
from support.children import run_child
from support.paths import REPO


def imported_after(code: str) -> set[str]:
    """Module names loaded in a fresh interpreter after running ``code``."""
    probe = code + "\nimport sys\nprint('\\n'.join(sorted(sys.modules)))\n"
    done = run_child([sys.executable, "-c", probe], timeout=120, check=True)
    return set(done.stdout.split())


def test_reader_and_its_fallback_do_not_import_the_writer():
    mods = imported_after(
        "import shmtf, shmtf.reader, shmtf.reader.fallback, shmtf.reader.buffer\n"
        "import shmtf.ingest.store"
    )
    assert "shmtf.reader.fallback" in mods
    assert not {m for m in mods if m == "shmtf.writer" or m.startswith("shmtf.writer.")}


def test_fallback_source_names_no_writer_module():
    text = (REPO / "reader" / "fallback.py").read_text()
    assert "shmtf.writer" not in text


@pytest.mark.parametrize("module", ["shmtf", "shmtf.reader", "shmtf.ingest", "shmtf.registration"])
def test_module_imports_without_rclpy(module):
    mods = imported_after(f"import {module}")
    assert module in mods
    assert "rclpy" not in mods


def test_writer_still_exports_the_store_from_the_shared_package():
    from shmtf.writer import TransformStore as WriterStore

    from shmtf.ingest import TransformStore

    assert WriterStore is TransformStore


def test_clock_kinds_and_states_come_from_the_core():
    from shmtf import _core

    # docs/format.md: clock_kind 0 system time, 1 simulated time; states 0..3
    assert (_core.CLOCK_SYSTEM, _core.CLOCK_SIM) == (0, 1)
    assert (
        _core.STATE_INITIALIZING,
        _core.STATE_OPEN,
        _core.STATE_CLOSED,
        _core.STATE_SUPERSEDED,
    ) == (0, 1, 2, 3)


def test_no_clock_kind_or_state_literals_left_in_the_package():
    offenders = []
    for path in [
        *REPO.glob("reader/*.py"),
        *REPO.glob("shmtf/**/*.py"),
        *REPO.glob("tools/dump/*.py"),
    ]:
        for n, line in enumerate(path.read_text().splitlines(), 1):
            squeezed = line.replace(" ", "")
            if (
                any(
                    s in squeezed
                    for s in (
                        '["clock_kind"])==',
                        "_CLOCK_SIM=",
                        "CLOCK_SIM=1",
                        '{0:"initializing"',
                    )
                )
                and "_core." not in line
            ):
                offenders.append(f"{path.relative_to(REPO)}:{n}: {line.strip()}")
    assert not offenders, offenders
