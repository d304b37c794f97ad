"""Where the tf2 build and the geometry2 sources are, and how to make them importable.

The build lives outside the repository (the project ships no recipe that builds tf2). It is
named by ``--tf2-prefix`` or ``$SHMTF_TF2_PREFIX``: a directory with

* ``install/``: the cmake install prefix of tf2, tf2_msgs and tf2_py
  (``install/lib/libtf2.so``, ``install/include/tf2``, ``install/lib/python3.X/site-packages``);
* ``src/``: the geometry2 packages (``tf2_py``, ``tf2_ros_py``, ``tf2_geometry_msgs``,
  ``tf2_sensor_msgs``, ...) and common_interfaces' ``sensor_msgs_py``, as ``git archive`` gives
  them.

``tf2_ros`` (tf2_ros_py) is expected in the running interpreter's environment (pip-installed).
"""

from __future__ import annotations

import os
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import NoReturn

__all__ = ["PREFIX_ENV", "Tf2Build", "locate_build"]

#: Environment variable naming the tf2 build directory.
PREFIX_ENV = "SHMTF_TF2_PREFIX"

_HOW = (
    "build real tf2 0.36.4 (ros2/geometry2, branch jazzy) outside the repository as the README "
    'says ("Checking against real tf2", which points at shared/ROS-WHEELS.md), then pass its '
    f"directory with --tf2-prefix or ${PREFIX_ENV} (it holds install/ and src/)"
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

    def activate(self) -> None:
        """Put the build's Python directories first on ``sys.path`` (idempotent)."""
        for path in reversed(self.python_paths()):
            text = str(path)
            if text not in sys.path:
                sys.path.insert(0, text)


def locate_build(prefix: str | None = None) -> Tf2Build:
    """The tf2 build named by ``prefix`` or ``$SHMTF_TF2_PREFIX``.

    Raises:
        SystemExit: status 2, after saying what is missing and how to build it.
    """
    given = prefix or os.environ.get(PREFIX_ENV)
    if not given:
        _fail(f"no tf2 build given: {_HOW}")
    build = Tf2Build(Path(str(given)).resolve())
    missing = [p for p in (build.site_packages / "tf2_py", build.src) if not p.exists()]
    if missing:
        _fail(f"{build.root} is not a tf2 build (missing {', '.join(map(str, missing))}): {_HOW}")
    return build


def _fail(message: str) -> NoReturn:
    print(f"tf2check: {message}", file=sys.stderr)
    raise SystemExit(2)
