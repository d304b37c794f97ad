"""launch/shmtf_writer.launch.xml: its structure, checked without ROS's launch (not on PyPI).

``launch_xml`` cannot be installed from PyPI here, so the file is read as XML and its one
condition evaluated the way launch does: ``$(var x)`` replaced by the argument's value, then
``$(eval '...')`` evaluated as a Python expression (launch's EvalSubstitution).
"""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET

import pytest
from support.paths import REPO

LAUNCH = REPO / "launch" / "shmtf_writer.launch.xml"


def evaluate(text: str, args: dict[str, str]) -> str:
    """``$(var ...)`` and then ``$(eval '...')`` substituted, as launch evaluates them."""
    text = re.sub(r"\$\(var (\w+)\)", lambda m: args[m.group(1)], text)
    match = re.fullmatch(r"\$\(eval '(.*)'\)", text, flags=re.S)
    return str(eval(match.group(1), {}, {})) if match else text  # what launch does


def truthy(value: str) -> bool:
    """launch's IfCondition: 'true'/'1' or 'false'/'0', case-insensitive."""
    assert value.lower() in ("true", "false", "1", "0"), value
    return value.lower() in ("true", "1")


def segment_setters() -> list[tuple[ET.Element, ET.Element]]:
    """(group, set_env) for each set_env of SHMTF_SEGMENT, with the group that scopes it."""
    root = ET.parse(LAUNCH).getroot()
    return [
        (group, env)
        for group in root.iter("group")
        for env in group.findall("set_env")
        if env.get("name") == "SHMTF_SEGMENT"
    ]


def test_no_node_sets_shmtf_segment_unconditionally():
    root = ET.parse(LAUNCH).getroot()
    for node in root.iter("node"):
        assert all(e.get("name") != "SHMTF_SEGMENT" for e in node.iter("env")), (
            "a node's <env> has no condition: an empty segment argument would override "
            "$SHMTF_SEGMENT set outside launch"
        )
    top = [e for e in root.findall("set_env") if e.get("name") == "SHMTF_SEGMENT"]
    assert not top, "set_env at the top level would leak into the including launch file"


@pytest.mark.parametrize(("segment", "sets"), [("", False), ("/robot_a", True), ("shmtf_x", True)])
def test_shmtf_segment_is_set_only_when_the_segment_argument_is_given(segment, sets):
    (pair,) = segment_setters()
    group, env = pair
    assert group.get("scoped", "true").lower() == "true", "the group must scope set_env"
    assert group.find("node") is not None, "the writer's node must be in that group"
    assert "unless" not in env.attrib
    args = {"segment": segment}
    assert truthy(evaluate(env.get("if", "true"), args)) is sets
    assert evaluate(env.get("value", ""), args) == segment
