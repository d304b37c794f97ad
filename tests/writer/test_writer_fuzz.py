"""A writer attached to a damaged segment stays safe: the random loop of fuzz_writer_child.py.

It runs in a child process, so that a segfault is a failure naming its seed and case instead of
killing pytest. ``SHMTF_FUZZ_SECONDS`` sets its length (default 12 s) and ``SHMTF_FUZZ_SEED``
fixes its seed (default: a fresh one, printed), ``SHMTF_FUZZ_MIN_CASES`` the cases that prove the
loop ran (tools/dev/sanitize.sh lowers it).
"""

from __future__ import annotations

import os

from support.fuzz import run_fuzz_child
from support.paths import SUPPORT

CHILD = SUPPORT / "fuzz_writer_child.py"
# proves the loop ran; a loaded 2-core machine manages ~150 in 12 s (the sanitizer build ~10x fewer)
MIN_CASES = int(os.environ.get("SHMTF_FUZZ_MIN_CASES", "40"))

import shmtf._core  # noqa: E402, F401 (a broken build fails here, never skips)


def test_writer_and_readers_never_crash_on_randomly_damaged_segments(tmp_path):
    seed, summary = run_fuzz_child(CHILD, "writer fuzz", tmp_path)
    print({k: summary[k] for k in ("cases", "calls", "answers", "errors", "kinds", "attached")})
    assert summary["cases"] >= MIN_CASES, summary
    assert summary["attached"] > 0 and summary["answers"] > 0, summary
    assert summary["errors"].get("ValueError", 0) > 0, "no out-of-range stamp was drawn"
    assert summary["unexpected"] == [], f"seed {seed}: calls raised errors outside their contract"
