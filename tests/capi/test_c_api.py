"""The public C API (shmtf.h) and the C++ Buffer (shmtf/buffer.hpp) against Python, bit for bit.

libshmtf is built with the project's CMakeLists.txt and the system compiler; two probe programs
(tests/c/probe.c through the C API, tests/c/probe.cpp through shmtf::Buffer) answer the same
questions as Python's Buffer. They must decode the golden segments, and on live segments of
random trees written by the Python store give Python's answers: the same bits for every
translation, rotation and stamp, the same exception classes and the same messages.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import random
from pathlib import Path

import numpy as np
import pytest
from support.children import Child, run_child
from support.clib import (
    ask,
    bits,
    compile_probe,
    hex_floats,
    ros_include_flags,
)
from support.paths import GOLDEN, REPO
from support.store import S, open_store_and_buffer, unique_name

from shmtf import _core

EPOCH = 1_700_000_000 * S


@pytest.fixture(scope="module")
def probes(tmp_path_factory, clib_prefix):
    """(c_probe, cpp_probe, cpp_probe_without_ros_headers) built against an installed libshmtf."""
    work, prefix = tmp_path_factory.mktemp("probes"), clib_prefix
    return (
        compile_probe(prefix, work / "probe_c", "c"),
        compile_probe(prefix, work / "probe_cpp", "c++", ros_include_flags()),
        compile_probe(prefix, work / "probe_cpp_plain", "c++", ["-DSHMTF_NO_ROS_MESSAGES"]),
    )


# ---------------------------------------------------------------- golden segments


def _golden_in_shm(case: str) -> str:
    name = unique_name()
    Path("/dev/shm", name).write_bytes((GOLDEN / f"{case}.bin").read_bytes())
    return name


@pytest.mark.parametrize("case", ["empty", "tree", "wrapped"])
def test_c_and_cpp_programs_decode_the_golden_segments(probes, case):
    spec = json.loads((GOLDEN / f"{case}.json").read_text("utf-8"))
    name = _golden_in_shm(case)
    try:
        for probe in probes[:2]:
            cmds = [f"attach\t{name}"]
            cmds += [
                f"lookup\t{q['target']}\t{q['source']}\t{q['time_ns']}" for q in spec["lookups"]
            ]
            replies = ask(probe, [*cmds, "frames"])
            assert replies[0].ok, replies[0].message
            for q, rep in zip(spec["lookups"], replies[1:-1], strict=True):
                if "error" in q:
                    assert not rep.ok and rep.exception == q["error"], (probe.name, q, rep)
                    continue
                assert rep.ok, (probe.name, q, rep.message)
                assert int(rep.fields[0]) == q["stamp_ns"]
                got = hex_floats(rep.fields[1:8])
                np.testing.assert_allclose(got[:3], q["translation"], rtol=0, atol=1e-12)
                np.testing.assert_allclose(got[3:], q["rotation"], rtol=0, atol=1e-12)
            if probe is probes[0]:
                frames = [line.split("\t") for line in replies[-1].lines]
                assert [f[0] for f in frames] == [f["name"] for f in spec["frames"]]
                kinds = {"none": 0, "dynamic": 1, "static": 2}
                assert [int(f[2]) for f in frames] == [kinds[f["kind"]] for f in spec["frames"]]
    finally:
        Path("/dev/shm", name).unlink()


# ---------------------------------------------------------------- live random trees


def _random_quat(rng: random.Random) -> tuple[float, float, float, float]:
    q = [rng.gauss(0, 1) for _ in range(4)]
    n = math.sqrt(sum(v * v for v in q))
    scale = 1.0 + rng.choice([0.0, 0.0, 0.003, -0.004])  # some off-norm, inside tf2's tolerance
    return tuple(v / n * scale for v in q)  # type: ignore[return-value]


def _fill_random_tree(store, rng: random.Random, base: int) -> tuple[list[str], list[int]]:
    """Frames in two trees, static and dynamic, re-parented now and then; returns names, stamps."""
    n = rng.randint(4, 12)
    names = [f"f{i}" for i in range(n)]
    stamps = sorted({base + rng.randint(0, 3 * S) for _ in range(rng.randint(2, 9))})
    for i in range(1, n):
        if i == n // 2 + 1 and rng.random() < 0.5:
            continue  # frame i stays a root: a second, unconnected tree
        parents = [names[rng.randrange(i)] for _ in range(2)]
        if rng.random() < 0.3:
            t = tuple(rng.uniform(-3, 3) for _ in range(3))
            store.set_transform(
                parents[0], names[i], 0, t, _random_quat(rng), static=True, authority="static"
            )
            continue
        for k, st in enumerate(rng.sample(stamps, rng.randint(1, len(stamps)))):
            parent = parents[1] if k == 2 and rng.random() < 0.3 else parents[0]  # re-parenting
            t = tuple(rng.uniform(-3, 3) for _ in range(3))
            store.set_transform(
                parent, names[i], st, t, _random_quat(rng), authority=f"node{i % 3}"
            )
    return names, stamps


def _times(rng: random.Random, stamps: list[int]) -> list[int]:
    lo, hi = stamps[0], stamps[-1]
    return [0, *stamps, lo - 1, hi + 1, lo - S, hi + S, *(rng.randint(lo, hi) for _ in range(4))]


def _python_answer(fn) -> tuple:
    try:
        t = fn()
    except Exception as exc:  # every answer, raised or returned, is compared
        return ("err", type(exc).__name__, str(exc))
    return ("ok", t.stamp_ns, bits(tuple(t.translation) + tuple(t.rotation)))


def _probe_answer(rep) -> tuple:
    if not rep.ok:
        return ("err", rep.exception, rep.message)
    return ("ok", int(rep.fields[0]), bits(hex_floats(rep.fields[1:8])))


def test_c_and_cpp_lookups_are_bit_identical_to_python_on_random_trees(probes, capsys):
    rng = random.Random(20261215)
    counts = {"lookup": 0, "full": 0, "can": 0, "many_stamps": 0, "errors": 0, "texts": 0}
    for tree in range(24):
        base = EPOCH if tree % 2 else rng.randint(1, 50) * S  # epoch-scale and small stamps
        with open_store_and_buffer() as (store, buf):
            names, stamps = _fill_random_tree(store, rng, base)
            seg = store.name
            odd = ["nope", "", "/f0"]
            cmds, expect = [f"attach\t{seg}"], [("ok",)]
            for _ in range(60):
                a, b = (rng.choice(odd if rng.random() < 0.08 else names) for _ in range(2))
                for t in _times(rng, stamps)[: rng.randint(3, 10)]:
                    cmds.append(f"lookup\t{a}\t{b}\t{t}")
                    expect.append(_python_answer(lambda a=a, b=b, t=t: buf.lookup(a, b, t)))
                    counts["lookup"] += 1
                f, t2 = rng.choice(names), rng.choice(_times(rng, stamps))
                cmds.append(f"full\t{a}\t{t2}\t{b}\t{t}\t{f}")
                expect.append(
                    _python_answer(
                        lambda a=a, b=b, t=t, t2=t2, f=f: buf.lookup_full(a, t2, b, t, f)
                    )
                )
                counts["full"] += 1
                cmds.append(f"can\t{a}\t{b}\t{t}")
                ok, msg = buf.can_transform(a, b, t, return_debug_tuple=True)
                expect.append(("can", ok, msg))
                counts["can"] += 1
            c_rep = ask(probes[0], [*cmds, "yaml", "string"])
            cpp_rep = ask(probes[1], [*cmds, "yaml", "string"])
            for cmd, exp, rc, rcpp in zip(cmds, expect, c_rep, cpp_rep, strict=False):
                if exp[0] == "can":
                    assert rc.ok == exp[1] and rcpp.ok == exp[1], cmd
                    if not exp[1]:
                        assert rc.message == exp[2] == rcpp.message, cmd
                    continue
                if exp == ("ok",):
                    assert rc.ok and rcpp.ok
                    continue
                assert _probe_answer(rc) == exp, (cmd, _probe_answer(rc), exp)
                assert _probe_answer(rcpp) == exp, (cmd, _probe_answer(rcpp), exp)
                counts["errors"] += exp[0] == "err"
            assert c_rep[-2].text == buf.all_frames_as_yaml() == cpp_rep[-2].text
            assert c_rep[-1].text == buf.all_frames_as_string() == cpp_rep[-1].text
            counts["texts"] += 2
            # batches: the kernel and the per-stamp path, C and C++ against Python's lookup_many
            lo, hi = stamps[0], stamps[-1]
            for _ in range(6):
                a, b = rng.sample(names, 2)
                k = rng.choice([3, 40, 200])
                st = sorted(rng.randint(lo, hi) for _ in range(k))
                line = f"many\t{a}\t{b}\t{k}\t" + "\t".join(map(str, st))
                try:
                    tr, rot = buf.lookup_many(a, b, np.array(st, dtype=np.int64))
                    exp_rows = [bits(tuple(tr[i]) + tuple(rot[i])) for i in range(k)]
                except Exception as exc:
                    exp_rows = ("err", type(exc).__name__, str(exc))
                for rep in (
                    ask(probes[0], [f"attach\t{seg}", line])[1],
                    ask(probes[1], [f"attach\t{seg}", line])[1],
                ):
                    if isinstance(exp_rows, tuple):
                        assert ("err", rep.exception, rep.message) == exp_rows
                    else:
                        got = [bits(hex_floats(r.split("\t"))) for r in rep.lines]
                        assert got == exp_rows
                counts["many_stamps"] += k
    with capsys.disabled():
        print(f"\nC and C++ vs Python, bit-identical: {counts}")
    assert counts["errors"] > 1000 and counts["lookup"] - counts["errors"] > 3000


def test_cpp_buffer_without_ros_headers_gives_the_same_answers(probes):
    with open_store_and_buffer() as (store, _buf):
        store.set_transform("map", "odom", EPOCH, (1.0, 2.0, 3.0), (0.0, 0.0, 0.0, 1.0))
        store.set_transform("map", "odom", EPOCH + S, (2.0, 2.0, 3.0), (0.0, 0.0, 0.6, 0.8))
        seg = store.name
        cmds = [
            f"attach\t{seg}",
            f"lookup\tmap\todom\t{EPOCH + S // 3}",
            "lookup\tmap\tnope\t0",
            f"lookup\tmap\todom\t{EPOCH + 2 * S}",
        ]
        for line_c, line_plain in zip(ask(probes[1], cmds), ask(probes[2], cmds), strict=True):
            assert line_c == line_plain


def test_c_api_reports_a_missing_segment_and_the_default_name(probes):
    rep = ask(probes[0], ["attach\tshmtf_never_created_here"])[0]
    assert not rep.ok and rep.fields[0] == "E_NOT_FOUND"
    assert "the shmtf writer is not running" in rep.message
    assert ask(probes[0], ["attach\ta/b"])[0].fields[0] == "E_USAGE"


def test_c_time_text_is_the_python_time_text(probes):
    ns = [0, 1, -1, 1_185_500, EPOCH + 623_357_348_000, 2**31 * S, -(2**62), 2**63 - 1]
    for v, rep in zip(ns, ask(probes[0], [f"time\t{v}" for v in ns]), strict=True):
        assert rep.fields[0] == _core.time_text(v)


def test_the_documented_c_example_builds_and_prints_what_the_doc_says(tmp_path, clib_prefix):
    """docs/c-api.md's worked example is tests/c/example.c, verbatim, and gives the output shown."""
    from support.clib import PROBES, SANITIZE, _run

    doc = (REPO / "docs" / "c-api.md").read_text()
    source = (PROBES / "example.c").read_text()
    assert f"```c\n{source}```" in doc
    exe = tmp_path / "example"
    _run(
        [
            "gcc",
            "-std=c11",
            "-Wall",
            "-Werror",
            str(PROBES / "example.c"),
            f"-I{clib_prefix / 'include' / 'shmtf'}",
            f"-L{clib_prefix / 'lib'}",
            "-lshmtf",
            f"-Wl,-rpath,{clib_prefix / 'lib'}",
            *SANITIZE,
            "-o",
            str(exe),
        ]
    )
    with open_store_and_buffer() as (store, _buf):
        for i in range(6):  # 1 m/s along x, 100 Hz for 50 ms before t = EPOCH + 5 s
            stamp = EPOCH + 5 * S - (5 - i) * 10_000_000
            store.set_transform(
                "map",
                "base_link",
                stamp,
                ((stamp - EPOCH) / S, 0.0, 0.0),
                (0.0, 0.0, 0.0, 1.0),
                authority="doc",
            )
        out = run_child([exe, store.name], check=True)
    shown = doc.split("for a robot driving along x at 1 m/s:\n\n```\n", 1)[1].split("```", 1)[0]
    assert out.stdout == shown


