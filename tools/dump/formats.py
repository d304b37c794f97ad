"""Machine formats: JSON (``--json``), tf2's YAML (``--yaml``), Graphviz (``--dot``, ``--render``).

* JSON documents follow ``docs/dump-json-schema.json`` (``schema_version`` 1).
  Times are integer nanoseconds, as in the segment: stamps exceed 2^53, so
  read them with a parser that keeps big integers (Python's does).
* YAML is tf2's ``BufferCore::allFramesAsYAML`` byte for byte, as
  :func:`shmtf.reader.health.frames_yaml` formats it (in the C core).
* DOT is the graph ``view_frames`` draws from that YAML: one edge per frame,
  from its parent, labelled with broadcaster, rate, buffer length and stamps,
  and a legend with the time it was recorded at (here the writer's time).
"""

from __future__ import annotations

import dataclasses
import json
import shutil
import subprocess
from pathlib import Path
from typing import TYPE_CHECKING, Any

from shmtf.reader.health import frames_yaml
from shmtf.tools.dump.errors import DumpError, ExitCode

from shmtf import _core

if TYPE_CHECKING:
    from shmtf.reader.health import SegmentSnapshot
    from shmtf.tools.dump.echo import EchoResult
    from shmtf.tools.dump.model import FrameRow, FrameTree, Usage

__all__ = [
    "SCHEMA_VERSION",
    "dot_text",
    "dumps",
    "echo_doc",
    "error_doc",
    "render_dot",
    "segment_doc",
    "table_doc",
    "tree_doc",
    "yaml_text",
]

#: Version of the JSON documents; raised on any incompatible change to docs/dump-json-schema.json.
SCHEMA_VERSION = 1

_STATES = {
    _core.STATE_INITIALIZING: "initializing",
    _core.STATE_OPEN: "open",
    _core.STATE_CLOSED: "closed",
    _core.STATE_SUPERSEDED: "superseded",
}


def dumps(doc: dict[str, Any], *, lines: bool = False) -> str:
    """Serialize a document: indented for one-shot output, one line each in streams (JSON Lines)."""
    if lines:
        return json.dumps(doc, ensure_ascii=False, separators=(",", ":"))
    return json.dumps(doc, ensure_ascii=False, indent=2)


def segment_doc(snap: SegmentSnapshot, use: Usage) -> dict[str, Any]:
    """The header as JSON: identity, writer health, capacities and their use, counters."""
    h = snap.header
    rejected = {k: int(v) for k, v in h["rejected"].items()}
    writer: dict[str, Any] = {"pid": int(h["writer_pid"])}
    here = snap.writer_pid_here
    if here is not None and here != writer["pid"]:  # another pid namespace than the writer's
        writer["pid_here"] = here or None
    return {
        "name": snap.name,
        "format_version": int(h["format_version"]),
        "segment_size": int(h["segment_size"]),
        "mapped_size": snap.mapped_size,
        "incarnation": f"{int(h['incarnation']):#018x}",
        "created_realtime_ns": int(h["created_realtime_ns"]),
        "writer": {
            **writer,
            "state": _STATES.get(int(h["state"]), str(h["state"])),
            "status": snap.status.value,
            "heartbeat_age_s": snap.heartbeat_age_s,
            "clock": "sim" if int(h["clock_kind"]) == _core.CLOCK_SIM else "system",
            "time_ns": snap.writer_time_ns,
        },
        "capacities": {
            "max_frames": use.max_frames,
            "ring_capacity": use.ring_capacity,
            "name_capacity": use.name_capacity,
            "cache_time_ns": int(h["cache_time_ns"]),
        },
        "usage": {
            "frames": use.frames,
            "static": use.static,
            "dynamic": use.dynamic,
            "parent_only": use.parent_only,
            "fullest_ring": use.fullest_ring,
            "fullest_ring_frame": use.fullest_ring_frame,
            "longest_name": use.longest_name,
            "longest_name_frame": use.longest_name_frame,
        },
        "counters": {
            "stored": int(h["stored"]),
            "messages": int(h["messages"]),
            "overwritten": int(h["overwritten"]),
            "clears": int(h["clears"]),
            "rejected_total": use.rejected_total,
            "rejected": rejected,
        },
    }


def _frame_doc(row: FrameRow, watch: bool) -> dict[str, Any]:
    doc = dataclasses.asdict(row)
    if not watch:
        for key in ("observed_hz", "delay_s", "max_delay_s"):
            doc.pop(key)
    return doc


def table_doc(snap: SegmentSnapshot, use: Usage, rows: list[FrameRow], *, exit_code: ExitCode,
              warnings: list[str], view: str = "table") -> dict[str, Any]:
    """The default view (and each ``--watch`` refresh) as JSON."""
    return {
        "schema_version": SCHEMA_VERSION,
        "view": view,
        "exit_code": int(exit_code),
        "segment": segment_doc(snap, use),
        "frames": [_frame_doc(r, watch=view == "watch") for r in rows],
        "warnings": warnings,
    }


