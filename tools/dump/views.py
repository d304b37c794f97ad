"""Text views for a person at a terminal: summary, frame table, tree, echo, watch.

Each function returns lines (no trailing newlines) and prints nothing, so the
CLI decides where they go and the tests can compare them. Frame names pass
through :func:`~shmtf.tools.dump.term.printable` before they reach a terminal.
"""

from __future__ import annotations

import datetime as _dt
import textwrap
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

from shmtf.reader.health import WriterStatus
from shmtf.tools.dump.model import health_text
from shmtf.tools.dump.term import cell_width, elide, pad, printable

from shmtf import _core

if TYPE_CHECKING:
    from shmtf.reader.health import SegmentSnapshot
    from shmtf.tools.dump.echo import EchoResult
    from shmtf.tools.dump.model import FrameRow, FrameTree, Usage
    from shmtf.tools.dump.term import Terminal

__all__ = [
    "echo_lines",
    "summary_lines",
    "table_lines",
    "tree_lines",
    "watch_lines",
]

#: Columns between table cells.
GAP = 2
#: Name columns shrink to this width before optional columns are left out...
SOFT_NAME_WIDTH = 16
#: ... and never below this one.
MIN_NAME_WIDTH = 8
#: Without a width (a pipe), name columns are at most this wide; longer names overflow their row.
PIPE_NAME_WIDTH = 40
#: Without a width, trees indent at most this many levels (deeper frames show their depth instead).
PIPE_TREE_LEVELS = 32

#: Columns taken by the labels of the summary ("incarnation" and two spaces).
LABEL_WIDTH = 13

Cell = tuple[str, tuple[str, ...]]  # text and the styles to draw it in


@dataclass(frozen=True)
class Column:
    """A table column.

    Attributes:
        header: its title.
        align: ``<`` left, ``>`` right.
        elastic: a name column, which may be elided to fit the width.
        drop: 0 for a column that always shows; otherwise columns with the
            highest ``drop`` are left out first when the table is too wide.
    """

    header: str
    align: str = "<"
    elastic: bool = False
    drop: int = 0


# ---------------------------------------------------------------------- formatting of values


def fmt_stamp(ns: int | None, digits: int = 6) -> str:
    """A stamp in seconds (6 decimals, as tf2's YAML prints it, unless told otherwise)."""
    return "-" if ns is None else f"{ns / 1e9:.{digits}f}"


def fmt_seconds(s: float | None, digits: int = 3) -> str:
    """A duration in seconds."""
    return "-" if s is None else f"{s:.{digits}f}"


def fmt_rate(hz: float | None) -> str:
    """A rate in Hz with one decimal."""
    return "-" if hz is None else f"{hz:.1f}"


def fmt_bytes(n: int) -> str:
    """A size in decimal units (the unit docs/format.md uses)."""
    for unit, scale in (("GB", 1e9), ("MB", 1e6), ("kB", 1e3)):
        if n >= scale:
            return f"{n / scale:.1f} {unit}"
    return f"{n} B"


def fmt_name(name: str | None) -> str:
    """A frame name for a terminal, or ``-`` for none."""
    return "-" if name is None else printable(name)


def _late(row: FrameRow) -> bool:
    """Whether a dynamic frame's newest sample is older than three of its periods (and 0.5 s)."""
    if row.age_s is None or not row.rate_hz:
        return False
    return row.age_s > max(3.0 / row.rate_hz, 0.5)


# ---------------------------------------------------------------------- generic table


def _shrink(widths: list[int], elastic: list[int], floor: int, excess: int) -> int:
    """Take up to ``excess`` columns from the widest name columns, none below ``floor``."""
    while excess > 0:
        shrinkable = [i for i in elastic if widths[i] > floor]
        if not shrinkable:
            break
        widest = max(shrinkable, key=lambda i: widths[i])
        widths[widest] -= 1
        excess -= 1
    return excess


