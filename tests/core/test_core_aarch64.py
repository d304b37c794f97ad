"""The C core on aarch64 (NVIDIA Orin), from this x86 machine.

``tools/dev/check-aarch64.sh`` cross-compiles the core and shows the acquire/release instructions
its seqlock compiles to; ``check-aarch64.sh build`` cross-builds libshmtf with CMakeLists.txt,
the C and C++ probe programs of the C API tests against it, and a threaded seqlock stress
(tests/core/c/seqlock_threads.c). Under qemu-user the probes must answer every question on the
golden segments and on live random trees byte for byte as the x86 build does (hex floats: the
same bits), and the stress must find no torn read. docs/platforms.md says what this proves and
what it does not: qemu on x86 runs aarch64 code with x86's stronger memory ordering.
"""

from __future__ import annotations

import json
import math
import os
import random
import re
import shutil
import subprocess
from pathlib import Path

import pytest
from support.children import run_child
from support.clib import compile_cpp, compile_probe, ros_include_flags
from support.paths import C_PROGRAMS, DEV_TOOLS, GOLDEN, REPO
from support.store import unique_name

SCRIPT = DEV_TOOLS / "check-aarch64.sh"
SYSROOT = "/usr/aarch64-linux-gnu"
S = 1_000_000_000
STRESS_SECONDS = float(os.environ.get("SHMTF_AARCH64_STRESS_SECONDS", "3"))

needs_cross = pytest.mark.skipif(
    shutil.which("aarch64-linux-gnu-gcc") is None, reason="no aarch64 cross compiler"
)


def _why_no_run() -> str | None:
    for tool in ("aarch64-linux-gnu-gcc", "aarch64-linux-gnu-g++", "qemu-aarch64", "cmake", "gcc"):
        if shutil.which(tool) is None:
            return f"{tool} is not installed (tools/run-tests installs the aarch64 tools as root)"
    if not Path(SYSROOT, "lib").is_dir():
        return f"no aarch64 C library in {SYSROOT}"
    return None


needs_qemu = pytest.mark.skipif(_why_no_run() is not None, reason=str(_why_no_run()))


@needs_cross
def test_core_cross_compiles_for_aarch64_with_acquire_and_release_instructions():
    out = run_child(["bash", SCRIPT], timeout=600, check=True).stdout
    lookup = re.search(r"lookup\.o: (.*)", out).group(1)
    store = re.search(r"store\.o: (.*)", out).group(1)
    # readers: acquire loads of seq and acquire fences; writer: release stores and fences
    assert "ldar" in lookup and "dmb" in lookup
    assert "stlr" in store and "dmb" in store


def test_the_aarch64_script_compiles_the_core_with_the_flags_of_cmakelists():
    """Both must build the same code: -ffp-contract=off above all (no fused multiply-adds)."""
    cmake = (REPO / "CMakeLists.txt").read_text("utf-8")
    want = re.search(r"set\(SHMTF_CORE_FLAGS([^)]*)\)", cmake).group(1).split()
    have = re.search(r"CORE_FLAGS=\(([^)]*)\)", SCRIPT.read_text("utf-8")).group(1).split()
    assert have == want


# ---------------------------------------------------------------- under qemu-user


@pytest.fixture(scope="module")
def arm(tmp_path_factory) -> Path:
    """The aarch64 programs (check-aarch64.sh build), in OUT/bin."""
    out = tmp_path_factory.mktemp("aarch64")
    env = {**os.environ, "PROBE_CXXFLAGS": " ".join(ros_include_flags())}
    res = subprocess.run(
        ["bash", str(SCRIPT), "build", str(out)],
        capture_output=True,
        text=True,
        env=env,
        check=False,
    )
    log = out / "cmake.log"
    assert res.returncode == 0, res.stderr + (log.read_text()[-3000:] if log.exists() else "")
    assert res.stdout.count("ARM aarch64") == 4, res.stdout
    return out / "bin"


