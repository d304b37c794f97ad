"""Stand-in modules: tf2_ros, tf2_py, tf2_geometry_msgs and tf2_sensor_msgs made of shmtf.

:func:`write_standins` writes a directory of small modules that re-export shmtf under tf2's
names; put first on ``sys.path``, tf2's own tests then import shmtf where they import tf2:

* ``tf2_ros`` and ``tf2_ros.buffer``: ``Buffer`` is :class:`shmtf.Buffer`; tf2's exceptions
  are shmtf's;
* ``tf2_py``, ``tf2_py._tf2_py`` and ``test_tf2_py._tf2_py`` (the build-tree module that
  tf2_py's test imports): ``BufferCore`` is :class:`shmtf.Buffer` too;
* ``tf2_geometry_msgs`` and ``tf2_sensor_msgs``: everything public of
  ``shmtf.tf2_geometry_msgs`` and ``shmtf.tf2_sensor_msgs``.

Nothing else is faked: a name shmtf does not have is missing from the stand-in as well, so a
test that needs it fails with an AttributeError or ImportError that names it. A pytest plugin
(``shmtf_standin_report``) records which files the tf2 names were imported from, so the
runner can prove that no real tf2 module slipped in.
"""

from __future__ import annotations

from pathlib import Path

__all__ = ["REPORT_ENV", "STANDIN_MODULES", "write_standins"]

#: Environment variable naming the file the pytest plugin writes its import report to.
REPORT_ENV = "SHMTF_STANDIN_REPORT"

#: The tf2 module names the stand-ins provide.
STANDIN_MODULES = (
    "tf2_ros",
    "tf2_ros.buffer",
    "tf2_py",
    "tf2_py._tf2_py",
    "test_tf2_py",
    "test_tf2_py._tf2_py",
    "tf2_geometry_msgs",
    "tf2_sensor_msgs",
)

_HEAD = '"""Stand-in written by shmtf.tools.tf2check.standin: {what}."""\n'

_EXCEPTIONS = """from shmtf.errors import (  # noqa: F401  tf2's exception family, shmtf's classes
    ConnectivityException,
    ExtrapolationException,
    InvalidArgumentException,
    LookupException,
    TimeoutException,
    TransformException,
)
"""

#: The rclpy modules the real modules import when they load (tf2_py's extension: rclpy.time;
#: tf2_ros.buffer: rclpy.clock, .duration, .node, .task and .time). Code may lean on that side
#: effect, and tf2's tests do (``import rclpy`` and then ``rclpy.time.Time()``), so the
#: stand-ins import them too, unless ``bare``.
_RCLPY_OF = {
    "tf2_py": ("rclpy.time",),
    "tf2_ros": ("rclpy.clock", "rclpy.duration", "rclpy.node", "rclpy.task", "rclpy.time"),
}


def _rclpy_imports(module: str) -> str:
    names = ", ".join(repr(n) for n in _RCLPY_OF[module])
    return (
        "import contextlib as _contextlib\n"
        "import importlib as _importlib\n\n"
        f"for _mod in ({names},):  # what the real {module} imports as it loads\n"
        "    with _contextlib.suppress(ImportError):\n"
        "        _importlib.import_module(_mod)\n"
    )


_CORE = (
    "from shmtf import Buffer as BufferCore  # noqa: F401  tf2_py's BufferCore is shmtf.Buffer\n"
    + _EXCEPTIONS
)

_TF2_ROS = (
    "import shmtf as _shmtf\n"
    "from shmtf import Buffer  # noqa: F401\n"
    "from shmtf import Buffer as BufferCore  # noqa: F401\n"
    + _EXCEPTIONS
    + """
# tf2_ros's other public names, where shmtf has them at its top level.
for _name in ("BufferInterface", "TransformRegistration", "TypeException",
              "NotImplementedException", "convert"):
    if hasattr(_shmtf, _name):
        globals()[_name] = getattr(_shmtf, _name)
"""
)

_SOURCES: dict[str, tuple[str, str]] = {  # path: (what it is, body)
    "tf2_ros/__init__.py": ("tf2_ros is shmtf", _TF2_ROS),
    "tf2_ros/buffer.py": (
        "tf2_ros.buffer.Buffer is shmtf.Buffer",
        "from shmtf import Buffer  # noqa: F401\n",
    ),
    "tf2_py/__init__.py": ("tf2_py's BufferCore is shmtf.Buffer", _CORE),
    "tf2_py/_tf2_py.py": ("tf2_py's BufferCore is shmtf.Buffer", _CORE),
    "test_tf2_py/__init__.py": ("tf2_py's build-tree test package", ""),
    "test_tf2_py/_tf2_py.py": ("tf2_py's BufferCore is shmtf.Buffer", _CORE),
    "tf2_geometry_msgs/__init__.py": (
        "tf2_geometry_msgs is shmtf.tf2_geometry_msgs",
        "from shmtf.tf2_geometry_msgs import *  # noqa: F403\n",
    ),
    "tf2_sensor_msgs/__init__.py": (
        "tf2_sensor_msgs is shmtf.tf2_sensor_msgs",
        "from shmtf.tf2_sensor_msgs import *  # noqa: F403\n",
    ),
    "shmtf_standin_report.py": (
        "a pytest plugin recording where the tf2 names were imported from",
        f"""import importlib.util
import json
import os
import sys

NAMES = {STANDIN_MODULES!r}


def pytest_sessionfinish(session, exitstatus):
    path = os.environ.get({REPORT_ENV!r})
    if not path:
        return
    seen = {{n: getattr(sys.modules[n], "__file__", None) for n in NAMES if n in sys.modules}}
    for n in NAMES:  # where each would come from, imported or not (a failed import is gone)
        if "." not in n and n not in seen:
            try:
                spec = importlib.util.find_spec(n)
            except (ImportError, ValueError):
                spec = None
            seen[n] = spec.origin if spec is not None else None
    with open(path, "w") as f:
        json.dump(seen, f)
""",
    ),
}


_REAL: dict[str, tuple[str, str]] = {
    "test_tf2_py/__init__.py": ("tf2_py's build-tree test package", ""),
    "test_tf2_py/_tf2_py.py": (
        "the real tf2_py extension under its build-tree name",
        "from tf2_py._tf2_py import *  # noqa: F403\n"
        "from tf2_py._tf2_py import BufferCore, LookupException  # noqa: F401\n",
    ),
    "shmtf_standin_report.py": _SOURCES["shmtf_standin_report.py"],
}


#: Which stand-ins load what their real module's loading would (see _RCLPY_OF).
_LOADS_LIKE = {
    "tf2_ros/__init__.py": "tf2_ros",
    "tf2_py/__init__.py": "tf2_py",
    "tf2_py/_tf2_py.py": "tf2_py",
    "test_tf2_py/_tf2_py.py": "tf2_py",
}


def write_standins(directory: Path, *, real: bool = False, bare: bool = False) -> Path:
    """Write the stand-in modules under ``directory``; return it (to put first on sys.path).

    With ``real``, write only what running the tests on the real tf2 build needs: its
    ``test_tf2_py._tf2_py`` (tf2_py's build tree has it; an install does not) and the plugin.
    With ``bare``, the stand-ins do not import the rclpy modules their real counterparts do.
    """
    for rel, (what, body) in (_REAL if real else _SOURCES).items():
        loads = (
            _rclpy_imports(_LOADS_LIKE[rel]) if not (real or bare) and rel in _LOADS_LIKE else ""
        )
        path = directory / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(_HEAD.format(what=what) + loads + body)
    return directory