def _fit(columns: Sequence[Column], rows: Sequence[Sequence[Cell]],
         width: int | None) -> tuple[list[int], list[int]]:
    """Column widths, and the indexes of the columns to show.

    In order, until the table fits: names give up width down to
    :data:`SOFT_NAME_WIDTH`; optional columns are left out; names shrink down
    to :data:`MIN_NAME_WIDTH`. Past that the lines are simply longer.
    """
    widths = [
        max([cell_width(c.header)] + [cell_width(r[i][0]) for r in rows])
        for i, c in enumerate(columns)
    ]
    shown = list(range(len(columns)))
    elastic = [i for i, c in enumerate(columns) if c.elastic]
    if width is None:
        for i in elastic:
            widths[i] = min(widths[i], PIPE_NAME_WIDTH)
        return widths, shown

    def excess() -> int:
        return sum(widths[i] for i in shown) + GAP * (len(shown) - 1) - width

    natural = list(widths)
    _shrink(widths, elastic, SOFT_NAME_WIDTH, excess())
    dropped = False
    for i in sorted((i for i, c in enumerate(columns) if c.drop), key=lambda i: -columns[i].drop):
        if excess() <= 0:
            break
        shown.remove(i)
        dropped = True
    if dropped:  # what a left-out column freed goes back to the names first
        room = -excess()
        while room > 0:
            short = [i for i in elastic if widths[i] < natural[i]]
            if not short:
                break
            widths[min(short, key=lambda i: widths[i])] += 1
            room -= 1
    _shrink(widths, elastic, MIN_NAME_WIDTH, excess())
    return widths, shown


def render_table(columns: Sequence[Column], rows: Sequence[Sequence[Cell]],
                 term: Terminal) -> list[str]:
    """Lay cells out in aligned columns that fit ``term.width``.

    Name columns (``elastic``) give up width first by eliding the middle of
    names, then optional columns are left out (a last line says which).
    Without a width nothing is elided: a name longer than its column pushes the
    rest of its own row right and leaves the other rows aligned.
    """
    widths, shown = _fit(columns, rows, term.width)
    header = [(c.header, ("bold",)) for c in columns]
    out = []
    for cells in [header, *rows]:
        parts = []
        for i in shown:
            col, (text, styles) = columns[i], cells[i]
            cut = elide(text, widths[i], term.ellipsis) if term.width and col.elastic else text
            last = i == shown[-1]
            padded = cut if last and col.align == "<" else pad(cut, widths[i], col.align)
            parts.append(term.style(padded, *styles))
        out.append((" " * GAP).join(parts).rstrip())
    if len(shown) < len(columns):
        hidden = ", ".join(c.header for i, c in enumerate(columns) if i not in shown)
        note = f"(left out to fit: {hidden})"
        if term.width is not None and cell_width(note) > term.width:  # narrow: count, not names
            note = f"({len(columns) - len(shown)} columns left out to fit)"
        out.append(term.style(note, "dim"))
    return out


# ---------------------------------------------------------------------- summary


def _iso(realtime_ns: int) -> str:
    t = _dt.datetime.fromtimestamp(realtime_ns / 1e9, tz=_dt.timezone.utc)
    return t.strftime("%Y-%m-%d %H:%M:%S UTC")


def _status_style(status: WriterStatus) -> tuple[str, ...]:
    if status is WriterStatus.ALIVE:
        return ("green",)
    if status is WriterStatus.CLOSED:
        return ("yellow",)
    return ("red", "bold")