def test_the_documented_cpp_example_is_in_the_doc_and_runs(tmp_path, clib_prefix):
    from support.clib import PROBES, compile_cpp

    doc = (REPO / "docs" / "cpp.md").read_text()
    source = (PROBES / "example.cpp").read_text()
    assert f"```cpp\n{source}```" in doc
    exe = compile_cpp(clib_prefix, PROBES / "example.cpp", tmp_path / "example_cpp")
    with open_store_and_buffer() as (store, buf):
        store.set_transform("map", "base_link", EPOCH, (1.0, 2.0, 0.0), (0.0, 0.0, 0.0, 1.0))
        out = run_child([exe], check=True, env={**os.environ, "SHMTF_SEGMENT": store.name})
        yaml = buf.all_frames_as_yaml()
    lines = out.stdout.splitlines()
    assert lines[0] == "base_link at (1.000, 2.000) in map"
    assert lines[1].startswith('no lidar_top yet: "lidar_top" passed to lookupTransform')
    assert out.stdout.endswith(yaml)


def test_cpp_buffer_before_the_writer_is_up_answers_like_an_empty_tf2_buffer(probes):
    name = unique_name()
    replies = ask(probes[1], [f"attach\t{name}", "lookup\tmap\todom\t0", "yaml", "string"])
    assert replies[0].fields[0] == "E_NOT_FOUND"  # the probe reports isAttached() == false
    assert replies[1].exception == "LookupException"
    assert "the shmtf writer is not running" in replies[1].message
    assert replies[2].text == "[]" and replies[3].text == ""


