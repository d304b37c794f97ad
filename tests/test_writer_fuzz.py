"""A writer attached to a damaged segment stays safe: the random loop of tests/fuzz_writer_child.py.

It runs in a child process, so that a segfault is a failure naming its seed and case instead of
killing pytest. ``SHMTF_FUZZ_SECONDS`` sets its length (default 12 s) and ``SHMTF_FUZZ_SEED``
fixes its seed (default: a fresh one, printed), ``SHMTF_FUZZ_MIN_CASES`` the cases that prove the
loop ran (tools/sanitize.sh lowers it).
"""

from __future__ import annotations

import json
import os
import random
import subprocess
import sys
from pathlib import Path

import pytest

HERE = Path(__file__).resolve().parent
CHILD = HERE / "fuzz_writer_child.py"
FUZZ_SECONDS = float(os.environ.get("SHMTF_FUZZ_SECONDS", "12"))
# proves the loop ran; a loaded 2-core machine manages ~150 in 12 s (the sanitizer build ~10x fewer)
MIN_CASES = int(os.environ.get("SHMTF_FUZZ_MIN_CASES", "40"))

import shmtf._core  # noqa: E402, F401 (a broken build fails here, never skips)


def test_writer_and_readers_never_crash_on_randomly_damaged_segments(tmp_path):
    seed = int(os.environ.get("SHMTF_FUZZ_SEED", random.SystemRandom().randrange(2**31)))
    status = tmp_path / "case.txt"
    cmd = [
        sys.executable,
        str(CHILD),
        "--seed",
        str(seed),
        "--seconds",
        str(FUZZ_SECONDS),
        "--status",
        str(status),
    ]
    print(f"writer fuzz seed {seed} ({FUZZ_SECONDS:g} s)")
    proc = subprocess.run(
        cmd, capture_output=True, text=True, timeout=FUZZ_SECONDS * 4 + 120, check=False
    )
    if proc.returncode != 0:
        case = status.read_text().strip() if status.exists() else "?"
        pytest.fail(
            f"writer fuzz child died with return code {proc.returncode} (negative: signal) "
            f"at seed {seed}, case {case}; replay: "
            f"python {CHILD.relative_to(HERE.parent)} --seed {seed} --case {case}"
            f"\n{proc.stderr[-3000:]}"
        )
    summary = json.loads(proc.stdout.strip().splitlines()[-1])
    print({k: summary[k] for k in ("cases", "calls", "answers", "errors", "kinds", "attached")})
    assert summary["cases"] >= MIN_CASES, summary
    assert summary["attached"] > 0 and summary["answers"] > 0, summary
    assert summary["errors"].get("ValueError", 0) > 0, "no out-of-range stamp was drawn"
    assert summary["unexpected"] == [], f"seed {seed}: calls raised errors outside their contract"