def tree_doc(snap: SegmentSnapshot, use: Usage, tree: FrameTree, *, exit_code: ExitCode,
             warnings: list[str]) -> dict[str, Any]:
    """The tree as JSON: flat, in drawing order, so a 1000-deep chain does not nest 1000 levels."""
    info = {f.name: f for f in snap.frames}
    return {
        "schema_version": SCHEMA_VERSION,
        "view": "tree",
        "exit_code": int(exit_code),
        "segment": segment_doc(snap, use),
        "roots": list(tree.roots),
        "loops": [list(loop) for loop in tree.loops],
        "frames": [
            {
                "name": line.name,
                "parent": tree.parents.get(line.name),
                "depth": line.depth,
                "children": list(tree.children.get(line.name, [])),
                "publishers": list(info[line.name].publishers) if line.name in info else [],
            }
            for line in tree.lines
        ],
        "warnings": warnings,
    }


def echo_doc(target: str, source: str, requested_ns: int, result: EchoResult | None, *,
             error: BaseException | None, exit_code: ExitCode,
             warnings: list[str]) -> dict[str, Any]:
    """One ``echo`` lookup as JSON: the transform, or tf2's error."""
    doc: dict[str, Any] = {
        "schema_version": SCHEMA_VERSION,
        "view": "echo",
        "exit_code": int(exit_code),
        "target": target,
        "source": source,
        "requested_time_ns": requested_ns,
        "transform": None,
        "error": None,
        "warnings": warnings,
    }
    if result is not None:
        doc["transform"] = {
            "stamp_ns": result.stamp_ns,
            "translation": list(result.translation),
            "rotation_xyzw": list(result.rotation),
            "rpy_rad": list(result.rpy_rad),
            "rpy_deg": list(result.rpy_deg),
            "matrix": [list(row) for row in result.matrix],
        }
    if error is not None:
        doc["error"] = {"type": type(error).__name__, "message": str(error)}
    return doc


def error_doc(code: ExitCode, message: str, segment: str | None) -> dict[str, Any]:
    """What ``--json`` prints when there is nothing to show: no segment, a corrupt one..."""
    return {
        "schema_version": SCHEMA_VERSION,
        "view": "error",
        "exit_code": int(code),
        "error": {"kind": code.kind, "message": message, "segment": segment},
    }


def yaml_text(snap: SegmentSnapshot) -> str:
    """tf2's allFramesAsYAML of the snapshot, byte for byte (``[]`` for a buffer without frames)."""
    return frames_yaml(snap.frames)


def _dot_escape(text: str) -> str:
    """Text for inside a double-quoted DOT string: backslashes, quotes and newlines escaped."""
    return text.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n")


def _dot_id(text: str) -> str:
    return '"' + _dot_escape(text) + '"'


def _as_view_frames(value: str) -> str:
    """A YAML number as view_frames shows it: parsed by PyYAML, printed with ``str``."""
    return str(float(value))


def dot_text(snap: SegmentSnapshot, tree: FrameTree) -> str:
    """A Graphviz digraph of the tree, as view_frames draws it (and valid for any frame name).

    The numbers are taken from tf2's YAML of each frame, as view_frames takes
    them, so the graph and ``--yaml`` always agree.
    """
    out = ["digraph G {"]
    for frame in snap.frames:
        entry = frames_yaml([frame])
        if not entry or entry == "[]":
            continue  # a frame known only as a parent, or emptied by a clear: not in tf2's YAML
        rate, newest, oldest, length = (
            line.partition(": ")[2] for line in entry.splitlines()[-4:]
        )
        newline = "\\n"  # Graphviz's line break inside a label
        label = newline.join([
            f" Broadcaster: {_dot_escape(frame.authority)}",
            f"Average rate: {_as_view_frames(rate)}",
            f"Buffer length: {_as_view_frames(length)}",
            f"Most recent transform: {_as_view_frames(newest)}",
            f"Oldest transform: {_as_view_frames(oldest)}",
            "",
        ])
        out.append(f'{_dot_id(frame.parent or "")} -> {_dot_id(frame.name)}[label="{label}"];')
    if len(out) == 1:
        return 'digraph G { "No tf data received" }\n'
    out.append("edge [style=invis];")
    out.append(' subgraph cluster_legend { style=bold; color=black; label ="view_frames Result";')
    out.append(f'"Recorded at time: {snap.writer_time_ns / 1e9}"[ shape=plaintext ] ;')
    roots = [r for r in tree.roots if tree.children.get(r)] or [tree.lines[0].name]
    out.append(f"}}->{_dot_id(roots[0])};")
    out.append("}")
    return "\n".join(out) + "\n"


def render_dot(source: str, path: str) -> str:
    """Render DOT ``source`` into ``path`` with Graphviz; the format comes from the extension.

    Returns:
        The Graphviz format used (``pdf``, ``png``, ``svg``...).

    Raises:
        DumpError: Graphviz is not installed, or ``dot`` failed.
    """
    dot = shutil.which("dot")
    if dot is None:
        raise DumpError(ExitCode.ERROR,
                        "--render needs Graphviz's `dot`, which is not installed "
                        "(apt install graphviz); --dot alone prints the graph source")
    fmt = Path(path).suffix.lstrip(".").lower() or "pdf"
    try:
        proc = subprocess.run([dot, f"-T{fmt}", "-o", path], input=source.encode(),
                              capture_output=True, timeout=60, check=False)
    except subprocess.TimeoutExpired:
        raise DumpError(ExitCode.ERROR, "Graphviz took over 60 s to render the graph") from None
    if proc.returncode != 0:
        why = proc.stderr.decode(errors="replace").strip() or f"exit status {proc.returncode}"
        raise DumpError(ExitCode.ERROR, f"Graphviz could not render {path!r} as {fmt}: {why}")
    return fmt
