"""Running a fuzz child process (tests/support/fuzz_*_child.py) and reading its summary.

A child draws damaged segments from a seed for a number of seconds and prints a JSON summary
as its last line. A child that dies (a crash is a signal) fails the test with its seed, the
case it was in and the command that replays that case.
"""

from __future__ import annotations

import json
import os
import random
import sys
from pathlib import Path
from typing import Any

import pytest

from support.children import run_child
from support.paths import TESTS

#: ``SHMTF_FUZZ_SECONDS``: how long each fuzz child runs.
FUZZ_SECONDS = float(os.environ.get("SHMTF_FUZZ_SECONDS", "12"))


def run_fuzz_child(child: Path, what: str, tmp_path: Path) -> tuple[int, dict[str, Any]]:
    """Run ``child`` with a fresh seed (or ``SHMTF_FUZZ_SEED``); return the seed and summary."""
    seed = int(os.environ.get("SHMTF_FUZZ_SEED", random.SystemRandom().randrange(2**31)))
    status = tmp_path / "case.txt"
    cmd = [sys.executable, str(child), "--seed", str(seed), "--seconds", str(FUZZ_SECONDS),
           "--status", str(status)]  # fmt: skip
    print(f"{what} seed {seed} ({FUZZ_SECONDS:g} s)")
    proc = run_child(cmd, timeout=FUZZ_SECONDS * 4 + 120)
    if proc.returncode != 0:
        case = status.read_text().strip() if status.exists() else "?"
        pytest.fail(
            f"{what} child died with return code {proc.returncode} (negative: signal) "
            f"at seed {seed}, case {case}; replay: "
            f"python {child.relative_to(TESTS.parent)} --seed {seed} --case {case}"
            f"\n{proc.stderr[-3000:]}"
        )
    return seed, json.loads(proc.stdout.strip().splitlines()[-1])
