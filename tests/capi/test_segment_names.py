"""Segment names: C (shmtf_attach) and Python (shmtf.naming) share one limit, in bytes.

SHMTF_SEGMENT_NAME_MAX (shmtf.h, exported as ``_core.SEGMENT_NAME_MAX``) is the longest name
after its leading '/': a POSIX shared-memory name is one directory entry, whose limit is in
bytes, so a name of non-ASCII characters reaches it sooner than its length in characters says.
"""

from __future__ import annotations

import pytest
from support.clib import ask, compile_probe

from shmtf import _core
from shmtf.naming import normalize_segment_name


@pytest.fixture(scope="module")
def c_probe(tmp_path_factory, clib_prefix):
    return compile_probe(clib_prefix, tmp_path_factory.mktemp("names") / "probe_c", "c")


def _c_accepts(probe, name: str) -> bool:
    """Whether shmtf_attach takes the name (it then finds no such segment: E_NOT_FOUND)."""
    rep = ask(probe, [f"attach\t{name}"])[0]
    assert not rep.ok
    assert rep.fields[0] in ("E_NOT_FOUND", "E_USAGE"), rep.fields
    return rep.fields[0] == "E_NOT_FOUND"


def _py_accepts(name: str) -> bool:
    try:
        normalize_segment_name(name)
    except ValueError as exc:
        assert f"at most {_core.SEGMENT_NAME_MAX} bytes" in str(exc)
        return False
    return True


@pytest.mark.parametrize(
    ("nbytes", "char", "accepted"),
    [(250, "a", True), (251, "a", False), (250, "\u00e9", True), (252, "\u00e9", False)],
    ids=["250 bytes ascii", "251 bytes ascii", "250 bytes utf-8", "252 bytes utf-8"],
)
def test_c_and_python_take_segment_names_of_at_most_the_limit_in_bytes(
    c_probe, nbytes, char, accepted
):
    assert _core.SEGMENT_NAME_MAX == 250
    prefix = "shmtf_nc__"  # never created: the probe's attach finds no such segment
    name = prefix + char * ((nbytes - len(prefix)) // len(char.encode()))
    assert len(name.encode()) == nbytes
    assert _py_accepts(name) is accepted
    assert _py_accepts("/" + name) is accepted  # the leading slash does not count
    assert _c_accepts(c_probe, name) is accepted
