"""``shmtf-dump``: the command line, and the exit code it ends with.

This module parses arguments, takes the snapshot, picks the view and turns
every failure into a documented exit code (:class:`~shmtf.tools.dump.errors.ExitCode`).
The views and formats themselves live in ``views.py`` and ``formats.py``.

The tool only ever maps the segment read-only (``snapshot()`` and ``Buffer``
both open it ``O_RDONLY`` and map it ``PROT_READ``), so it cannot disturb the
writer, whatever it is asked.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import math
import os
import sys
import time
from typing import TYPE_CHECKING, TextIO

from shmtf.reader.health import WriterStatus, snapshot
from shmtf.tools.dump import formats, views
from shmtf.tools.dump.echo import echo, parse_time
from shmtf.tools.dump.errors import DumpError, ExitCode
from shmtf.tools.dump.model import build_tree, frame_rows, health_code, health_text, usage
from shmtf.tools.dump.pace import Pacer, SegmentChanges
from shmtf.tools.dump.term import Terminal, detect, printable
from shmtf.tools.dump.watch import WatchState

from shmtf import _core
from shmtf.errors import (
    SegmentCorruptError,
    SegmentNotFoundError,
    SegmentStartingError,
    SegmentVersionError,
    TransformException,
)
from shmtf.naming import normalize_segment_name

if TYPE_CHECKING:
    from collections.abc import Callable, Sequence

    from shmtf.reader.buffer import Buffer
    from shmtf.reader.health import SegmentSnapshot
    from shmtf.tools.dump.echo import EchoResult

__all__ = ["build_parser", "main", "run"]

PROG = "shmtf-dump"
#: How long a snapshot is retried while the segment is being created or replaced by its writer.
SETTLE_S = 0.25
_RETRY_S = 0.02
#: How often ``echo`` looks for a writer that has not created the segment yet (a timed retry:
#: there is no notify word to sleep on before the segment exists).
WRITER_PROBE_S = 0.25
_WAIT_CHUNK_S = 3600.0  # one Buffer lookup's timeout while echo --rate waits without a limit

DESCRIPTION = """\
Show what the shmtf shared-memory segment holds: the writer's health, every
frame with its rates and ages, the frame tree, or one transform. It needs no
ROS and maps the segment read-only, so it never disturbs the writer.
"""

USAGE = """\
shmtf-dump [OPTIONS] [table]              summary of the header, then one row per frame
       shmtf-dump [OPTIONS] tree                 the frames as trees, one per root
       shmtf-dump [OPTIONS] echo TARGET SOURCE   one transform, like tf2_echo
       shmtf-dump VIEW --help                    the options of one view"""

EXIT_CODES = """\
exit codes:
  0  the segment is valid and its writer alive (and echo found the transform)
  1  another error (e.g. --render without Graphviz)
  2  bad command line
  3  no segment of that name: the writer is not running (start it: shmtf-writer),
     or this container does not share the host's /dev/shm (docs/containers.md)
  4  the writer is stale: no heartbeat for over 1 s, or it died creating the segment
  5  the writer stopped cleanly; the data shown is its last
  6  the segment is corrupt, or not an shmtf segment
  7  the segment has another format version (the message names both)
  8  echo: the transform could not be computed (tf2's error is printed)
"""

WAITING = """
waiting:
  --watch and echo sleep on the segment's notify word (a futex that the writer
  bumps and wakes after every store), so they wake as soon as the writer stores
  and use next to no CPU while nothing changes. Before a writer has created the
  segment there is nothing to sleep on: they look for it every 0.25 s.
"""

EPILOG = EXIT_CODES + WAITING + """
environment:
  SHMTF_SEGMENT, ROS_DOMAIN_ID  choose the default segment (/shmtf_domain_<ID>)
  NO_COLOR, FORCE_COLOR         turn colour off / on (colour is on for terminals only)
  COLUMNS                       the width to fit tables into