@pytest.mark.parametrize("deskew", [False, True])
def test_cpp_transform_pointcloud_matches_python_transform_points(tmp_path, clib_prefix, deskew):
    """PointCloud2 with float32 x y z, an intensity and a float64 field: xyz mapped as Python maps
    them (then rounded to float32), every other byte copied; with deskew a stamp per point."""
    from support.clib import PROBES, compile_cpp

    exe = compile_cpp(clib_prefix, PROBES / "cloud.cpp", tmp_path / "cloud")
    n = 40
    with open_store_and_buffer() as (store, buf):
        for i in range(12):
            stamp = EPOCH + i * 10_000_000
            yaw = 0.05 * i
            store.set_transform(
                "map",
                "lidar",
                stamp,
                (0.1 * i, 2.0, 0.5),
                (0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2)),
            )
        stamp = EPOCH + 5_000_000
        args = [str(exe), store.name, "map", "lidar", str(stamp), str(n)] + (
            ["1"] if deskew else []
        )
        out = run_child(args, check=True).stdout.splitlines()
        pts = np.array(
            [[np.float32(0.5 * i), np.float32(-0.25 * i), np.float32(1.0 + i)] for i in range(n)],
            dtype=np.float64,
        )
        stamps = [stamp + 1_000_000 * i for i in range(n)] if deskew else stamp
        want = buf.transform_points(pts, "map", "lidar", stamps).astype(np.float32)
    assert out[0] == "ok\tmap", out[0]
    rows = [[float.fromhex(v) for v in line.split("\t")] for line in out[1:]]
    got = np.array([r[:3] for r in rows], dtype=np.float32)
    assert got.tobytes() == want.tobytes()
    assert [r[3] for r in rows] == [100.0 + i for i in range(n)]  # intensity copied
    assert [r[4] for r in rows] == [1e-3 * i for i in range(n)]  # the float64 field copied


