"""Exit codes of ``shmtf-dump`` and the one exception that carries them.

The codes are part of the tool's interface (docs/dump.md): a health check or a
launch script branches on them, so each failure a user must act on differently
gets its own number, and the numbers never change meaning.
"""

from __future__ import annotations

import enum

__all__ = ["DumpError", "ExitCode"]


class ExitCode(enum.IntEnum):
    """What ``shmtf-dump`` tells the shell. Documented in docs/dump.md ("Exit codes")."""

    OK = 0  #: the segment is valid and its writer alive (and ``echo`` found the transform)
    ERROR = 1  #: anything else went wrong (e.g. ``--render`` without Graphviz)
    USAGE = 2  #: bad command line (argparse's own convention)
    NOT_FOUND = 3  #: no segment of that name: the writer is not running, or it is not visible
    STALE = 4  #: the writer's heartbeat stopped (crashed or hung), or it died creating the segment
    CLOSED = 5  #: the writer stopped cleanly; what is shown is its last data
    CORRUPT = 6  #: the object is not a usable shmtf segment
    VERSION = 7  #: the segment has another format version than this shmtf reads
    NO_TRANSFORM = 8  #: ``echo`` could not compute the requested transform

    @property
    def kind(self) -> str:
        """A stable lower-case tag for machine-readable output (``--json``)."""
        return self.name.lower()


class DumpError(Exception):
    """A failure that ends ``shmtf-dump`` with ``code`` after printing ``message``."""

    def __init__(self, code: ExitCode, message: str) -> None:
        super().__init__(message)
        self.code = code
        self.message = message
