"""The C core builds for aarch64 (NVIDIA Orin) and its seqlock uses real acquire/release."""

from __future__ import annotations

import re
import shutil

import pytest
from support.children import run_child
from support.paths import DEV_TOOLS

SCRIPT = DEV_TOOLS / "check-aarch64.sh"


@pytest.mark.skipif(
    shutil.which("aarch64-linux-gnu-gcc") is None, reason="no aarch64 cross compiler"
)
def test_core_cross_compiles_for_aarch64_with_acquire_and_release_instructions():
    out = run_child(["bash", SCRIPT], timeout=600, check=True).stdout
    lookup = re.search(r"lookup\.o: (.*)", out).group(1)
    store = re.search(r"store\.o: (.*)", out).group(1)
    # readers: acquire loads of seq and acquire fences; writer: release stores and fences
    assert "ldar" in lookup and "dmb" in lookup
    assert "stlr" in store and "dmb" in store