def summary_lines(snap: SegmentSnapshot, use: Usage, term: Terminal) -> list[str]:
    """The header for a person: what the segment is, who writes it, how full, what was lost.

    One ``label  value`` line per subject; a value too long for the width
    wraps under itself, and a frame name in it is elided to at most one line.
    """
    h = snap.header
    size = int(h["segment_size"])
    mapped = "" if snap.mapped_size == size else f", {fmt_bytes(snap.mapped_size)} mapped"
    clock = "simulated time (/clock)" if int(h["clock_kind"]) == _core.CLOCK_SIM else "system time"
    rejected = {k: int(v) for k, v in h["rejected"].items() if int(v)}
    lost = int(h["overwritten"]) + int(h["clears"])
    room = None if term.width is None else max(20, term.width - LABEL_WIDTH)

    def named(prefix: str, frame: str | None, suffix: str = "") -> str:
        if frame is None:
            return prefix + suffix
        name = fmt_name(frame)
        if room is not None:
            name = elide(name, max(MIN_NAME_WIDTH, room - 3), term.ellipsis)  # "(name),"
        return f"{prefix} ({name}){suffix}"

    detail = ", ".join(f"{k} {v}" for k, v in rejected.items())
    pairs: list[tuple[str, str, tuple[str, ...]]] = [
        ("segment", f"{printable(snap.name)}  format version {h['format_version']}, "
                    f"{fmt_bytes(size)}{mapped}", ()),
        ("writer", f"{snap.writer_pid_text}  {health_text(snap)}", _status_style(snap.status)),
        ("incarnation", f"{int(h['incarnation']):#018x}  created "
                        f"{_iso(int(h['created_realtime_ns']))}", ()),
        ("clock", f"{clock}, writer time {fmt_stamp(snap.writer_time_ns)}", ()),
        ("frames", f"{use.frames} of {use.max_frames}  ({use.static} static, "
                   f"{use.dynamic} dynamic, {use.parent_only} parent-only)", ()),
        ("ring", named(f"{use.fullest_ring} of {use.ring_capacity} samples in the fullest",
                       use.fullest_ring_frame, f", cache {int(h['cache_time_ns']) / 1e9:.3f} s"),
         ()),
        ("names", named(f"{use.longest_name} of {use.name_capacity} bytes in the longest",
                        use.longest_name_frame), ()),
        ("counters", f"{h['stored']} stored  {h['messages']} messages  "
                     f"{h['overwritten']} overwritten  {h['clears']} clears",
         ("yellow",) if lost else ()),
        ("rejected", f"{use.rejected_total}: {detail}" if rejected else "none",
         ("yellow",) if rejected else ()),
    ]
    lines = []
    for label, value, styles in pairs:
        parts = [value] if room is None else textwrap.wrap(
            value, room, break_long_words=False, break_on_hyphens=False) or [""]
        for k, part in enumerate(parts):
            head = term.style(pad(label, LABEL_WIDTH - 2), "bold") if k == 0 else \
                " " * (LABEL_WIDTH - 2)
            lines.append(f"{head}  {term.style(part, *styles)}")
    return lines


# ---------------------------------------------------------------------- frame table

TABLE_COLUMNS = (
    Column("FRAME", elastic=True),
    Column("PARENT", elastic=True),
    Column("KIND"),
    Column("SAMPLES", ">"),
    Column("RATE(Hz)", ">"),
    Column("NEWEST(s)", ">", drop=1),
    Column("AGE(s)", ">"),
    Column("OLDEST(s)", ">", drop=3),
    Column("LENGTH(s)", ">", drop=2),
    Column("PUBLISHER", drop=1),
)

_KIND_TEXT = {"dynamic": ("dynamic", ()), "static": ("static", ("cyan",)), "none": ("-", ("dim",))}


def _common_cells(row: FrameRow) -> list[Cell]:
    kind, kind_style = _KIND_TEXT.get(row.kind, (row.kind, ()))
    return [
        (fmt_name(row.name), ()),
        (fmt_name(row.parent), ("dim",) if row.parent is None else ()),
        (kind, kind_style),
        (str(row.count), ()),
        (fmt_rate(row.rate_hz), ()),
    ]


def table_lines(rows: Sequence[FrameRow], term: Terminal) -> list[str]:
    """One row per frame: frame, parent, kind, samples, rate, newest stamp, age, oldest, length,
    publisher.

    Stamps show milliseconds (``--json`` and ``--yaml`` have them whole). The publisher is
    tf2's authority (the writer records the publishing node; "Authority undetectable" where it
    cannot tell); a frame that two nodes publish shows both, ``A + B``, in red.
    """
    if not rows:
        return ["no frames yet: the writer has stored no transforms "
                "(is anything publishing /tf or /tf_static?)"]
    cells = []
    for r in rows:
        age_style = ("yellow",) if _late(r) else ()
        cells.append([
            *_common_cells(r),
            (fmt_stamp(r.newest_ns, 3), ()),
            (fmt_seconds(r.age_s), age_style),
            (fmt_stamp(r.oldest_ns, 3), ()),
            (fmt_seconds(r.length_s), ()),
            publisher_cell(r),
        ])
    return render_table(TABLE_COLUMNS, cells, term)