def test_c_reader_re_attaches_by_itself_after_a_writer_restart(probes):
    """A restarted writer supersedes the segment; the C reader's next call maps the new one."""
    from shmtf.writer import TransformStore

    name = unique_name()
    first = TransformStore.create(name=name, max_frames=8, ring_capacity=8, name_capacity=16)
    second = None
    proc = Child([probes[0]], events=False)

    def say(line: str) -> str:
        proc.write_line(line)
        return proc.next_line(timeout=30.0)

    try:
        first.set_transform("map", "odom", 5, (1.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0))
        assert say(f"attach\t{name}") == "ok"
        assert say("lookup\tmap\todom\t0").startswith("ok\t5\t")
        first.close()  # the writer stops; a new one starts on the same name
        second = TransformStore.create(name=name, max_frames=8, ring_capacity=8, name_capacity=16)
        second.set_transform("world", "odom", 7, (2.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0))
        reply = say("lookup\tworld\todom\t0").split("\t")
        assert reply[:2] == ["ok", "7"] and float.fromhex(reply[2]) == 2.0, reply
        assert say("lookup\tmap\todom\t0").split("\t")[:3] == ["err", "E_LOOKUP", "LookupException"]
    finally:
        proc.close_stdin()
        with contextlib.suppress(AssertionError):
            proc.wait_exit(30.0)
        proc.kill()
        for st in (first, second):
            if st is not None:
                st.close()
        Path("/dev/shm", name).unlink(missing_ok=True)
