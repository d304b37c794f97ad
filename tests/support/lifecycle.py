"""The parent's side of ``lifecycle_procs.py``: a store writer in a process of its own.

:class:`WriterProc` runs ``lifecycle_procs.py writer NAME`` (a ``TransformStore`` that writes
map -> base when told) through :class:`support.children.Child`, so a SIGKILL is a real crash:
the kernel drops the writer's flock and leaves the segment as it was. :func:`run_create` runs
the one-shot ``create``. The protocol is written down in ``lifecycle_procs.py``.
"""

from __future__ import annotations

import json
import subprocess
import sys
from typing import Any

from support.children import Child, run_child
from support.paths import SUPPORT

__all__ = ["LIFECYCLE_PROCS", "WriterProc", "run_create"]

LIFECYCLE_PROCS = SUPPORT / "lifecycle_procs.py"
"""The child script: ``writer NAME`` (takes orders on stdin) and ``create NAME`` (one shot)."""


class WriterProc:
    """A writer process: ``write(stamp, x)`` stores map -> base with translation (x, 0, 0).

    ``kill()`` crashes it (SIGKILL); ``close()`` closes its store cleanly and waits for it.

    Args:
        name: the segment's name; None for the default name (``SHMTF_SEGMENT`` /
            ``ROS_DOMAIN_ID`` in ``env``).
        env: the child's environment (default: this one's).
    """

    def __init__(self, name: str | None, env: dict[str, str] | None = None) -> None:
        self.child = Child(
            [sys.executable, LIFECYCLE_PROCS, "writer", name or "-"],
            name=f"store writer {name or '(default name)'}",
            env=env,
        )
        try:
            info = self.child.wait_ready(30.0)
        except BaseException:
            self.child.kill()
            raise
        self.pid: int = info["pid"]
        self.incarnation: int = info["incarnation"]
        self.name: str = info["name"]

    @property
    def proc(self) -> subprocess.Popen[str]:
        """The child's Popen (its ``returncode`` says how it ended)."""
        return self.child.proc

    def alive(self) -> bool:
        return self.child.alive()

    def write(self, stamp: int, x: float) -> None:
        """Store map -> base at ``stamp`` (ns) with translation (x, 0, 0); it must be stored."""
        self.child.write_line(f"write {stamp} {x}")
        answer = self.child.next_line(timeout=20.0)
        assert answer == "ok", self.child.why(f"answered {answer!r} to write {stamp} {x}")

    def kill(self) -> None:
        """Crash it: SIGKILL, reaped; the segment stays as the writer left it."""
        self.child.kill()

    def close(self) -> None:
        """Close the store cleanly and wait for the process to exit (killed if it does not)."""
        try:
            if self.child.alive():
                self.child.write_line("close")
                self.child.wait_exit(10.0)
        except (BrokenPipeError, AssertionError):
            pass
        finally:
            self.child.kill()


def run_create(name: str | None, env: dict[str, str] | None = None) -> dict[str, Any]:
    """Run ``lifecycle_procs.py create NAME``: the outcome of one create in another process."""
    done = run_child([sys.executable, LIFECYCLE_PROCS, "create", name or "-"], env=env, check=True)
    result: dict[str, Any] = json.loads(done.stdout)
    return result
