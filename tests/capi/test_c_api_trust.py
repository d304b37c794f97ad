"""The C API's attach runs the same file-trust check as Python (core/trust.c).

``shmtf_attach`` refuses what ``shmtf.Buffer`` refuses, with the same words: another account's
copy of a segment, a world-writable one, a FIFO (without blocking) or a symbolic link.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import subprocess

import pytest
from shmtf.writer import TransformStore
from support.clib import ask, compile_probe, have_compilers
from support.store import S, unique_name

import shmtf

OTHER = 4242
SHM = "/dev/shm"
CAPS = {"max_frames": 8, "ring_capacity": 4, "name_capacity": 32, "heartbeat_hz": 0}

pytestmark = [
    pytest.mark.skipif(not have_compilers(), reason="needs cmake, gcc and g++"),
    pytest.mark.skipif(
        os.geteuid() != 0 or shutil.which("setpriv") is None, reason="needs root and setpriv"
    ),
]


@pytest.fixture(scope="module")
def probe(tmp_path_factory, clib_prefix):
    """The C probe (tests/c/probe.c) built against an installed libshmtf."""
    return compile_probe(clib_prefix, tmp_path_factory.mktemp("probes") / "probe_c", "c")


def attach(probe, name: str) -> tuple[str, str]:
    """(status name, last error) of the probe's shmtf_attach(name)."""
    rep = ask(probe, [f"attach\t{name}"])[0]
    return ("OK", "") if rep.ok else (rep.fields[0], rep.message)


@pytest.fixture
def segment():
    """A valid segment's path and name, its writer closed (so the file can be copied)."""
    name = unique_name()
    store = TransformStore.create(name, **CAPS)
    store.set_transform("map", "base_link", S, (1.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0))
    store.close()
    yield os.path.join(SHM, name), name
    for entry in os.listdir(SHM):
        if entry.startswith(name):
            with contextlib.suppress(OSError):
                os.unlink(os.path.join(SHM, entry))


def test_c_attach_refuses_another_accounts_copy_as_python_does(probe, segment):
    path, name = segment
    assert attach(probe, name)[0] == "OK"
    subprocess.run(
        [
            "setpriv",
            f"--reuid={OTHER}",
            f"--regid={OTHER}",
            "--clear-groups",
            "cp",
            path,
            path + ".copy",
        ],
        check=True,
        timeout=30,
    )
    status, text = attach(probe, name + ".copy")
    assert status == "E_CORRUPT" and f"owned by uid {OTHER}" in text
    with pytest.raises(shmtf.SegmentUntrustedError) as err:
        shmtf.Buffer(name=name + ".copy", timeout=0)
    assert str(err.value) == text  # one check, one message


def test_c_attach_refuses_a_world_writable_segment_a_fifo_and_a_symlink(probe, segment):
    path, name = segment
    os.chmod(path, 0o666)
    status, text = attach(probe, name)
    assert status == "E_CORRUPT" and "mode 0666 lets others write it" in text
    os.chmod(path, 0o644)
    os.mkfifo(path + ".fifo", 0o644)
    status, text = attach(probe, name + ".fifo")  # returns at once: the open does not block
    assert status == "E_CORRUPT" and "a FIFO, not a regular file" in text
    os.symlink(path, path + ".link")
    status, text = attach(probe, name + ".link")
    assert status == "E_CORRUPT" and "a symbolic link" in text


def test_c_attach_under_an_address_space_limit_names_the_size(probe):
    name = unique_name()
    store = TransformStore.create(name, heartbeat_hz=0)  # 37.9 MB
    try:
        out = subprocess.run(
            ["sh", "-c", f'ulimit -v 30000 && exec "{probe}"'],  # 30 MB for the whole program
            input=f"attach\t{name}\n",
            capture_output=True,
            text=True,
            timeout=60,
            check=False,
        )
        assert "E_SYSTEM" in out.stdout, out.stdout + out.stderr
        assert "37.9 MB of address space" in out.stdout and "ulimit -v" in out.stdout
    finally:
        store.close()
        store.unlink()
