"""shmtf-dump shows who publishes each frame, and flags a frame that two nodes publish.

The writer records the publishing node as each frame's tf2 authority; with format v2 the
segment also keeps the previous publisher when it changes (``other_authority``) and counts the
changes. These tests build the snapshot by hand (the rendering is the dump's job; recording
is the writer's and storage's, tested in tests/writer/), then check the table, the tree, the
warnings and both JSON documents (against docs/dump-json-schema.json).
"""

from __future__ import annotations

from shmtf.reader.health import FrameInfo, SegmentSnapshot, snapshot
from shmtf.tools.dump import formats, views
from shmtf.tools.dump.model import build_tree, frame_rows, usage
from shmtf.tools.dump.term import Terminal
from shmtf.writer import TransformStore
from support.dump import schema_validator
from support.store import unique_name

S = 1_000_000_000


def _snapshot() -> SegmentSnapshot:
    """A real segment's header, with frames as a v2 segment would report them."""
    name = unique_name()
    store = TransformStore.create(
        name, max_frames=8, ring_capacity=8, name_capacity=16, heartbeat_hz=0
    )
    try:
        header = snapshot(name).header
    finally:
        store.close()
        store.unlink()
    frames = [
        FrameInfo(
            "odom",
            "map",
            "dynamic",
            3,
            9 * S,
            8 * S,
            "/ekf_node",
            3,
            499 * S,
            other_authority="/amcl",
            authority_changes=2,
        ),
        FrameInfo("map", None, "none", 0, 0, 0, "", 0, 0),
        FrameInfo("base_link", "odom", "dynamic", 2, 9 * S, 8 * S, "/ekf_node", 2, 499 * S),
    ]
    return SegmentSnapshot(name, 4096, header, frames, int(header["heartbeat_mono_ns"]))


def test_the_table_has_a_publisher_column_and_names_both_nodes_of_a_doubly_published_frame():
    rows = frame_rows(_snapshot())
    lines = views.table_lines(rows, Terminal(width=None))
    assert lines[0].split()[-1] == "PUBLISHER"
    by_frame = {line.split()[0]: line for line in lines[1:]}
    assert by_frame["odom"].endswith("/ekf_node + /amcl")
    assert by_frame["base_link"].endswith("/ekf_node")
    assert by_frame["map"].endswith("-")


def test_a_doubly_published_frame_is_flagged_with_both_nodes_in_the_warnings_and_the_tree():
    snap = _snapshot()
    rows = frame_rows(snap)
    warnings = views.publisher_warnings(rows)
    assert warnings == [
        "frame odom has two publishers: /ekf_node and /amcl (the publisher changed 2 times)"
    ]
    lines, _ = views.tree_lines(build_tree(snap.frames), rows, Terminal(width=None))
    odom = next(line for line in lines if "odom" in line)
    assert "from /ekf_node and /amcl (two publishers)" in odom
    base = next(line for line in lines if "base_link" in line)
    assert "from /ekf_node" in base and "two publishers" not in base


def test_the_json_documents_carry_the_publishers_and_follow_the_schema():
    snap = _snapshot()
    rows = frame_rows(snap)
    validate = schema_validator()
    table = formats.table_doc(
        snap,
        usage(snap),
        rows,
        exit_code=0,  # type: ignore[arg-type]
        warnings=views.publisher_warnings(rows),
    )
    odom = next(f for f in table["frames"] if f["name"] == "odom")
    assert (odom["authority"], odom["other_authority"], odom["authority_changes"]) == (
        "/ekf_node",
        "/amcl",
        2,
    )
    tree = formats.tree_doc(
        snap,
        usage(snap),
        build_tree(snap.frames),
        exit_code=0,  # type: ignore[arg-type]
        warnings=[],
    )
    pubs = {f["name"]: f["publishers"] for f in tree["frames"]}
    assert pubs == {"map": [], "odom": ["/ekf_node", "/amcl"], "base_link": ["/ekf_node"]}
    assert validate(table) == [] and validate(tree) == []