examples:
  shmtf-dump                                   # health and frame table
  shmtf-dump tree                              # who is whose parent
  shmtf-dump echo map base_link --rate 1       # like tf2_echo map base_link
  shmtf-dump echo map base_link --timeout 10   # wait up to 10 s for it to exist
  shmtf-dump echo odom base_link --time 1712345678.25
  shmtf-dump --watch                           # live rates and delays, like tf2_monitor
  shmtf-dump --json | jq '.frames[].name'      # schema: docs/dump-json-schema.json
  shmtf-dump --yaml                            # tf2's allFramesAsYAML, byte for byte
  shmtf-dump --dot --render frames.pdf         # like view_frames (needs Graphviz)
"""


# ---------------------------------------------------------------------- arguments


def _positive(kind: type[float] | type[int]) -> Callable[[str], float | int]:
    """An argparse ``type=`` taking numbers of ``kind`` above zero (intervals, rates, counts)."""

    def parse(text: str) -> float | int:
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
        if not value > 0:
            raise argparse.ArgumentTypeError(f"must be positive, not {text!r}")
        return value

    parse.__name__ = kind.__name__
    return parse


def _seconds(text: str) -> float:
    """``echo --timeout``: seconds, zero or more."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not value >= 0:
        raise argparse.ArgumentTypeError(f"must be zero or more seconds, not {text!r}")
    return value


