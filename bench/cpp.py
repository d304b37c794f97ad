"""C++ lookups: shmtf::Buffer (shmtf/buffer.hpp) against tf2's C++ BufferCore, in one run.

Run from the repository root::

    .venv/bin/python bench/cpp.py             # 5 repeats x 200k calls; about a minute
    .venv/bin/python bench/cpp.py --quick     # 3 x 20k
    .venv/bin/python bench/cpp.py --callgrind # also instructions per call (valgrind), load-free

tf2 is the real one, built from ros2/geometry2 ``jazzy`` outside this repository: its install
prefix comes from ``SHMTF_TF2_PREFIX`` (default ``/work/oracle``, ``install/`` under it, with the
venv whose libraries it was linked against in ``venv/``). This script builds libshmtf with the
project's CMakeLists.txt and compiles ``bench/cpp_bench.cpp`` twice, once per side, both with
``-O2`` and returning ``geometry_msgs::msg::TransformStamped``. The chain is :mod:`_chain`'s
(12 s at 100 Hz into a 10 s cache): this process writes it into an shmtf segment with the Python
store, and into a file that the tf2 side loads into its BufferCore. Depth 3 (``map`` <- ``torso``);
the latest common time, an interpolated stamp mid-window, and ``lookupMany`` of 10,000 stamps
over a 100 ms sweep (tf2, having no batch, does one lookupTransform per stamp). The two programs
run in turns, the order alternating each repeat; ratios are per repeat, then median [min-max].
Both sides' answers are compared before the figures are kept.

Writes ``bench/results/cpp.json`` and ``cpp.md`` (``--quick``: ``cpp-quick.*``).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import struct
import subprocess
import sys
import tempfile
import uuid
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
import _chain  # noqa: E402
import _harness  # noqa: E402

REPO = HERE.parent
DEPTH = 3
N_STAMPS = 10_000
SWEEP_NS = 100_000_000
TARGETS = {"latest": 100.0, "interpolated": 150.0, "many": 30.0}  # ns: issue #10's targets


def _run(cmd: list[str]) -> str:
    res = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if res.returncode:
        raise SystemExit(f"{' '.join(cmd)}:\n{res.stdout[-3000:]}\n{res.stderr[-3000:]}")
    return res.stdout


def ros_includes(venv: Path) -> list[str]:
    inc = venv / "include"
    return [f"-I{d}" for d in sorted(inc.iterdir()) if d.is_dir()]


def build(work: Path, tf2_prefix: Path) -> tuple[Path, Path | None]:
    prefix = work / "install"
    _run(
        [
            "cmake",
            "-S",
            str(REPO),
            "-B",
            str(work / "build"),
            f"-DCMAKE_INSTALL_PREFIX={prefix}",
            "-DSHMTF_BUILD_PYTHON=OFF",
        ]
    )
    _run(["cmake", "--build", str(work / "build"), "-j2"])
    _run(["cmake", "--install", str(work / "build")])
    src = str(HERE / "cpp_bench.cpp")
    shmtf_exe = work / "bench_shmtf"
    _run(
        [
            "g++",
            "-std=c++17",
            "-O2",
            "-DBENCH_SHMTF",
            src,
            f"-I{prefix}/include/shmtf",
            *ros_includes(Path(sys.prefix)),
            f"-L{prefix}/lib",
            "-lshmtf",
            f"-Wl,-rpath,{prefix}/lib",
            "-o",
            str(shmtf_exe),
        ]
    )
    tf2_exe = None
    install, venv = tf2_prefix / "install", tf2_prefix / "venv"
    if (install / "lib" / "libtf2.so").exists():
        tf2_exe = work / "bench_tf2"
        _run(
            [
                "g++",
                "-std=c++17",
                "-O2",
                "-DBENCH_TF2",
                src,
                f"-I{install}/include/tf2",
                *ros_includes(venv),
                f"-L{install}/lib",
                f"-L{venv}/lib",
                "-ltf2",
                "-lrcutils",
                f"-Wl,-rpath,{install}/lib:{venv}/lib",
                "-o",
                str(tf2_exe),
            ]
        )
    return shmtf_exe, tf2_exe


def write_chain(store, path: Path) -> None:
    """The chain into the shmtf store (in stamp order, as a writer gets it) and into a file."""
    rows = []
    for k in range(1, len(_chain.FRAMES)):
        stamps = _chain.edge_stamps(k)
        tr, rot = _chain.edge_poses(k, stamps)
        rows += [(int(s), k, tr[i], rot[i]) for i, s in enumerate(stamps)]
    rows.sort(key=lambda r: r[0])
    with path.open("wb") as f:
        for stamp, k, t, q in rows:
            parent, child = _chain.EDGES[k - 1]
            store.set_transform(parent, child, stamp, tuple(t), tuple(q), authority="bench")
            f.write(struct.pack("<iq7d", k, stamp, *t, *q))


def count_instructions(exe: Path, cmd: list[str], work: Path) -> dict[str, float]:
    """Instructions per call (per stamp for many) of each loop: callgrind, minus a 0-call run."""

    def total(scenario: str, calls: int) -> int:
        out = work / f"cg.{exe.name}.{scenario}.{calls}"
        _run(
            [
                "valgrind",
                "--tool=callgrind",
                f"--callgrind-out-file={out}",
                str(exe),
                *cmd,
                str(calls),
                scenario,
            ]
        )
        for line in out.read_text().splitlines():
            if line.startswith("summary:") or line.startswith("totals:"):
                return int(line.split()[1])
        raise SystemExit(f"no totals in {out}")

    calls = {"latest": 2000, "interpolated": 2000, "many": 3}
    per = {s: (total(s, c) - total(s, 0)) / c for s, c in calls.items()}
    per["many"] /= N_STAMPS
    return per


def stat(values: list[float]) -> str:
    return f"{statistics.median(values):.3g} [{min(values):.3g}-{max(values):.3g}]"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument(
        "--callgrind",
        action="store_true",
        help="also count instructions per call under valgrind's callgrind",
    )
    args = ap.parse_args(argv)
    repeats, calls = (3, 20_000) if args.quick else (5, 200_000)
    meta = _harness.metadata(sys.argv)
    tf2_prefix = Path(os.environ.get("SHMTF_TF2_PREFIX", "/work/oracle"))
    from shmtf.writer import TransformStore

    instr: dict[str, dict[str, float]] = {}
    name = f"shmtf_bench_cpp_{uuid.uuid4().hex[:10]}"
    store = TransformStore.create(
        name=name,
        max_frames=16,
        ring_capacity=1024,
        name_capacity=32,
        cache_time_ns=_chain.CACHE_TIME_NS,
    )
    try:
        with tempfile.TemporaryDirectory(prefix="shmtf-bench-cpp-") as tmp:
            work = Path(tmp)
            shmtf_exe, tf2_exe = build(work, tf2_prefix)
            samples = work / "samples.bin"
            write_chain(store, samples)
            latest = _chain.newest_common_stamp(DEPTH)
            mid = latest - 5 * 10**9 + 3_333_333  # mid-window, between samples on every edge
            first = latest - SWEEP_NS - 7_000_000
            cmd = [
                str(samples),
                name,
                str(DEPTH),
                str(latest),
                str(mid),
                str(first),
                str(SWEEP_NS // N_STAMPS),
                str(N_STAMPS),
                str(calls),
            ]
            sides = {"shmtf": shmtf_exe, **({"tf2": tf2_exe} if tf2_exe else {})}
            runs: dict[str, list[dict]] = {s: [] for s in sides}
            for r in range(repeats):
                order = list(sides) if r % 2 == 0 else list(reversed(sides))
                for side in order:
                    runs[side].append(json.loads(_run([str(sides[side]), *cmd]).splitlines()[-1]))
            if args.callgrind:
                instr = {s: count_instructions(exe, cmd[:-1], work) for s, exe in sides.items()}
    finally:
        store.close()
        store.unlink()
    _harness.finish(meta)
    diffs = {}
    if "tf2" in runs:
        a, b = runs["shmtf"][0], runs["tf2"][0]
        assert a["stamp_latest"] == b["stamp_latest"], (a, b)
        for key in ("answer_latest", "answer_mid", "answer_many_last"):
            diffs[key] = float(np.max(np.abs(np.array(a[key]) - np.array(b[key]))))
        assert max(diffs.values()) <= 1e-9, diffs
    rows, figures = [], {}
    for scen, label in (
        ("latest", "lookupTransform, latest"),
        ("interpolated", "lookupTransform, interpolated"),
        ("many", "lookupMany, 10,000-stamp sweep (per stamp)"),
    ):
        ours = [run[scen] for run in runs["shmtf"]]
        fig = {"shmtf_ns": ours, "target_ns": TARGETS[scen]}
        theirs = "not built"
        ratio = ""
        if "tf2" in runs:
            tf2 = [run[scen] for run in runs["tf2"]]
            fig["tf2_ns"] = tf2
            fig["ratio"] = [o / t for o, t in zip(ours, tf2, strict=True)]
            theirs, ratio = f"{stat(tf2)} ns", f"{stat(fig['ratio'])}x"
        met = "met" if statistics.median(ours) <= TARGETS[scen] else "not met"
        if instr:
            fig["instructions"] = {s: v[scen] for s, v in instr.items()}
            ours_i = f"{instr['shmtf'][scen]:,.0f} instr"
            theirs_i = f"{instr['tf2'][scen]:,.0f} instr" if "tf2" in instr else ""
            rows.append(
                (
                    label,
                    f"{stat(ours)} ns; {ours_i}",
                    f"{theirs}; {theirs_i}" if theirs_i else theirs,
                    ratio,
                    f"<= {TARGETS[scen]:g} ns: {met}",
                )
            )
        else:
            rows.append(
                (label, f"{stat(ours)} ns", theirs, ratio, f"<= {TARGETS[scen]:g} ns: {met}")
            )
        figures[scen] = fig
    md = "\n".join(
        [
            "# C++ lookups: shmtf::Buffer vs tf2::BufferCore (depth 3)",
            "",
            f"{meta['date']}, {meta['machine']}, commit {meta['commit']}; {repeats} repeats x "
            f"{calls} calls, the two programs in turns. {_harness.load_line(meta)}",
            "",
            _harness.md_table(["figure", "shmtf", "tf2 BufferCore", "shmtf / tf2", "target"], rows),
            "",
            "Both return geometry_msgs::msg::TransformStamped; median [min-max] over repeats"
            + (
                "; instructions per call (per stamp for lookupMany) counted by callgrind, which "
                "load does not move. "
                if instr
                else ". "
            )
            + "The two sides' answers differ by at most "
            f"{max(diffs.values()) if diffs else float('nan'):.3g} "
            "(translation and quaternion components).",
            "",
        ]
    )
    data = {"meta": meta, "figures": figures, "answer_max_diff": diffs, "runs": runs}
    _harness.publish("cpp-quick" if args.quick else "cpp", data, md)
    return 0


if __name__ == "__main__":
    sys.exit(main())
