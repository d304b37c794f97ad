"""Terminal conventions: when to colour, how wide to draw, how to print untrusted names.

The rules are the ones users expect from other command-line tools:

* colour only when stdout is a terminal, unless told otherwise; ``--color``
  beats the environment; ``NO_COLOR`` (any non-empty value) turns colour off and
  beats ``FORCE_COLOR``; ``FORCE_COLOR`` (non-empty, not ``0``) turns it on even
  into a pipe; ``TERM=dumb`` turns it off (the order CPython 3.13 uses);
* the width is ``$COLUMNS`` when set, else the terminal's; output that goes to a
  pipe or a file without ``$COLUMNS`` is not cut to any width (so ``grep`` finds
  whole frame names), but no single long name can push the other rows out of
  alignment;
* frame names come from the network: control characters in them are shown
  escaped, so a frame id cannot move the cursor or recolour the terminal.
"""

from __future__ import annotations

import os
import shutil
import sys
import unicodedata
from collections.abc import Mapping
from dataclasses import dataclass
from typing import TextIO

__all__ = ["Terminal", "cell_width", "detect", "elide", "pad", "printable"]

_COLOURS = {
    "bold": "1",
    "dim": "2",
    "red": "31",
    "green": "32",
    "yellow": "33",
    "cyan": "36",
}


@dataclass(frozen=True)
class Terminal:
    """How to draw for one output stream.

    Attributes:
        color: whether to emit ANSI colour codes.
        width: columns to fit into, or None when the output has no width (a pipe).
        height: rows of the terminal, or None when not a terminal.
        unicode: whether box-drawing characters and the ellipsis can be encoded.
        is_tty: whether the stream is a terminal (``--watch`` clears it between refreshes).
    """

    color: bool = False
    width: int | None = None
    height: int | None = None
    unicode: bool = True
    is_tty: bool = False

    def style(self, text: str, *names: str) -> str:
        """Wrap ``text`` in the ANSI codes of ``names`` ("bold", "red", ...) when colour is on."""
        if not self.color or not names or not text:
            return text
        codes = ";".join(_COLOURS[n] for n in names)
        return f"\x1b[{codes}m{text}\x1b[0m"

    @property
    def ellipsis(self) -> str:
        """The character that marks an elided name."""
        return "\u2026" if self.unicode else "~"


def _env_flag(env: Mapping[str, str], name: str) -> bool:
    return bool(env.get(name, ""))


def wants_colour(mode: str, is_tty: bool, env: Mapping[str, str]) -> bool:
    """Decide colour from ``--color`` (``auto``, ``always``, ``never``) and the environment."""
    if mode == "always":
        return True
    if mode == "never":
        return False
    if _env_flag(env, "NO_COLOR"):
        return False
    force = env.get("FORCE_COLOR", "")
    if force and force != "0":
        return True
    if env.get("TERM", "") == "dumb":
        return False
    return is_tty


def _columns(env: Mapping[str, str]) -> int | None:
    raw = env.get("COLUMNS", "").strip()
    if raw.isdigit() and int(raw) > 0:
        return int(raw)
    return None


def detect(stream: TextIO | None = None, *, color: str = "auto",
           env: Mapping[str, str] | None = None) -> Terminal:
    """Work out colour, size and character set for ``stream`` (default: stdout)."""
    stream = sys.stdout if stream is None else stream
    env = os.environ if env is None else env
    try:
        is_tty = stream.isatty()
    except (AttributeError, ValueError):
        is_tty = False
    width = _columns(env)
    height: int | None = None
    if is_tty:
        size = shutil.get_terminal_size()
        width = width or size.columns
        height = size.lines
    encoding = (getattr(stream, "encoding", None) or "ascii").lower().replace("-", "")
    return Terminal(
        color=wants_colour(color, is_tty, env),
        width=width,
        height=height,
        unicode=encoding in ("utf8", "utf16", "utf32"),
        is_tty=is_tty,
    )


def printable(text: str) -> str:
    """Return ``text`` with control characters escaped (``\\x1b``, ``\\n``...), for a terminal."""
    if text.isprintable():
        return text
    return "".join(ch if ch.isprintable() else repr(ch)[1:-1] for ch in text)


def _char_width(ch: str) -> int:
    if unicodedata.combining(ch):
        return 0
    return 2 if unicodedata.east_asian_width(ch) in ("W", "F") else 1


def cell_width(text: str) -> int:
    """Columns ``text`` takes on a terminal (wide CJK characters count 2, combining marks 0)."""
    if text.isascii():
        return len(text)
    return sum(_char_width(ch) for ch in text)


def elide(text: str, width: int, mark: str = "\u2026") -> str:
    """Shorten ``text`` to ``width`` columns by cutting its middle, where names differ least.

    Frame names share prefixes (``robot/arm/``) and differ in their ends
    (``_link``, ``_optical_frame``), so both ends are kept.
    """
    if cell_width(text) <= width:
        return text
    if width <= len(mark):
        return mark[:width]
    room = width - cell_width(mark)
    head_room, tail_room = (room + 1) // 2, room // 2
    head, used = [], 0
    for ch in text:
        w = _char_width(ch)
        if used + w > head_room:
            break
        head.append(ch)
        used += w
    tail, used = [], 0
    for ch in reversed(text):
        w = _char_width(ch)
        if used + w > tail_room:
            break
        tail.append(ch)
        used += w
    return "".join(head) + mark + "".join(reversed(tail))


def pad(text: str, width: int, align: str = "<") -> str:
    """Pad ``text`` with spaces to ``width`` columns (``<`` left, ``>`` right); never cut it."""
    gap = max(0, width - cell_width(text))
    return text + " " * gap if align == "<" else " " * gap + text
