"""The C floor of the writer benches: ``bench/rcl_floor.c``, built once per run.

A C subscriber of /tf over rcl that takes every message in the rmw's new-message callback, as
the writer's C loop does, and does nothing else (or, with ``--latency``, times each message's
arrival): what DDS and rcl cost on this machine before shmtf does anything.
"""

from __future__ import annotations

import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent

__all__ = ["build_rcl_floor", "rcl_floor"]


def build_rcl_floor(out_dir: Path) -> Path:
    """Compile bench/rcl_floor.c against this venv's rcl and tf2_msgs; return the program.

    The wheels' interface libraries reference libpython's symbols without linking it, so the
    program links libpython too; it runs with the venv's LD_LIBRARY_PATH (which the wheels'
    bootstrapper gives this process, and so its children).
    """
    import subprocess
    import sysconfig

    prefix = Path(sys.prefix)
    pylib = sysconfig.get_config_var("LIBDIR")
    ver = sysconfig.get_config_var("LDVERSION")
    incs = [
        f"-I{d}"
        for d in sorted((prefix / "include").iterdir())
        if d.is_dir() and not d.name.startswith("python")
    ]
    out = out_dir / "rcl_floor"
    cmd = [
        "gcc",
        "-O2",
        "-std=c11",
        "-Wall",
        "-Wextra",
        str(HERE / "rcl_floor.c"),
        *incs,
        f"-L{prefix / 'lib'}",
        f"-Wl,-rpath,{prefix / 'lib'}",
        "-Wl,--allow-shlib-undefined",
        "-lrcl",
        "-lrmw",
        "-lrcutils",
        "-ltf2_msgs__rosidl_typesupport_c",
        "-lrosidl_runtime_c",
        f"-L{pylib}",
        f"-Wl,-rpath,{pylib}",
        "-Wl,--no-as-needed",
        f"-lpython{ver}",
        "-o",
        str(out),
    ]
    res = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if res.returncode:
        raise SystemExit(f"cannot build the rcl floor:\n{res.stderr[-3000:]}")
    return out


_FLOOR: list[Path] = []


def rcl_floor() -> Path:
    """The floor program, built once per run into a temporary directory."""
    if not _FLOOR:
        import atexit
        import shutil
        import tempfile

        work = Path(tempfile.mkdtemp(prefix="shmtf-rcl-floor-"))
        atexit.register(shutil.rmtree, work, True)
        _FLOOR.append(build_rcl_floor(work))
    return _FLOOR[0]
