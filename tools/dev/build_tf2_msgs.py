#!/usr/bin/env python3
"""Build and install shmtf's own ``tf2_msgs`` interface package into a Python environment.

The ROS 2 Jazzy wheels on PyPI ship rclpy and geometry_msgs but no ``tf2_msgs``. This script
builds the one-message interface package in ``tools/dev/ros_interfaces/tf2_msgs`` with CMake and
installs it into the running interpreter's prefix (normally the project's ``.venv``), so that
nothing is needed at run time beyond that interpreter:

* the Python package lands in ``<prefix>/lib/python3.X/site-packages/tf2_msgs``;
* the shared libraries land in ``<prefix>/lib``, which the wheels' ``ros_wheels_bootstrapper.pth``
  already puts on ``LD_LIBRARY_PATH`` of every Python process started from that prefix;
* the ament index and CMake config land in ``<prefix>/share``.

Run it with the interpreter of the environment to install into::

    .venv/bin/python tools/dev/build_tf2_msgs.py

It needs cmake (3.16 or newer), a C/C++ compiler and the build wheels listed in
``tools/dev/requirements-ros.txt``. It exits non-zero with the tail of the build log on failure.
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
import sysconfig
import tempfile
import time
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from collections.abc import Mapping, Sequence

PACKAGE_DIR = Path(__file__).resolve().parent / "ros_interfaces" / "tf2_msgs"

# Include directories recorded in the wheels' exported CMake targets. They are paths of the
# manylinux build container (/opt/python/cp3XX-cp3XX/...), not of this machine.
_STALE_PYTHON_INCLUDE = re.compile(r"/opt/python/cp3\d+-cp3\d+/include/python3\.\d+")
_STALE_NUMPY_INCLUDE = re.compile(
    r"/opt/python/cp3\d+-cp3\d+/lib/python3\.\d+/site-packages/numpy/(?:_core|core)/include"
)

VERIFY_SNIPPET = """
from rclpy.serialization import deserialize_message, serialize_message
from tf2_msgs.msg import TFMessage
data = serialize_message(TFMessage())
assert isinstance(deserialize_message(data, TFMessage), TFMessage)
import tf2_msgs
print(tf2_msgs.__path__[0])
"""


class BuildError(RuntimeError):
    """A build step failed; the message says which and why."""


def log(message: str) -> None:
    """Print one progress line, flushed so it interleaves with child output.

    Args:
        message: Text to print after the ``[build_tf2_msgs]`` tag.
    """
    print(f"[build_tf2_msgs] {message}", flush=True)


def find_cmake() -> str:
    """Return the cmake executable to use.

    Prefers the one on ``PATH`` (Debian's cmake 3.25 here); falls back to the ``cmake`` wheel's
    executable in the interpreter's ``bin`` directory if that is installed.

    Returns:
        Path or name of a cmake executable.

    Raises:
        BuildError: If no cmake can be found.
    """
    found = shutil.which("cmake") or shutil.which("cmake", path=str(Path(sys.prefix) / "bin"))
    if found is None:
        msg = "cmake not found: apt-get install cmake, or pip install cmake into the venv"
        raise BuildError(msg)
    return found


def real_include_dirs() -> tuple[str, str]:
    """Return this interpreter's Python and NumPy C include directories.

    Returns:
        ``(python_include, numpy_include)``, both existing directories.

    Raises:
        BuildError: If NumPy is missing or either directory does not exist.
    """
    python_include = sysconfig.get_paths()["include"]
    try:
        import numpy
    except ImportError as exc:
        msg = "numpy is not installed in this environment (the ROS wheels need it)"
        raise BuildError(msg) from exc
    numpy_include = numpy.get_include()
    for path in (python_include, numpy_include):
        if not Path(path, "Python.h" if path == python_include else "numpy").exists():
            msg = f"C include directory {path} is missing or incomplete"
            raise BuildError(msg)
    return python_include, numpy_include


def fix_exported_include_dirs(prefix: Path) -> list[Path]:
    """Point the wheels' exported ``rosidl_generator_py`` targets at this machine's headers.

    Why: every message wheel (builtin_interfaces, std_msgs, geometry_msgs, ...) installs
    ``share/<pkg>/cmake/export_<pkg>__rosidl_generator_pyExport.cmake``, whose imported target
    lists ``INTERFACE_INCLUDE_DIRECTORIES`` of the machine the wheel was built on
    (``/opt/python/cp311-cp311/include/python3.11`` and ``.../site-packages/numpy/_core/include``).
    Our ``tf2_msgs`` links against ``geometry_msgs__rosidl_generator_py``, and CMake refuses to
    generate a build system for a target that includes a non-existent path. The directories
    really wanted are this interpreter's ``sysconfig.get_paths()['include']`` and
    ``numpy.get_include()``.

    The files are rewritten in place, inside ``prefix`` only, rather than patched in a copy or
    overridden from our CMakeLists: the Config files include them by relative path, so copies
    would need the whole ``share/`` tree duplicated, and fixing them once also fixes any other
    interface package later built against this environment. The rewrite is idempotent (a fixed
    file no longer matches) and atomic (write to a temporary file, then rename). A stale path
    that does exist on this machine is left alone. Reinstalling a wheel restores its original
    file; that is harmless, because this runs before every configure.

    Args:
        prefix: Install prefix holding the wheels (the venv).

    Returns:
        The files that were changed by this call.
    """
    python_include, numpy_include = real_include_dirs()
    changed: list[Path] = []
    for path in sorted(prefix.glob("share/*/cmake/*__rosidl_generator_pyExport.cmake")):
        text = path.read_text(encoding="utf-8")
        new = _STALE_PYTHON_INCLUDE.sub(
            lambda m: m.group(0) if Path(m.group(0)).is_dir() else python_include, text
        )
        new = _STALE_NUMPY_INCLUDE.sub(
            lambda m: m.group(0) if Path(m.group(0)).is_dir() else numpy_include, new
        )
        if new != text:
            tmp = path.with_name(path.name + ".shmtf-tmp")
            tmp.write_text(new, encoding="utf-8")
            tmp.replace(path)
            changed.append(path)
    return changed


def build_env(prefix: Path) -> dict[str, str]:
    """Return the environment for cmake: the prefix first on the ament and CMake search paths.

    Args:
        prefix: Install prefix holding the wheels (the venv).

    Returns:
        A copy of ``os.environ`` with ``AMENT_PREFIX_PATH``, ``CMAKE_PREFIX_PATH``, ``PATH`` and
        ``LD_LIBRARY_PATH`` extended.
    """
    env = dict(os.environ)

    def prepend(name: str, value: str) -> None:
        parts = [p for p in env.get(name, "").split(os.pathsep) if p and p != value]
        env[name] = os.pathsep.join([value, *parts])

    prepend("AMENT_PREFIX_PATH", str(prefix))
    prepend("CMAKE_PREFIX_PATH", str(prefix))
    prepend("PATH", str(Path(sys.executable).parent))
    # The bootstrapper has already set this for us; repeated here so that the build also works
    # when started with an interpreter whose bootstrap was skipped.
    prepend("LD_LIBRARY_PATH", str(prefix / "lib"))
    return env


def run(cmd: Sequence[str], env: Mapping[str, str], log_file: Path, *, verbose: bool) -> None:
    """Run one build command, logging its output.

    Args:
        cmd: Command and arguments.
        env: Environment for the command.
        log_file: File to append the command's output to.
        verbose: Also echo the output to stdout.

    Raises:
        BuildError: If the command exits non-zero; the message holds the log's last lines.
    """
    with log_file.open("a", encoding="utf-8") as fh:
        fh.write(f"\n$ {' '.join(cmd)}\n")
        fh.flush()
        proc = subprocess.Popen(
            cmd, env=dict(env), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
        )
        assert proc.stdout is not None
        for line in proc.stdout:
            fh.write(line)
            if verbose:
                sys.stdout.write(line)
        rc = proc.wait()
    if rc != 0:
        tail = "".join(log_file.read_text(encoding="utf-8").splitlines(keepends=True)[-40:])
        msg = f"{cmd[0]} {cmd[1]} failed with exit code {rc}; log {log_file}:\n{tail}"
        raise BuildError(msg)


def verify(prefix: Path) -> str:
    """Check in a fresh interpreter that the installed ``tf2_msgs`` works with rclpy.

    Args:
        prefix: Install prefix the package was installed into.

    Returns:
        The directory ``tf2_msgs`` was imported from.

    Raises:
        BuildError: If the import or a serialize/deserialize round trip fails, or the package
            was imported from somewhere other than ``prefix``.
    """
    env = dict(os.environ)
    # Let the bootstrapper of this prefix set LD_LIBRARY_PATH itself, as in a user's process.
    env.pop("_ROS_WHEELS_BOOTSTRAP_COMPLETE", None)
    proc = subprocess.run(
        [sys.executable, "-c", VERIFY_SNIPPET],
        env=env,
        capture_output=True,
        text=True,
        check=False,
        cwd=tempfile.gettempdir(),
    )
    if proc.returncode != 0:
        msg = f"installed tf2_msgs does not work:\n{proc.stderr.strip()}"
        raise BuildError(msg)
    where = proc.stdout.strip().splitlines()[-1]
    if not Path(where).resolve().is_relative_to(prefix.resolve()):
        msg = f"tf2_msgs was imported from {where}, not from {prefix}"
        raise BuildError(msg)
    return where


def build(prefix: Path, build_dir: Path, *, jobs: int, verbose: bool) -> None:
    """Configure, build and install the tf2_msgs package into ``prefix``.

    Args:
        prefix: Install prefix (the venv the running interpreter belongs to).
        build_dir: CMake build directory; created if missing, reused if present.
        jobs: Parallel build jobs.
        verbose: Echo the full CMake and compiler output.

    Raises:
        BuildError: If a step fails.
    """
    cmake = find_cmake()
    build_dir.mkdir(parents=True, exist_ok=True)
    log_file = build_dir / "build.log"
    log_file.write_text("", encoding="utf-8")
    env = build_env(prefix)

    changed = fix_exported_include_dirs(prefix)
    if changed:
        log(f"fixed build-machine include paths in {len(changed)} exported CMake files")

    start = time.monotonic()
    log(f"configuring {PACKAGE_DIR.name} (build dir {build_dir})")
    run(
        [
            cmake,
            "-S",
            str(PACKAGE_DIR),
            "-B",
            str(build_dir),
            f"-DCMAKE_INSTALL_PREFIX={prefix}",
            f"-DPython3_EXECUTABLE={sys.executable}",
            "-DCMAKE_BUILD_TYPE=Release",
            "-DBUILD_TESTING=OFF",
        ],
        env,
        log_file,
        verbose=verbose,
    )
    log(f"building with {jobs} jobs")
    run([cmake, "--build", str(build_dir), "--parallel", str(jobs)], env, log_file, verbose=verbose)
    log(f"installing into {prefix}")
    run([cmake, "--install", str(build_dir)], env, log_file, verbose=verbose)
    where = verify(prefix)
    log(f"done in {time.monotonic() - start:.1f} s; tf2_msgs importable from {where}")


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    """Parse the command line.

    Args:
        argv: Arguments without the program name; ``None`` for ``sys.argv[1:]``.

    Returns:
        The parsed options.
    """
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--build-dir",
        type=Path,
        default=None,
        help="keep the CMake build here (default: a temporary directory, removed afterwards)",
    )
    parser.add_argument("--jobs", type=int, default=os.cpu_count() or 1, help="parallel build jobs")
    parser.add_argument("-v", "--verbose", action="store_true", help="show the full build output")
    return parser.parse_args(argv)


def main(argv: Sequence[str] | None = None) -> int:
    """Build and install tf2_msgs into ``sys.prefix``.

    Args:
        argv: Arguments without the program name; ``None`` for ``sys.argv[1:]``.

    Returns:
        Process exit code: 0 on success, 1 on failure.
    """
    args = parse_args(argv)
    prefix = Path(sys.prefix)
    if sys.prefix == sys.base_prefix:
        log(f"warning: {sys.executable} is not a venv interpreter; installing into {prefix}")
    try:
        if args.build_dir is not None:
            build(prefix, args.build_dir.resolve(), jobs=args.jobs, verbose=args.verbose)
        else:
            with tempfile.TemporaryDirectory(prefix="shmtf-tf2_msgs-") as tmp:
                build(prefix, Path(tmp), jobs=args.jobs, verbose=args.verbose)
    except BuildError as exc:
        log(f"error: {exc}")
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
