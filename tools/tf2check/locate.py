"""Where the tf2 build and the geometry2 sources are, and how to make them importable.

The build lives outside the repository (the project ships no recipe that builds tf2). It is
named by ``--tf2-prefix`` or ``$SHMTF_TF2_PREFIX``: a directory with

* ``install/``: the cmake install prefix of tf2, tf2_msgs and tf2_py
  (``install/lib/libtf2.so``, ``install/include/tf2``, ``install/lib/python3.X/site-packages``);
* ``src/``: the geometry2 packages (``tf2_py``, ``tf2_ros_py``, ``tf2_geometry_msgs``,
  ``tf2_sensor_msgs``, ...) and common_interfaces' ``sensor_msgs_py``, as ``git archive`` gives
  them.

``tf2_ros`` (tf2_ros_py) is expected in the running interpreter's environment (pip-installed);
a child started with :meth:`Tf2Build.child_env` finds it in ``src/tf2_ros_py`` as well.

This module is the one owner of that layout: the differential, the benchmark of
``transform()`` and the conversion tests all ask it where the pieces are.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import NoReturn

__all__ = ["PREFIX_ENV", "Tf2Build", "locate_build", "missing_build"]

#: Environment variable naming the tf2 build directory.
PREFIX_ENV = "SHMTF_TF2_PREFIX"

_HOW = (
    "build real tf2 0.36.4 (ros2/geometry2, branch jazzy) outside the repository as "
    "docs/tf2-oracle.md says, then pass its directory with --tf2-prefix or "
    f"${PREFIX_ENV} (it holds install/ and src/)"
)


@dataclass(frozen=True)
class Tf2Build:
    """A tf2 build directory: its install prefix and the sources it was built from."""

    root: Path

    @property
    def install(self) -> Path:
        """The cmake install prefix (lib/, include/, lib/python3.X/site-packages)."""
        return self.root / "install"

    @property
    def src(self) -> Path:
        """The geometry2 (and sensor_msgs_py) sources."""
        return self.root / "src"

    @property
    def site_packages(self) -> Path:
        """Where tf2_py and tf2_msgs were installed."""
        v = sys.version_info
        return self.install / "lib" / f"python{v.major}.{v.minor}" / "site-packages"

    def python_paths(self) -> list[Path]:
        """Directories to put on ``sys.path`` for tf2_py, tf2_msgs and the Python halves."""
        return [
            self.site_packages,
            self.src / "tf2_geometry_msgs" / "src",
            self.src / "tf2_sensor_msgs",
            self.src / "sensor_msgs_py",
        ]

    @property
    def lib(self) -> Path:
        """The build's shared libraries (libtf2.so, tf2_msgs' interface libraries)."""
        return self.install / "lib"

    def child_env(
        self, base: Mapping[str, str] | None = None, extra_paths: Sequence[Path] = ()
    ) -> dict[str, str]:
        """The environment of a child process that imports the tf2 build.

        ``base`` (default: this process's environment) with :meth:`python_paths`,
        ``src/tf2_ros_py`` and ``extra_paths`` first on ``PYTHONPATH``, :attr:`lib` first on
        ``LD_LIBRARY_PATH`` (the build's libraries have no RPATH) and the install prefix and
        this interpreter's prefix (where the ROS wheels are) on ``AMENT_PREFIX_PATH``. The ROS
        wheels' start-up marker is dropped, so the child's interpreter sets its library paths
        again with these in them.
        """
        env = dict(os.environ if base is None else base)
        env.pop("_ROS_WHEELS_BOOTSTRAP_COMPLETE", None)
        paths = [*self.python_paths(), self.src / "tf2_ros_py", *extra_paths]
        env["PYTHONPATH"] = _joined(map(str, paths), env.get("PYTHONPATH", ""))
        env["LD_LIBRARY_PATH"] = _joined([str(self.lib)], env.get("LD_LIBRARY_PATH", ""))
        env["AMENT_PREFIX_PATH"] = _joined([str(self.install), sys.prefix], "")
        return env

    def activate(self) -> None:
        """Put the build's Python directories first on ``sys.path`` and load its C++ libraries
        (idempotent). They have no RPATH and this process's ``LD_LIBRARY_PATH`` was fixed when
        it started, so ``libtf2.so`` is loaded by path: ``_tf2_py`` then finds it loaded."""
        for path in reversed(self.python_paths()):
            text = str(path)
            if text not in sys.path:
                sys.path.insert(0, text)
        import ctypes

        pending = sorted(self.lib.glob("libtf2*.so"))
        while pending:  # in rounds: a library loads once those it needs are loaded
            failed = []
            for lib in pending:
                try:
                    ctypes.CDLL(str(lib), mode=ctypes.RTLD_GLOBAL)
                except OSError:
                    failed.append(lib)
            if len(failed) == len(pending):
                break  # what is left needs what this build does not have: its import says so
            pending = failed


def missing_build(prefix: str | None = None) -> str | None:
    """Why ``prefix`` (or ``$SHMTF_TF2_PREFIX``) names no usable tf2 build, or None if it does.

    For callers that go on without tf2 (a skipped test, a benchmark of one side).
    """
    given = prefix or os.environ.get(PREFIX_ENV)
    if not given:
        return f"no tf2 build given: {_HOW}"
    build = Tf2Build(Path(given).resolve())
    missing = [p for p in (build.site_packages / "tf2_py", build.src) if not p.exists()]
    if missing:
        return f"{build.root} is not a tf2 build (missing {', '.join(map(str, missing))}): {_HOW}"
    return None


def locate_build(prefix: str | None = None) -> Tf2Build:
    """The tf2 build named by ``prefix`` or ``$SHMTF_TF2_PREFIX``.

    Raises:
        SystemExit: status 2, after saying what is missing and how to build it.
    """
    why = missing_build(prefix)
    if why is not None:
        _fail(why)
    return Tf2Build(Path(str(prefix or os.environ.get(PREFIX_ENV))).resolve())


def _joined(first: Iterable[str], rest: str) -> str:
    """``first`` then ``rest`` (a path list), as one ``os.pathsep`` list without empty parts."""
    return os.pathsep.join(p for p in [*first, *rest.split(os.pathsep)] if p)


def _fail(message: str) -> NoReturn:
    print(f"tf2check: {message}", file=sys.stderr)
    raise SystemExit(2)