@pytest.fixture(scope="module")
def native(tmp_path_factory, clib_prefix) -> dict[str, Path]:
    """The same probes built for this machine (the x86 answers)."""
    work = tmp_path_factory.mktemp("native")
    return {
        "c": compile_probe(clib_prefix, work / "probe_c", "c"),
        "cpp": compile_probe(clib_prefix, work / "probe_cpp", "c++", ros_include_flags()),
        "cloud": compile_cpp(clib_prefix, C_PROGRAMS / "cloud.cpp", work / "cloud"),
    }


def _qemu(program: Path) -> list[str]:
    return ["qemu-aarch64", "-L", SYSROOT, str(program)]


def _answers(cmd: list[str], commands: list[str]) -> str:
    res = subprocess.run(
        cmd,
        input="\n".join(commands) + "\n",
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    assert res.returncode == 0, res.stderr
    return res.stdout


def _compare(arm: Path, native: dict[str, Path], c_cmds: list[str], cpp_cmds: list[str]) -> None:
    """The aarch64 probes answer exactly what the x86 ones do; a good part are not errors."""
    for lang, cmds in (("c", c_cmds), ("cpp", cpp_cmds)):
        want = _answers([str(native[lang])], cmds)
        got = _answers(_qemu(arm / f"probe_{lang}"), cmds)
        assert got.splitlines() == want.splitlines(), lang
        heads = [ln for ln in want.splitlines() if ln.startswith(("ok", "err"))]
        oks = sum(h.startswith("ok") for h in heads)
        assert oks >= 20 and 4 * oks >= len(heads), (lang, oks, len(heads))


def _questions(name: str, frames: list[str], stamps: list[int], rng: random.Random) -> tuple:
    """(C probe commands, C++ probe commands) over every pair of frames at telling times."""
    lo, hi = min(stamps), max(stamps)
    times = sorted({0, *stamps, lo - 1, hi + 1, *(rng.randint(lo, hi) for _ in range(3))})
    both = [f"attach\t{name}"]
    for target in frames:
        for source in frames:
            both += [f"lookup\t{target}\t{source}\t{t}" for t in times]
            both.append(f"can\t{target}\t{source}\t{times[-1]}")
            both.append(f"many\t{target}\t{source}\t{len(times)}\t" + "\t".join(map(str, times)))
    fixed = frames[len(frames) // 2]
    both += [f"full\t{frames[0]}\t{lo}\t{frames[-1]}\t{hi}\t{fixed}", "yaml", "string"]
    pts = [rng.uniform(-5, 5) for _ in range(3 * len(times))]
    c_only = [
        f"points\t{frames[0]}\t{frames[-1]}\t{len(times)}\t"
        + "\t".join(map(str, times))
        + "\t"
        + "\t".join(v.hex() for v in pts),
        "frames",
        "status",
        f"time\t{hi}",
    ]
    return both + c_only, both


@needs_qemu
@pytest.mark.parametrize("case", ["empty", "tree", "same_stamp", "wrapped"])
def test_aarch64_probes_answer_the_golden_segments_as_x86_does(arm, native, case):
    spec = json.loads((GOLDEN / f"{case}.json").read_text("utf-8"))
    name = unique_name()
    Path("/dev/shm", name).write_bytes((GOLDEN / f"{case}.bin").read_bytes())
    try:
        frames = [f["name"] for f in spec["frames"]] or ["map", "base"]
        stamps = [int(s["stamp_ns"]) for f in spec["frames"] for s in f.get("samples", [])]
        stamps += [int(q["time_ns"]) for q in spec.get("lookups", [])]
        c_cmds, cpp_cmds = _questions(name, frames, [*stamps, S], random.Random(case))
        for q in spec.get("lookups", []):  # the spec's own questions too
            c_cmds.append(f"lookup\t{q['target']}\t{q['source']}\t{q['time_ns']}")
        if case == "empty":  # nothing to find: every lookup is an error, the same error
            for lang, cmds in (("c", c_cmds), ("cpp", cpp_cmds)):
                want = _answers([str(native[lang])], cmds)
                assert _answers(_qemu(arm / f"probe_{lang}"), cmds) == want
            return
        _compare(arm, native, c_cmds, cpp_cmds)
    finally:
        Path("/dev/shm", name).unlink()


def _random_quat(rng: random.Random) -> tuple[float, ...]:
    q = [rng.gauss(0, 1) for _ in range(4)]
    n = math.sqrt(sum(v * v for v in q))
    return tuple(v / n for v in q)


@needs_qemu
@pytest.mark.parametrize("seed", [1, 2, 3])
def test_aarch64_probes_answer_live_random_trees_as_x86_does(arm, native, seed):
    from shmtf.ingest.store import TransformStore

    rng = random.Random(seed)
    name = unique_name()
    store = TransformStore.create(name, max_frames=32, ring_capacity=16, name_capacity=16)
    try:
        base = 1_700_000_000 * S
        n = rng.randint(5, 9)
        frames = [f"f{i}" for i in range(n)]
        stamps = sorted({base + rng.randint(0, 3 * S) for _ in range(6)})
        for i in range(1, n):
            parent = frames[rng.randrange(i)]
            if rng.random() < 0.3:
                t = tuple(rng.uniform(-3, 3) for _ in range(3))
                store.set_transform(parent, frames[i], 0, t, _random_quat(rng), static=True)
                continue
            for st in rng.sample(stamps, rng.randint(1, len(stamps))):
                t = tuple(rng.uniform(-3, 3) for _ in range(3))
                store.set_transform(parent, frames[i], st, t, _random_quat(rng))
        c_cmds, cpp_cmds = _questions(name, frames, stamps, rng)
        _compare(arm, native, c_cmds, cpp_cmds)
    finally:
        store.close()
        store.unlink()


@needs_qemu
@pytest.mark.parametrize("deskew", [False, True])
def test_aarch64_cpp_transforms_a_pointcloud_as_x86_does(arm, native, deskew):
    """shmtf::Buffer::transformPointcloud (float32 xyz, other fields copied), one stamp or one per
    point: the aarch64 build's points are the x86 build's, bit for bit."""
    from shmtf.ingest.store import TransformStore

    name = unique_name()
    store = TransformStore.create(name, max_frames=8, ring_capacity=16, name_capacity=16)
    try:
        base = 1_700_000_000 * S
        for i in range(12):
            yaw = 0.05 * i
            q = (0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2))
            store.set_transform("map", "lidar", base + i * 10_000_000, (0.1 * i, 2.0, 0.5), q)
        args = [name, "map", "lidar", str(base + 5_000_000), "40"] + (["1"] if deskew else [])
        want = _answers([str(native["cloud"]), *args], [])
        assert want.startswith("ok\tmap") and len(want.splitlines()) == 41, want[:200]
        assert _answers([*_qemu(arm / "cloud"), *args], []) == want
    finally:
        store.close()
        store.unlink()


def _stress(arm: Path, seconds: float, readers: int, skew: str = "1") -> dict:
    cmd = [*_qemu(arm / "seqlock_threads"), unique_name(), str(seconds), str(readers), skew]
    res = subprocess.run(
        cmd, capture_output=True, text=True, timeout=seconds * 10 + 60, check=False
    )
    assert res.returncode == 0, res.stderr
    return json.loads(res.stdout.strip().splitlines()[-1])


@needs_qemu
def test_aarch64_readers_never_see_a_torn_transform_while_a_writer_thread_rewrites(arm):
    report = _stress(arm, STRESS_SECONDS, readers=2)
    print(report)
    assert report["bad"] == 0, report["example"]
    assert report["checked"] >= 10_000 and report["writes"] >= 10_000, report


@needs_qemu
def test_aarch64_torn_read_checks_fail_on_wrong_expectations(arm):
    """The same run with every expected translation scaled by 1.001: the checks must all fail."""
    report = _stress(arm, 1.0, readers=1, skew="1.001")
    assert report["checked"] == 0 and report["bad"] >= 100, report
