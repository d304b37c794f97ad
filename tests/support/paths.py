"""Where things are, for the tests: the one owner of the repository's and the tests' paths."""

from __future__ import annotations

from pathlib import Path

SUPPORT = Path(__file__).resolve().parent
"""tests/support/: the shared harnesses, and the child scripts that tests start."""
TESTS = SUPPORT.parent
"""tests/: the rooms (core, reader, writer, dump, tf2, capi, package) and their data."""
REPO = TESTS.parent
"""The repository's root."""
GOLDEN = TESTS / "golden"
"""The golden segments of docs/format.md, and the golden outputs of shmtf-dump."""
C_PROGRAMS = TESTS / "capi" / "c"
"""The C and C++ programs that the C API tests build."""
DEV_TOOLS = REPO / "tools" / "dev"
"""The developer scripts: bootstrap, static checks, sanitizer build, aarch64 check."""
