"""shmtf-dump's machine formats: JSON against its schema, YAML against tf2, DOT as view_frames."""

from __future__ import annotations

import json
import re
import shutil

import pytest
from shmtf.tools.tf2check.reference import ReferenceBufferCore
from support.dump import (
    IDENTITY,
    S,
    check_golden,
    fill_robot,
    mask,
    pinned,
    run_many,
    schema_validator,
    store,
    yaw,
)

RUNS = {
    "table": ["--json"],
    "tree": ["tree", "--json"],
    "echo": ["echo", "odom", "camera_optical_frame", "--json"],
    "echo_error": ["echo", "map", "nowhere", "--json"],
    "echo_rate": ["echo", "odom", "laser", "--json", "--rate", "100", "--count", "2"],
    "watch": ["--watch", "--json", "--count", "2", "--interval", "0.02"],
    "yaml": ["--yaml"],
    "dot": ["--dot"],
}


@pytest.fixture(scope="module")
def robot():
    """(store, {run: completed process}) for RUNS on the robot segment."""
    with store() as st:
        fill_robot(st)
        procs = run_many({k: [*pinned(st), *args] for k, args in RUNS.items()})
        yield st, procs


@pytest.fixture(scope="module")
def validate():
    return schema_validator()


def _docs(proc) -> list[dict]:
    return (
        [json.loads(line) for line in proc.stdout.splitlines() if line.strip()]
        if proc.stdout.startswith('{"')
        else [json.loads(proc.stdout)]
    )


@pytest.mark.parametrize("run", ["table", "tree", "echo", "echo_error", "echo_rate", "watch"])
def test_json_of_every_view_parses_and_follows_the_schema(robot, validate, run):
    _, procs = robot
    docs = _docs(procs[run])
    assert docs
    for doc in docs:
        assert validate(doc) == [], doc
        assert doc["exit_code"] == procs[run].returncode


def test_json_lines_for_streams(robot):
    _, procs = robot
    for run, view in (("watch", "watch"), ("echo_rate", "echo")):
        lines = procs[run].stdout.splitlines()
        assert len(lines) == 2
        assert all(json.loads(line)["view"] == view for line in lines)


def test_json_golden_table_tree_echo(robot):
    st, procs = robot
    for run in ("table", "tree", "echo", "echo_error"):
        check_golden(f"json_{run}.json", mask(procs[run].stdout, st))


def test_json_table_content(robot):
    _, procs = robot
    doc = json.loads(procs["table"].stdout)
    seg = doc["segment"]
    assert seg["writer"]["status"] == "alive" and seg["writer"]["heartbeat_age_s"] == 0.25
    assert seg["counters"]["overwritten"] == 4 and seg["counters"]["rejected_total"] == 3
    assert seg["counters"]["rejected"]["TF_OLD_DATA"] == 1
    rows = {f["name"]: f for f in doc["frames"]}
    assert rows["base_link"]["newest_ns"] == 103_100_000_000  # ints, exact
    # writer time 103.25 s at the heartbeat, 0.25 s ago: the newest sample, 103.1 s, is 0.4 s old
    assert rows["base_link"]["age_s"] == pytest.approx(0.4)
    assert rows["laser"]["newest_ns"] is None and rows["map"]["kind"] == "none"


def test_json_echo_error_carries_tf2s_message(robot):
    _, procs = robot
    doc = json.loads(procs["echo_error"].stdout)
    assert procs["echo_error"].returncode == 8 and doc["transform"] is None
    assert doc["error"] == {
        "type": "LookupException",
        "message": '"nowhere" passed to lookupTransform argument source_frame does not exist. ',
    }


def test_schema_rejects_what_it_should(validate):
    """The checker is not vacuous: wrong documents fail it."""
    good = {
        "schema_version": 1,
        "view": "error",
        "exit_code": 3,
        "error": {"kind": "not_found", "message": "m", "segment": "/x"},
    }
    assert validate(good) == []
    for bad in (
        {**good, "exit_code": 42},
        {**good, "view": "nope"},
        {**good, "extra": 1},
        {**good, "error": {"kind": "not_found", "message": "m"}},
        {**good, "schema_version": 2},
    ):
        assert validate(bad), bad


def test_mini_validator_agrees_with_jsonschema_when_both_exist(robot):
    pytest.importorskip("jsonschema")
    from support.dump import SCHEMA, mini_validate

    schema = json.loads(SCHEMA.read_text())
    _, procs = robot
    for run in ("table", "tree", "echo", "watch"):
        for doc in _docs(procs[run]):
            assert mini_validate(schema, doc, schema) == []
    broken = json.loads(procs["table"].stdout)
    broken["frames"][0]["kind"] = "sometimes"
    assert mini_validate(schema, broken, schema)


# ---------------------------------------------------------------------- YAML