def _time(text: str) -> int:
    """``echo --time``: exact decimal seconds, as argparse's error when it is not one."""
    try:
        return parse_time(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _add_common(p: argparse.ArgumentParser, top: bool, view: str = "table") -> None:
    """Options every view takes, before or after the view's name.

    On a view's parser they default to SUPPRESS, so an option given before the
    view's name is not reset by the view's parser.
    """

    def d(value: object) -> object:
        return value if top else argparse.SUPPRESS

    tree_like, table = view in ("table", "tree"), view == "table"
    g = p.add_argument_group("segment and output")
    g.add_argument("--segment", metavar="NAME", default=d(None),
                   help="segment to read "
                        "(default: $SHMTF_SEGMENT, else /shmtf_domain_$ROS_DOMAIN_ID)")
    # --- recordings (shmtf.bag): the views on a bag's /tf and /tf_static, with no writer ---
    g.add_argument("--bag", metavar="FILE", default=d(None),
                   help="read a recording (rosbag2 directory, sqlite3 or mcap; ROS 1 .bag) "
                        "instead of the segment: loaded whole into a private one (docs/bags.md)")
    g.add_argument("--tf-topic", metavar="TOPIC", default=d("/tf"),
                   help="with --bag: the topic of dynamic transforms (/tf)")
    g.add_argument("--static-topic", metavar="TOPIC", default=d("/tf_static"),
                   help="with --bag: the topic of static transforms (/tf_static)")
    # --- end of the recording options ---
    g.add_argument("--json", action="store_true", default=d(False),
                   help="machine-readable JSON (schema: docs/dump-json-schema.json); "
                        "one line per refresh with --watch or echo --rate")
    if tree_like:
        _add_formats(g, d)
    if table:
        _add_watch(g, d)
    if table or view == "echo":
        g.add_argument("--count", metavar="N", type=_positive(int), default=d(None),
                       help="stop after N refreshes (--watch) or N lookups (echo --rate)")
    if table:
        g.add_argument("--sort", choices=("id", "name"), default=d("id"),
                       help="row order: id (as frames first appeared, tf2's order) or name")
    g.add_argument("--color", choices=("auto", "always", "never"), default=d("auto"),
                   help="colour: auto (terminals only; honours NO_COLOR and FORCE_COLOR)")
    # For tests and reproducible docs: the CLOCK_MONOTONIC time (ns) to judge the heartbeat against.
    g.add_argument("--now-mono", type=int, default=d(None), help=argparse.SUPPRESS)


def _add_formats(g: argparse._ArgumentGroup, d: Callable[[object], object]) -> None:
    g.add_argument("--yaml", action="store_true", default=d(False),
                   help="tf2's allFramesAsYAML, byte for byte")
    g.add_argument("--dot", action="store_true", default=d(False),
                   help="a Graphviz graph of the tree, like view_frames")
    g.add_argument("--render", metavar="FILE", default=d(None),
                   help="with --dot: render the graph into FILE with Graphviz (format from the "
                        "extension: pdf, png, svg...)")


def _add_watch(g: argparse._ArgumentGroup, d: Callable[[object], object]) -> None:
    g.add_argument("--watch", action="store_true", default=d(False),
                   help="redraw the frame table, with the rates and delays seen, until Ctrl-C: "
                        "every --interval while data flows, and as soon as the writer stores "
                        "when nothing had changed (it sleeps on the segment's notify word)")
    g.add_argument("--interval", metavar="S", type=_positive(float), default=d(1.0),
                   help="seconds between --watch refreshes while data flows, and the longest "
                        "between two while nothing changes (default 1); a change after a quiet "
                        "spell is shown at once, but not sooner than S/2 (at most 1 s) after "
                        "the previous refresh")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser, with one sub-parser per view."""
    fmt = argparse.RawDescriptionHelpFormatter
    parser = argparse.ArgumentParser(prog=PROG, usage=USAGE, description=DESCRIPTION,
                                     epilog=EPILOG, formatter_class=fmt)
    _add_common(parser, top=True)
    sub = parser.add_subparsers(dest="view", metavar="VIEW", required=False, title="views")
    table = sub.add_parser("table", prog=f"{PROG} table",
                           help="the default view: summary and frame table",
                           description="Summary of the header, then one row per frame.",
                           epilog=EXIT_CODES, formatter_class=fmt)
    _add_common(table, top=False)
    tree = sub.add_parser("tree", prog=f"{PROG} tree", help="the frame tree, one per root",
                          description="The frames as an indented tree, one tree per root.\n"
                                      "Several roots, or a loop, are reported as warnings.",
                          epilog=EXIT_CODES, formatter_class=fmt)
    _add_common(tree, top=False, view="tree")
    ech = sub.add_parser(
        "echo", prog=f"{PROG} echo", help="one transform, like tf2_echo",
        description="The transform that maps points given in SOURCE into TARGET (the argument\n"
                    "order of tf2_echo and of Buffer.lookup): translation, rotation as a\n"
                    "quaternion (x, y, z, w) and as roll/pitch/yaw in radians and degrees, and\n"
                    "the 4x4 matrix. Printed once, or repeated with --rate.\n\n"
                    "A transform that cannot be computed yet (its frame not published yet,\n"
                    "the writer not started yet) is waited for: up to --timeout seconds, or\n"
                    "with --rate until it comes, as tf2_echo does. The wait wakes each time\n"
                    "the writer stores, so the transform is printed as soon as it exists.",
        epilog=EXIT_CODES + WAITING, formatter_class=fmt)
    ech.add_argument("target", metavar="TARGET", help="the frame the result maps points into")
    ech.add_argument("source", metavar="SOURCE", help="the frame the points are given in")
    ech.add_argument("--time", metavar="T", type=_time, default=0,
                     help="ROS time in seconds, e.g. 1712345678.25 (default 0: tf2's latest "
                          "common time)")
    ech.add_argument("--rate", metavar="HZ", type=_positive(float), default=None,
                     help="repeat HZ times a second until Ctrl-C (default: print once); like "
                          "tf2_echo, wait for the transform first")
    ech.add_argument("--timeout", metavar="S", type=_seconds, default=None,
                     help="wait up to S seconds for a transform that cannot be computed yet (a "
                          "frame not published yet, a writer not started yet), waking when the "
                          "writer stores; then exit 8 with tf2's error, or 3 if no writer came "
                          "(default: 0 once, no limit with --rate)")
    ech.add_argument("--precision", metavar="P", type=int, default=3, choices=range(0, 17),
                     help="decimals printed (default 3)")
    _add_common(ech, top=False, view="echo")
    return parser


def _validate(parser: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    args.view = args.view or "table"
    formats_given = [f for f in ("json", "yaml", "dot") if getattr(args, f)]
    if len(formats_given) > 1:
        given = " and ".join("--" + f for f in formats_given)
        parser.error(f"choose one output format, not {given}")
    if args.render and not args.dot:
        parser.error("--render goes with --dot")
    if args.view == "echo" and (args.yaml or args.dot):
        parser.error("echo prints one transform: --yaml and --dot describe the whole tree")
    if args.watch and args.view != "table":
        parser.error("--watch redraws the frame table" +
                     (" (echo repeats with --rate)" if args.view == "echo" else ""))
    if args.watch and (args.yaml or args.dot):
        parser.error("--watch redraws the frame table; use --json for a stream of documents")
    try:
        args.segment = normalize_segment_name(args.segment)
    except ValueError as exc:
        parser.error(str(exc) + _dev_shm_hint(args.segment))
    if args.bag is not None and args.watch:  # (recordings) a loaded bag does not change
        parser.error("--watch follows a live writer; a --bag is loaded whole and does not change")


def _dev_shm_hint(name: str | None) -> str:
    """For a path under /dev/shm (what ``ls /dev/shm`` shows): the name to give instead."""
    prefix = f"{_core.SHM_DIR}/"
    if name is None or not name.startswith(prefix) or "/" in name[len(prefix) :]:
        return ""
    bare = name[len(prefix) :]
    return f" (a segment is named without {prefix}: --segment {bare})"


# ---------------------------------------------------------------------- the snapshot


def _name_origin(explicit: bool) -> str:
    if explicit:
        return "the name was given with --segment"
    if os.environ.get("SHMTF_SEGMENT", "").strip():
        return "the name came from $SHMTF_SEGMENT"
    domain = os.environ.get("ROS_DOMAIN_ID", "").strip() or "0"
    return (f"the name is the default for ROS_DOMAIN_ID={domain} "
            "(--segment or $SHMTF_SEGMENT pick another)")


def take_snapshot(name: str, *, now_mono_ns: int | None = None, explicit: bool = True,
                  settle_s: float = SETTLE_S) -> SegmentSnapshot:
    """Read the segment once, riding out a writer that is creating or replacing it.

    Raises:
        DumpError: with NOT_FOUND, CORRUPT, VERSION or ERROR, and a message that says what to do.
    """
    deadline = time.monotonic() + settle_s
    while True:
        settling = time.monotonic() < deadline
        try:
            snap = snapshot(name)
        except SegmentStartingError as exc:  # not sized or formatted yet: being created
            if settling:
                time.sleep(_RETRY_S)
                continue
            raise DumpError(ExitCode.STALE,
                            f"{exc}, and has been for {settle_s:g} s: its writer died while "
                            "creating it, or hangs; start shmtf-writer again") from None
        except SegmentNotFoundError as exc:
            if settling:  # a writer replacing the segment unlinks it for a moment
                time.sleep(_RETRY_S)
                deadline = min(deadline, time.monotonic() + _RETRY_S)
                continue
            raise DumpError(ExitCode.NOT_FOUND, f"{exc}; {_name_origin(explicit)}") from None
        except SegmentVersionError as exc:
            raise DumpError(ExitCode.VERSION,
                            f"{name}: {exc}: the writer comes from another shmtf release; "
                            "use the shmtf-dump installed with it, or restart the writer "
                            "from this one") from None
        except SegmentCorruptError as exc:
            if settling:  # still being created: size or magic not written yet
                time.sleep(_RETRY_S)
                continue
            raise DumpError(ExitCode.CORRUPT, f"{name}: {exc}") from None
        except OSError as exc:
            raise DumpError(ExitCode.ERROR, f"{name}: cannot open the segment: {exc}") from None
        if snap.status in (WriterStatus.STARTING, WriterStatus.SUPERSEDED) and settling:
            time.sleep(_RETRY_S)
            continue
        if now_mono_ns is not None:
            snap = dataclasses.replace(snap, taken_mono_ns=now_mono_ns)
        return snap


# ---------------------------------------------------------------------- running a view


@dataclasses.dataclass
class _Out:
    """Where output goes, and how each stream is drawn."""

    stdout: TextIO
    stderr: TextIO
    term: Terminal
    err_term: Terminal

    def lines(self, lines: Sequence[str]) -> None:
        """Print lines on stdout and flush (``--watch`` must show each refresh at once)."""
        self.stdout.write("".join(line + "\n" for line in lines))
        self.stdout.flush()

    def note(self, message: str) -> None:
        """What the tool is doing (waiting), on stderr: stdout stays what the view prints."""
        self.stderr.write(f"{PROG}: {message}\n")
        self.stderr.flush()

    def warn(self, message: str) -> None:
        """A warning on stderr: stdout stays what the view prints, for pipes."""
        self.stderr.write(f"{PROG}: " + self.err_term.style(f"warning: {message}", "yellow") + "\n")
        self.stderr.flush()

    def error(self, message: str) -> None:
        """An error on stderr."""
        self.stderr.write(f"{PROG}: " + self.err_term.style(f"error: {message}", "red") + "\n")
        self.stderr.flush()


def _health_warnings(snap: SegmentSnapshot) -> list[str]:
    """A warning when the writer is not alive: every view still shows the data."""
    if snap.status is WriterStatus.ALIVE or _is_bag(snap):
        return []
    return [f"writer {snap.writer_pid_text}: {health_text(snap)}"]


def _is_bag(snap: SegmentSnapshot) -> bool:
    """(recordings) Whether the snapshot is of a segment ``--bag`` loaded (not a live writer's)."""
    return snap.name.startswith("/shmtf_dump_bag_")


def _exit_code(snap: SegmentSnapshot) -> ExitCode:
    """The view's exit code (and its JSON's): the writer's health, or OK for a loaded ``--bag``,
    whose segment is closed by design (no writer ever ran on it)."""
    code = health_code(snap)
    return ExitCode.OK if code is ExitCode.CLOSED and _is_bag(snap) else code


def _show_table(args: argparse.Namespace, snap: SegmentSnapshot, out: _Out) -> ExitCode:
    """The default view: summary and frame table (or its JSON)."""
    code = _exit_code(snap)
    use, rows = usage(snap), frame_rows(snap, args.sort)
    warnings = (_health_warnings(snap) + views.tree_warnings(build_tree(snap.frames))
                + views.publisher_warnings(rows))
    if args.json:
        out.lines([formats.dumps(formats.table_doc(snap, use, rows, exit_code=code,
                                                   warnings=warnings))])
        return code
    out.lines([*views.summary_lines(snap, use, out.term), "", *views.table_lines(rows, out.term)])
    for w in warnings:
        out.warn(w)
    return code


def _show_tree(args: argparse.Namespace, snap: SegmentSnapshot, out: _Out) -> ExitCode:
    """``tree``: one tree per root, warnings for several roots and loops (or its JSON)."""
    code = _exit_code(snap)
    tree = build_tree(snap.frames)
    rows = frame_rows(snap)
    lines, tree_warn = views.tree_lines(tree, rows, out.term)
    warnings = _health_warnings(snap) + tree_warn + views.publisher_warnings(rows)
    if args.json:
        out.lines([formats.dumps(formats.tree_doc(snap, usage(snap), tree, exit_code=code,
                                                  warnings=warnings))])
        return code
    out.lines(lines)
    for w in warnings:
        out.warn(w)
    return code


def _show_yaml(args: argparse.Namespace, snap: SegmentSnapshot, out: _Out) -> ExitCode:
    """``--yaml``: tf2's bytes exactly (a newline is added only for a terminal)."""
    text = formats.yaml_text(snap)
    if out.term.is_tty and not text.endswith("\n"):
        text += "\n"  # "[]" has no newline in tf2; a terminal's prompt should not follow it
    out.stdout.write(text)
    out.stdout.flush()
    for w in _health_warnings(snap):
        out.warn(w)
    return _exit_code(snap)


def _show_dot(args: argparse.Namespace, snap: SegmentSnapshot, out: _Out) -> ExitCode:
    """``--dot``: the graph source, or with ``--render`` the file Graphviz draws from it."""
    source = formats.dot_text(snap, build_tree(snap.frames))
    if args.render:
        fmt = formats.render_dot(source, args.render)
        out.stderr.write(f"{PROG}: wrote {args.render} ({fmt})\n")
    else:
        out.stdout.write(source)
        out.stdout.flush()
    for w in _health_warnings(snap):
        out.warn(w)
    return _exit_code(snap)


def _echo_wait_s(args: argparse.Namespace) -> float:
    """How long ``echo`` waits for its transform (and for a writer): ``--timeout``, else none
    for a single lookup and no limit with ``--rate`` (tf2_echo waits until the transform is
    there)."""
    if args.timeout is not None:
        return float(args.timeout)
    return math.inf if args.rate is not None else 0.0


def _wait_text(seconds: float) -> str:
    return "Ctrl-C to stop" if math.isinf(seconds) else f"up to {seconds:g} s; Ctrl-C to stop"


def _echo_snapshot(args: argparse.Namespace, out: _Out) -> SegmentSnapshot:
    """``echo``'s first snapshot: waiting (``--timeout``, ``--rate``) for a writer not there yet.

    There is no segment to sleep on before the writer creates it, so this is a timed retry,
    every :data:`WRITER_PROBE_S` seconds.
    """
    deadline = args.started_mono + _echo_wait_s(args)
    noted = False
    while True:
        try:
            return take_snapshot(args.segment, now_mono_ns=args.now_mono, explicit=args.explicit)
        except DumpError as exc:
            left = deadline - time.monotonic()
            if exc.code is not ExitCode.NOT_FOUND or left <= 0:
                raise
            if not noted:
                out.note(f"waiting for the writer ({_wait_text(_echo_wait_s(args))}): "
                         f"{printable(exc.message)}")
                noted = True
            time.sleep(min(left, WRITER_PROBE_S))


def _await_transform(args: argparse.Namespace, buffer: Buffer, out: _Out,
                     error: TransformException) -> tuple[EchoResult | None,
                                                         TransformException | None]:
    """Wait for a transform that cannot be computed yet, until ``echo``'s deadline.

    The wait is the Buffer's lookup with a timeout: it sleeps on the segment's notify word
    and looks again each time the writer stores, so the transform is printed as soon as it
    can be computed. Returns the result, or the last error once the time is up.
    """
    wait_s = _echo_wait_s(args)
    out.note(f"waiting for the transform from {printable(args.source)} into "
             f"{printable(args.target)} ({_wait_text(wait_s)}): "
             f"{type(error).__name__}: {printable(str(error))}")
    deadline = args.started_mono + wait_s
    while True:
        left = deadline - time.monotonic()
        if left <= 0:
            return None, error
        try:
            return echo(buffer, args.target, args.source, args.time,
                        timeout_s=min(left, _WAIT_CHUNK_S)), None
        except TransformException as exc:
            error = exc


def _show_echo(args: argparse.Namespace, snap: SegmentSnapshot, out: _Out) -> ExitCode:
    """Look the transform up once, or ``--rate`` times a second; the code is the last lookup's.

    A failed lookup gives NO_TRANSFORM; otherwise the writer's health decides,
    re-read before every repeated lookup so that a writer dying mid-echo shows. The first
    lookup waits (``--timeout``; with ``--rate`` until Ctrl-C by default) for a transform
    that cannot be computed yet; the repeats are on the ``--rate`` schedule, sleeping between.
    """
    from shmtf.reader.buffer import Buffer  # only echo needs a Buffer (and numpy)

    repeat = args.rate is not None
    limit = args.count if repeat else 1
    code, done = ExitCode.NO_TRANSFORM, 0  # Ctrl-C before any transform came: none was found
    warned: list[str] = []  # a repeating echo repeats a warning only when it changes
    with Buffer(name=snap.name, timeout=0.0) as buffer:
        try:
            next_at = time.monotonic()
            while limit is None or done < limit:
                if done:
                    snap = take_snapshot(snap.name, now_mono_ns=args.now_mono)
                result: EchoResult | None = None
                error: TransformException | None = None
                try:
                    result = echo(buffer, args.target, args.source, args.time)
                except TransformException as exc:
                    error = exc
                gave_up = False
                if not done and error is not None and _echo_wait_s(args) > 0:
                    result, error = _await_transform(args, buffer, out, error)
                    gave_up = error is not None  # --timeout passed: a --rate echo ends too
                    snap = take_snapshot(snap.name, now_mono_ns=args.now_mono)  # health now
                    next_at = time.monotonic()  # the --rate schedule starts with the transform
                code = ExitCode.NO_TRANSFORM if error is not None else _exit_code(snap)
                warnings = _health_warnings(snap)
                if args.json:
                    doc = formats.echo_doc(args.target, args.source, args.time, result,
                                           error=error, exit_code=code, warnings=warnings)
                    out.lines([formats.dumps(doc, lines=repeat)])
                else:
                    if result is not None:
                        out.lines(views.echo_lines(result, args.precision))
                    else:
                        out.error(f"{type(error).__name__}: {printable(str(error))}")
                    if warnings != warned:
                        for w in warnings:
                            out.warn(w)
                        warned = warnings
                done += 1
                if gave_up or (limit is not None and done >= limit):
                    break
                next_at += 1.0 / args.rate
                time.sleep(max(0.0, next_at - time.monotonic()))  # the schedule is the clock
        except KeyboardInterrupt:
            pass  # Ctrl-C is how a repeating echo ends
    return code


def _watch(args: argparse.Namespace, out: _Out) -> ExitCode:
    """``--watch``: refresh until Ctrl-C or ``--count``, surviving a writer's restart or absence.

    When each refresh happens is :class:`~shmtf.tools.dump.pace.Pacer`'s: every ``--interval``
    while data flows, at once when a quiet segment changes (it sleeps on the notify word).
    """
    refresh, code = 0, ExitCode.OK
    changes = SegmentChanges(args.segment)
    pacer = Pacer(changes, args.interval)
    # refreshes are at least min_gap_s apart, from their starts; half of it leaves room for a
    # snapshot taking longer than the previous one's
    state = WatchState(min_window_s=pacer.min_gap_s / 2)
    try:
        while args.count is None or refresh < args.count:
            refresh += 1
            pacer.refreshing()
            try:
                snap = take_snapshot(args.segment, now_mono_ns=args.now_mono,
                                     explicit=args.explicit)
            except DumpError as exc:  # keep watching: the writer may come (back)
                code = exc.code
                if args.json:
                    lines = [formats.dumps(formats.error_doc(exc.code, exc.message, args.segment),
                                           lines=True)]
                else:
                    lines = [f"refresh {refresh}: {printable(exc.message)}",
                             "waiting... (Ctrl-C to stop)"]
            else:
                code = _exit_code(snap)
                rows = frame_rows(snap, args.sort)
                state.update(snap, rows, time.monotonic_ns())
                if args.json:
                    doc = formats.table_doc(snap, usage(snap), rows, exit_code=code,
                                            warnings=_health_warnings(snap), view="watch")
                    lines = [formats.dumps(doc, lines=True)]
                else:
                    lines = views.watch_lines(snap, rows, refresh, args.interval, out.term)
            if out.term.is_tty and not args.json:
                out.stdout.write("\x1b[H\x1b[2J")  # home and clear, as watch(1) redraws
            elif refresh > 1 and not args.json:
                lines = ["", *lines]
            out.lines(lines)
            if args.count is not None and refresh >= args.count:
                break
            pacer.sleep()
    except KeyboardInterrupt:
        pass  # Ctrl-C is how --watch ends; the code is the last refresh's
    finally:
        changes.close()
    return code


_VIEWS: dict[str, Callable[[argparse.Namespace, SegmentSnapshot, _Out], ExitCode]] = {
    "table": _show_table,
    "tree": _show_tree,
    "echo": _show_echo,
    "yaml": _show_yaml,
    "dot": _show_dot,
}


def run(args: argparse.Namespace, stdout: TextIO, stderr: TextIO) -> ExitCode:
    """Run the view ``args`` asks for; return the exit code (failures print their message)."""
    out = _Out(stdout, stderr, detect(stdout, color=args.color), detect(stderr, color=args.color))
    if args.bag is not None:
        return _run_on_bag(args, out)
    return _run_view(args, out)


# --- recordings (shmtf.bag): --bag loads the recording into a segment of its own, shows it ---
def _run_on_bag(args: argparse.Namespace, out: _Out) -> ExitCode:
    """Load ``--bag`` whole into a private segment, run the view on it, remove the segment.

    The segment's writer (the load) has stopped cleanly, which is what a recording is: a view
    whose only complaint is that gives 0, and the health line is replaced by the load's summary.
    """
    import secrets

    from shmtf.bag import BagError, load_bag
    from shmtf.segment import unlink_segment

    name = f"/shmtf_dump_bag_{os.getpid()}_{secrets.token_hex(4)}"
    try:
        loaded = load_bag(args.bag, segment=name, tf_topic=args.tf_topic,
                          static_topic=args.static_topic)
    except (BagError, ImportError) as exc:
        if args.json:
            out.lines([formats.dumps(formats.error_doc(ExitCode.ERROR, str(exc), args.bag))])
        out.error(printable(str(exc)))
        return ExitCode.ERROR
    try:
        out.note(printable(loaded.report.summary()))  # stderr: stdout is the view's
        for line in loaded.report.problems:
            out.warn(printable(line))
        args.segment, args.explicit = name, True
        return _run_view(args, out)
    finally:
        unlink_segment(name)
# --- end of the recording part ---


def _run_view(args: argparse.Namespace, out: _Out) -> ExitCode:
    args.started_mono = time.monotonic()  # echo's --timeout counts from here
    try:
        if args.watch:
            return _watch(args, out)
        if args.view == "echo":
            snap = _echo_snapshot(args, out)
        else:
            snap = take_snapshot(args.segment, now_mono_ns=args.now_mono, explicit=args.explicit)
        view = "yaml" if args.yaml else "dot" if args.dot else args.view
        return _VIEWS[view](args, snap, out)
    except DumpError as exc:
        if args.json:
            out.lines([formats.dumps(formats.error_doc(exc.code, exc.message, args.segment))])
        out.error(printable(exc.message))
        return exc.code


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``shmtf-dump`` console script; returns the exit code."""
    parser = build_parser()
    raw = list(sys.argv[1:] if argv is None else argv)
    args = parser.parse_args(raw)
    args.explicit = args.segment is not None
    _validate(parser, args)
    try:
        return int(run(args, sys.stdout, sys.stderr))
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:  # `shmtf-dump | head`: stop quietly, as a tool killed by SIGPIPE would
        with contextlib.suppress(OSError):
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, sys.stdout.fileno())
        return 141