def publisher_cell(row: FrameRow) -> Cell:
    """The PUBLISHER cell: the authority, or both when two nodes publish the frame (red)."""
    if row.other_authority and row.other_authority != row.authority:
        return (f"{printable(row.authority)} + {printable(row.other_authority)}", ("red",))
    return (printable(row.authority) if row.authority else "-", () if row.authority else ("dim",))


def publisher_warnings(rows: Sequence[FrameRow]) -> list[str]:
    """A warning per frame that two nodes publish: a common tf bug, named with both nodes."""
    return [
        f"frame {printable(r.name)} has two publishers: {printable(r.authority)} and "
        f"{printable(r.other_authority)} (the publisher changed {r.authority_changes} times)"
        for r in rows
        if r.other_authority and r.other_authority != r.authority
    ]


# ---------------------------------------------------------------------- watch

WATCH_COLUMNS = (
    Column("FRAME", elastic=True),
    Column("PARENT", elastic=True),
    Column("KIND"),
    Column("SAMPLES", ">"),
    Column("RATE(Hz)", ">"),
    Column("SEEN(Hz)", ">"),
    Column("AGE(s)", ">"),
    Column("DELAY(s)", ">"),
    Column("MAX DELAY(s)", ">", drop=1),
)


def watch_lines(snap: SegmentSnapshot, rows: Sequence[FrameRow], refresh: int, interval: float,
                term: Terminal) -> list[str]:
    """One refresh of ``--watch``: a status line, then rates and delays per frame.

    ``RATE`` is tf2's (samples held over the time they span); ``SEEN`` counts
    the samples the writer accepted since the previous refresh; ``DELAY`` is
    how late the newest sample arrived (the writer's time when it stored it
    minus its stamp, estimated from the heartbeat) and ``MAX DELAY`` the
    largest seen while watching. When the terminal is too short, the rows that
    do not fit are counted instead of drawn.
    """
    status = term.style(health_text(snap), *_status_style(snap.status))
    head = [f"{printable(snap.name)}  writer {snap.writer_pid_text} {status}",
            f"refresh {refresh}, every {interval:g} s, writer time {fmt_stamp(snap.writer_time_ns)}"
            "  (Ctrl-C to stop)", ""]
    if not rows:
        return [*head, "no frames yet"]
    shown = list(rows)
    hidden = 0
    if term.height is not None:
        room = max(1, term.height - len(head) - 2)  # the column header and the "more" line
        if len(shown) > room:
            shown, hidden = shown[:room], len(shown) - room
    cells = []
    for r in shown:
        cells.append([
            *_common_cells(r),
            (fmt_rate(r.observed_hz), ()),
            (fmt_seconds(r.age_s), ("yellow",) if _late(r) else ()),
            (fmt_seconds(r.delay_s), ()),
            (fmt_seconds(r.max_delay_s), ()),
        ])
    lines = [*head, *render_table(WATCH_COLUMNS, cells, term)]
    if hidden:
        lines.append(f"... {hidden} more frames (a taller terminal shows them, or use --json)")
    return lines


# ---------------------------------------------------------------------- tree


def _tree_note(row: FrameRow | None) -> str:
    if row is None or row.kind == "none":
        return ""
    if row.kind == "static":
        note = "static"
    elif row.count == 0:
        note = "dynamic, no data"
    else:
        held = f"{fmt_rate(row.rate_hz)} Hz" if row.rate_hz is not None else "1 sample"
        note = f"{held}, age {fmt_seconds(row.age_s)} s"
    if row.authority:
        note += f", from {printable(row.authority)}"
    if row.other_authority and row.other_authority != row.authority:
        note += f" and {printable(row.other_authority)} (two publishers)"
    return note