YAML_BLOCK = re.compile(
    r"(?P<name>[^\n]*): \n"
    r"  parent: '(?P<parent>[^\n]*)'\n"
    r"  broadcaster: '(?P<broadcaster>[^\n]*)'\n"
    r"  rate: (?P<rate>\d+\.\d{3})\n"
    r"  most_recent_transform: (?P<newest>\d+\.\d{6})\n"
    r"  oldest_transform: (?P<oldest>\d+\.\d{6})\n"
    r"  buffer_length: (?P<length>\d+\.\d{3})\n"
)


def test_yaml_follows_tf2s_format_rules(robot):
    """TF2-FACTS.md, "Text outputs": NAME: (trailing space), six indented keys, 3/6/3 decimals."""
    _, procs = robot
    text = procs["yaml"].stdout
    check_golden("yaml.txt", text)
    blocks = list(YAML_BLOCK.finditer(text))
    assert "".join(m.group(0) for m in blocks) == text  # nothing else, nothing between
    by_name = {m["name"]: m for m in blocks}
    assert list(by_name) == ["odom", "base_link", "laser", "camera_link", "camera_optical_frame"]
    assert by_name["laser"]["rate"] == "10000.000"  # static: 1 sample over 100 µs
    assert by_name["laser"]["newest"] == "0.000000" and by_name["laser"]["length"] == "0.000"
    assert by_name["base_link"]["rate"] == f"{8 / 0.7:.3f}"
    assert by_name["base_link"]["broadcaster"] == "ekf_node"


def _same_inserts(ref: ReferenceBufferCore, st) -> None:
    """The same transforms into the segment and into the tf2 reference model."""
    calls = [
        ("map", "odom", 1 * S, (0, 0, 0), IDENTITY, False, "amcl"),
        ("map", "odom", 2 * S + 250_000_000, (1, 0, 0), IDENTITY, False, "amcl"),
        ("odom", "base", 2 * S, (0, 1, 0), yaw(10), False, "ekf"),
        ("odom", "base", 2 * S + 1, (0, 1, 0), yaw(11), False, "ekf"),
        ("base", "laser", 0, (0, 0, 1), IDENTITY, True, "rsp"),
        ("/base", "/imu", 5 * S, (0, 0, 1), IDENTITY, True, ""),
    ]
    for parent, child, stamp, t, q, static, auth in calls:
        ref.set_transform(parent, child, stamp, t, q, static=static, authority=auth)
        st.set_transform(parent, child, stamp, t, q, static=static, authority=auth)


def test_yaml_is_byte_identical_to_tf2s_all_frames_as_yaml():
    with store(ring_capacity=64) as st:
        ref = ReferenceBufferCore()
        empty = run_many({"empty": [*pinned(st), "--yaml"]})["empty"]
        assert empty.stdout == ref.all_frames_as_yaml() == "[]"
        _same_inserts(ref, st)
        out = run_many({"yaml": [*pinned(st), "--yaml"]})["yaml"]
        assert out.stdout == ref.all_frames_as_yaml()


# ---------------------------------------------------------------------- DOT


def test_dot_is_a_view_frames_graph(robot):
    _, procs = robot
    text = procs["dot"].stdout
    check_golden("dot.gv", text)
    assert text.startswith("digraph G {\n") and text.endswith("}\n")
    edges = re.findall(r'^"([^"]*)" -> "([^"]*)"\[label=" Broadcaster: ', text, re.M)
    assert ("map", "odom") in edges and ("camera_link", "camera_optical_frame") in edges
    assert len(edges) == 5  # one per frame with data, as in the YAML
    assert "Average rate: 11.429\\n" in text  # view_frames prints the YAML number str()-ed
    assert '"Recorded at time: 103.25"' in text and '}->"map";' in text


def test_dot_escapes_quotes_in_names():
    with store() as st:
        st.set_transform(
            'we"ird',
            "back\\slash",
            0,
            (0, 0, 0),
            IDENTITY,
            static=True,
            authority='a "quoted" node',
        )
        st.set_clock(1 * S)
        text = run_many({"dot": [*pinned(st), "--dot"]})["dot"].stdout
        assert '"we\\"ird" -> "back\\\\slash"' in text
        assert 'Broadcaster: a \\"quoted\\" node' in text


@pytest.mark.skipif(shutil.which("dot") is None, reason="Graphviz (dot) is not installed")
def test_render_writes_a_pdf_with_graphviz(tmp_path):
    with store() as st:
        fill_robot(st)
        out = tmp_path / "frames.pdf"
        proc = run_many({"r": [*pinned(st), "--dot", "--render", str(out)]})["r"]
        assert proc.returncode == 0, proc.stderr
        assert out.read_bytes().startswith(b"%PDF") and f"wrote {out}" in proc.stderr
        assert proc.stdout == ""
