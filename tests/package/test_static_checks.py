"""The repository passes its own static checks (tools/dev/check.sh).

ruff lints the package, the tests and the benchmarks and checks the tests' and benchmarks'
formatting; mypy --strict checks the package.
"""

from __future__ import annotations

import importlib.util

import pytest
from support.children import run_child
from support.paths import DEV_TOOLS

CHECK = DEV_TOOLS / "check.sh"


@pytest.mark.skipif(
    importlib.util.find_spec("mypy") is None or importlib.util.find_spec("ruff") is None,
    reason="ruff and mypy are in the test extra",
)
def test_package_tests_and_benches_are_ruff_clean_and_the_package_mypy_strict_clean():
    done = run_child(["bash", CHECK], timeout=600)
    assert done.returncode == 0, done.stdout[-4000:] + done.stderr[-2000:]
