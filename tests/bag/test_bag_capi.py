"""A recording's segment, kept under a shared-memory name, read from C (shmtf.h) and C++
(shmtf::Buffer) with Python's answers bit for bit."""

from __future__ import annotations

import random

import pytest

pytest.importorskip("rosbags")

from shmtf.tools.tf2check.bags import write_bag
from support.clib import ask, bits, compile_probe, have_compilers, hex_floats, ros_include_flags
from support.store import unique_name

import shmtf
from shmtf.segment import unlink_segment

S = 1_000_000_000

pytestmark = pytest.mark.skipif(not have_compilers(), reason="needs cc and c++")


@pytest.fixture(scope="module")
def probes(tmp_path_factory, clib_prefix):
    work = tmp_path_factory.mktemp("bag_probes")
    return (
        compile_probe(clib_prefix, work / "probe_c", "c"),
        compile_probe(clib_prefix, work / "probe_cpp", "c++", ros_include_flags()),
    )


def _answer(fn):
    try:
        t = fn()
    except Exception as exc:
        return ("err", type(exc).__name__, str(exc))
    return ("ok", t.stamp_ns, bits(tuple(t.translation) + tuple(t.rotation)))


def _probe(rep):
    if not rep.ok:
        return ("err", rep.exception, rep.message)
    return ("ok", int(rep.fields[0]), bits(hex_floats(rep.fields[1:8])))


def test_c_and_cpp_open_a_kept_bag_segment_and_answer_as_python(tmp_path, probes):
    rng = random.Random(17)
    recs = [("/tf_static", 1, [("base_link", "lidar", 0, (0.1, 0.2, 1.0), (0.0, 0.0, 0.6, 0.8))])]
    for i in range(2000):  # 200 s at 10 Hz: past a live writer's ring and cache time
        stamp = 1_700_000_000 * S + i * S // 10
        yaw = rng.uniform(-1, 1)
        recs.append(
            (
                "/tf",
                10 + i,
                [("odom", "base_link", stamp, (i * 0.1, rng.random(), 0.0), (0, 0, yaw, 1))],
            )
        )
    name = "/" + unique_name()
    buf = shmtf.Buffer.from_bag(write_bag(tmp_path / "c", recs), segment=name)
    try:
        cmds, expect = [f"attach\t{name}"], [("attached",)]
        for _ in range(60):
            t = 1_700_000_000 * S + rng.randint(-5 * S, 205 * S)
            cmds.append(f"lookup\todom\tlidar\t{t}")
            expect.append(_answer(lambda t=t: buf.lookup("odom", "lidar", t)))
        for probe in probes:
            replies = ask(probe, [*cmds, "yaml", "string"])
            assert replies[0].ok, replies[0]
            for cmd, exp, rep in zip(cmds[1:], expect[1:], replies[1:], strict=False):
                assert _probe(rep) == exp, cmd
            assert replies[-2].text == buf.all_frames_as_yaml()
            assert replies[-1].text == buf.all_frames_as_string()
        assert any(e[0] == "err" for e in expect) and any(e[0] == "ok" for e in expect)
    finally:
        buf.close()
        unlink_segment(name)
