"""The overlay in the core (shmtf/core/overlay.h), tested in C on its own and against Python.

tests/capi/c/overlay_test.c is compiled with the core's sources alone (no Python): it builds a
shared segment (a writer's map -> odom -> base) and a local one (a Buffer's own base -> tool,
then a map -> odom that shadows the shared odom) in memory, links them and prints what the
overlay answers: canonical ids, a lookup through both, the frame order and tf2's
allFramesAsString. A Python Buffer given the same transforms (the shared ones from a writer's
segment, its own through set_transform_static) must answer the same.
"""

from __future__ import annotations

import shutil
import subprocess

import pytest
from support.clib import PROBES
from support.paths import REPO
from support.store import S, open_store_and_buffer

from shmtf import _core

pytestmark = pytest.mark.skipif(shutil.which("gcc") is None, reason="no C compiler")

CORE = REPO / "shmtf" / "core"
SOURCES = ["segment.c", "lookup.c", "names.c", "text.c", "overlay.c", "store.c"]
LOCAL = 1 << 21  # SHMTF_LOCAL_BASE


@pytest.fixture(scope="module")
def overlay_steps(tmp_path_factory) -> list[dict]:
    """The C program's two reports (local tool only; then the local odom too), parsed."""
    exe = tmp_path_factory.mktemp("overlay") / "overlay_test"
    subprocess.run(
        ["gcc", "-std=c11", "-O2", "-Wall", "-Wextra", "-Werror", "-Wno-missing-field-initializers",
         f"-I{CORE}", f"-I{REPO / 'shmtf' / 'include'}", str(PROBES / "overlay_test.c"),
         *(str(CORE / s) for s in SOURCES), "-lm", "-o", str(exe)],
        check=True, capture_output=True, text=True,
    )  # fmt: skip
    out = subprocess.run([str(exe)], check=True, capture_output=True, text=True).stdout
    steps, lines = [], out.splitlines(keepends=True)
    while lines:
        step: dict = {"find": {}}
        while lines[0].startswith("find "):
            _, name, cid = lines.pop(0).split()
            step["find"][name] = int(cid)
        _, _, _, *xyz = lines.pop(0).split()
        step["lookup"] = [float(v) for v in xyz]
        step["order"] = lines.pop(0).split()[1:]
        n = int(lines.pop(0).split()[1])
        text = ""
        while len(text) < n:
            text += lines.pop(0)
        step["text"] = text
        steps.append(step)
    return steps


def test_the_core_overlay_resolves_names_walks_both_segments_and_orders_frames(overlay_steps):
    first, second = overlay_steps
    # shared ids are the writer's (odom first: a child before its parent); tool is local
    assert first["find"] == {"map": 2, "odom": 1, "base": 3, "tool": LOCAL + 1}
    assert first["lookup"] == [1.0, 1.0, 1.0]  # shared odom (1, 0, 0) + base + local tool
    # the local odom has a cache: the name means it now, and the walk takes its (5, 0, 0)
    assert second["find"]["odom"] == LOCAL + 3
    assert second["find"]["map"] == 2  # only a parent locally: the shared frame
    assert second["lookup"] == [5.0, 1.0, 1.0]
    # the Buffer's order: the shared frames first, the local ones learned after them
    assert first["order"] == second["order"] == ["odom", "map", "base", "tool"]
    expected = (
        "Frame odom exists with parent map.\n"
        "Frame base exists with parent odom.\n"
        "Frame tool exists with parent base.\n"
    )
    assert first["text"] == second["text"] == expected


def test_a_python_buffer_with_the_same_transforms_answers_as_the_core_overlay(overlay_steps):
    pytest.importorskip("geometry_msgs.msg")
    from shmtf.messages import to_transform_stamped

    def msg(parent: str, child: str, t: tuple[float, float, float]):
        return to_transform_stamped(_core.Transform(t, (0.0, 0.0, 0.0, 1.0), S, parent, child))

    first, second = overlay_steps
    with open_store_and_buffer() as (store, buf):
        store.set_transform("map", "odom", S, (1.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0), static=True)
        store.set_transform("odom", "base", S, (0.0, 1.0, 0.0), (0.0, 0.0, 0.0, 1.0), static=True)
        buf.lookup("map", "base")  # attached, the shared frames known
        buf.set_transform_static(msg("base", "tool", (0.0, 0.0, 1.0)), "test")
        assert buf.lookup("map", "tool").translation.tolist() == first["lookup"]
        assert buf.all_frames_as_string() == first["text"]
        buf.set_transform_static(msg("map", "odom", (5.0, 0.0, 0.0)), "test")
        assert buf.lookup("map", "tool").translation.tolist() == second["lookup"]
        assert buf.all_frames_as_string() == second["text"]