def tree_lines(tree: FrameTree, rows: Sequence[FrameRow],
               term: Terminal) -> tuple[list[str], list[str]]:
    """Draw the frames as indented trees, one per root; return (lines, warnings).

    Deep trees are indented up to what the width allows; frames deeper than
    that are drawn at the deepest indent with their depth in brackets, so a
    chain of 1000 frames stays readable. Names are never elided here: the tree
    is where full names are read.
    """
    by_name = {r.name: r for r in rows}
    if term.unicode:
        tee, elbow, pipe, blank = "├── ", "└── ", "│   ", "    "
    else:
        tee, elbow, pipe, blank = "|-- ", "`-- ", "|   ", "    "
    levels = PIPE_TREE_LEVELS if term.width is None else max(4, (term.width - 24) // 4)
    lines: list[str] = []
    for line in tree.lines:
        name = printable(line.name)
        if line.depth == 0:
            if lines:
                lines.append("")
            prefix = ""
        else:
            above = line.ancestors_last[: levels - 1]
            prefix = "".join(blank if last else pipe for last in above)
            prefix += elbow if line.last else tee
            if line.depth > levels:
                prefix += term.style(f"[{line.depth}] ", "dim")
        note = _tree_note(by_name.get(line.name))
        text = prefix + term.style(name, "bold") if line.depth == 0 else prefix + name
        if note:
            text += "  " + term.style(f"({note})", "dim")
        if line.loop:
            arrow = " -> " if not term.unicode else " \u2192 "
            cycle = arrow.join(printable(n) for n in (*line.loop, line.loop[0]))
            text += "  " + term.style(f"[loop: {cycle}]", "red")
        lines.append(text)
    if not lines:
        lines.append("no frames yet")
    return lines, tree_warnings(tree)


def tree_warnings(tree: FrameTree) -> list[str]:
    """What is wrong with the shape of the tree: several roots, loops."""
    warnings = []
    if len(tree.roots) > 1:
        names = ", ".join(printable(r) for r in tree.roots)
        warnings.append(
            f"{len(tree.roots)} separate trees (roots: {names}): tf2 cannot look up a transform "
            "between frames of different trees")
    for loop in tree.loops:
        warnings.append(
            f"frames in a loop: {' -> '.join(printable(n) for n in (*loop, loop[0]))}: "
            "tf2 refuses lookups through them")
    return warnings


# ---------------------------------------------------------------------- echo


def _vec(values: Sequence[float], precision: int) -> str:
    return "[" + ", ".join(_num(v, precision) for v in values) + "]"


def _num(value: float, precision: int) -> str:
    text = f"{value:.{precision}f}"
    return text[1:] if text.startswith("-") and not text.strip("-0.") else text  # no "-0.000"


def _stamp_exact(ns: int) -> str:
    sign, ns = ("-", -ns) if ns < 0 else ("", ns)
    return f"{sign}{ns // 1_000_000_000}.{ns % 1_000_000_000:09d}"


def echo_lines(result: EchoResult, precision: int = 3) -> list[str]:
    """The transform as tf2_echo prints it: time, translation, quaternion, RPY, matrix."""
    cells = [[_num(v, precision) for v in row] for row in result.matrix]
    width = max(len(c) for row in cells for c in row)

    def fmt(row: list[str]) -> str:
        return "  " + "  ".join(c.rjust(width) for c in row)

    return [
        f"At time {_stamp_exact(result.stamp_ns)}",
        f"- Translation: {_vec(result.translation, precision)}",
        f"- Rotation: in Quaternion (xyzw) {_vec(result.rotation, precision)}",
        f"- Rotation: in RPY (radian) {_vec(result.rpy_rad, precision)}",
        f"- Rotation: in RPY (degree) {_vec(result.rpy_deg, precision)}",
        "- Matrix:",
        *(fmt(row) for row in cells),
    ]
