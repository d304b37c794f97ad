"""The core under AddressSanitizer and UndefinedBehaviorSanitizer: tools/dev/sanitize.sh, briefly.

The script builds the extension with ``-fsanitize=address,undefined`` apart from the normal build
and runs the misuse tests, both fuzzers (3 s each here) and the torn-read stress on it; any
sanitizer report fails the process it happens in. This test is skipped only when the compiler
cannot build with sanitizers (the script exits 77), and it says so. ``SHMTF_SANITIZE_SECONDS``
lengthens the fuzzers; a developer runs ``bash tools/dev/sanitize.sh`` for the longer default set.
"""

from __future__ import annotations

import os

import pytest
from support.children import run_child
from support.paths import DEV_TOOLS

SECONDS = os.environ.get("SHMTF_SANITIZE_SECONDS", "3")


def test_misuse_fuzz_and_stress_pass_under_address_and_undefined_behaviour_sanitizers():
    proc = run_child(
        ["bash", DEV_TOOLS / "sanitize.sh", "--quick", "--seconds", SECONDS], timeout=1200
    )
    if proc.returncode == 77:
        pytest.skip(f"the C compiler cannot build with sanitizers: {proc.stderr.strip()[-300:]}")
    assert proc.returncode == 0, (
        f"tools/dev/sanitize.sh failed (return code {proc.returncode}):\n"
        f"{proc.stdout[-6000:]}\n{proc.stderr[-3000:]}"
    )
    assert " passed" in proc.stdout and "failed" not in proc.stdout
