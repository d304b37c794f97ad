"""Instructions per lookup, counted by valgrind's callgrind: a figure that load cannot move.

The machine this project runs on is shared and often busy, and wall-clock medians then
swing by 2-5x from one run to the next. Instruction counts do not: this script runs the
same variants as ``run.py`` (same chain, same writers in their own processes), each in a
reader process under ``valgrind --tool=callgrind``, and counts the instructions executed
between two markers around the timed loop (``--dump-before=getpgrp``; the reader calls
``os.getpgrp()`` just before and just after the loop). Counts include the Python loop and
call overhead (about the same for every variant), not cache misses or memory stalls.

    .venv/bin/python bench/instructions.py              # depth 3; about 10 minutes
    .venv/bin/python bench/instructions.py --depths 1,3,6

Writes ``bench/results/instructions.json`` and ``.md`` and prints the table.
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
if str(HERE) not in sys.path:
    sys.path.insert(0, str(HERE))

import _writers  # noqa: E402
import run  # noqa: E402

# (scenario kind/when, api) pairs measured at each depth; others are in run.py only.
CASES: tuple[tuple[str, str, str], ...] = (
    ("scalar", "latest", "Buffer.lookup(t, s, 0)"),
    ("scalar", "latest", "Tree.lookup"),
    ("scalar", "latest", "Plan.at"),
    ("scalar", "latest", "Plan.at_into"),
    ("scalar", "mid", "Buffer.lookup"),
    ("scalar", "mid", "_core.Reader.lookup"),
    ("scalar", "mid", "Tree.lookup"),
    ("scalar", "mid", "Plan.at"),
    ("scalar", "mid", "Plan.at_into"),
    ("batch", "sweep", "Buffer.lookup_many"),
    ("batch", "sweep", "Tree.plan(t, s).at(stamps, layout='quat')"),
    ("batch", "sweep", "Plan.at_into(stamps, out, layout='quat')"),
    ("batch", "random", "Buffer.lookup_many"),
    ("batch", "random", "Tree.plan(t, s).at(stamps, layout='quat')"),
    ("batch", "random", "Plan.at_into(stamps, out, layout='quat')"),
    ("message", "mid", "Buffer.lookup_transform"),
)
N_SCALAR = 5000
N_BATCH = 3


def child(a: argparse.Namespace) -> int:
    """Reader process (under valgrind): attach, check, warm up, mark, loop, mark."""
    shmtf_mod, _ = run._import_shmtf()
    ros, _ = run._import_ros()
    buf = shmtf_mod.Buffer(name=a.shmtf_name, timeout=5.0) if shmtf_mod and a.shmtf_name else None
    tree = None
    if a.tt_name:
        import tf_tree

        tree = tf_tree.open(name=a.tt_name)
    scen = run.build_scenarios(buf, tree, ros if buf is not None else None)
    s = next(x for x in scen if x.key == a.case)
    v = next(x for x in s.variants if x.api == a.api)
    run.check(s)
    if v.error:
        print(json.dumps({"error": v.error}))
        return 1
    loop = run._loop(len(v.args))
    loop(50 if v.per_call == 1 else 1, v.fn, *v.args)  # warm-up
    gc.collect()
    gc.disable()
    os.getpgrp()  # marker: callgrind dumps the counts so far
    loop(a.n, v.fn, *v.args)
    os.getpgrp()  # marker: the dump between the two is the loop
    gc.enable()
    print(
        json.dumps(
            {"per_call": v.per_call, "impl": v.impl, "role": v.role, "check_diff": v.check_diff}
        )
    )
    return 0


def _count(out_dir: Path) -> int:
    """Instructions in the dump taken between the two markers (the ``.2`` part file)."""
    parts = sorted(out_dir.glob("cg.*.2"))
    if len(parts) != 1:
        raise RuntimeError(f"expected one marker dump, found {[p.name for p in parts]}")
    for line in parts[0].read_text().splitlines():
        if line.startswith("summary:"):
            return int(line.split()[1])
    raise RuntimeError(f"no summary line in {parts[0]}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--depths", default="3", help="comma-separated, from 1,3,6")
    ap.add_argument("--only", help="run only the cases whose api contains this text")
    ap.add_argument("--out-dir", type=Path, default=HERE / "results")
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--shmtf-name", help=argparse.SUPPRESS)
    ap.add_argument("--tt-name", help=argparse.SUPPRESS)
    ap.add_argument("--case", help=argparse.SUPPRESS)
    ap.add_argument("--api", help=argparse.SUPPRESS)
    ap.add_argument("--n", type=int, help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.child:
        return child(a)
    if shutil.which("valgrind") is None:
        print("valgrind not found (Debian package valgrind)", file=sys.stderr)
        return 2
    depths = [int(x) for x in a.depths.split(",")]
    shmtf_mod, why_shmtf = run._import_shmtf()
    ros, why_ros = run._import_ros()
    writers: dict[str, run.Writer] = {}
    rows: list[dict[str, Any]] = []
    tag = str(os.getpid())
    try:
        if shmtf_mod is not None:
            writers["shmtf"] = run.Writer(_writers.shmtf_writer, f"shmtf_bench_i{tag}")
        writers["transform-tree"] = run.Writer(_writers.tt_writer, f"shmtf_bench_tti{tag}")
        for w in writers.values():
            w.wait_ready()
        for depth in depths:
            for kind, when, api in CASES:
                impl = "transform-tree" if api.startswith(("Tree.", "Plan.")) else "shmtf"
                if impl not in writers or (kind == "message" and ros is None):
                    continue
                if a.only and a.only not in api:
                    continue
                n = N_SCALAR if kind != "batch" else N_BATCH
                key = f"{kind}/depth{depth}/{when}"
                with tempfile.TemporaryDirectory(prefix="shmtf_bench_cg.") as td:
                    cmd = [
                        "valgrind",
                        "--tool=callgrind",
                        "--trace-children=yes",
                        "--dump-before=getpgrp",
                        f"--callgrind-out-file={td}/cg.%p",
                        sys.executable,
                        str(Path(__file__).resolve()),
                        "--child",
                        "--case",
                        key,
                        "--api",
                        api,
                        "--n",
                        str(n),
                    ]
                    if "shmtf" in writers:
                        cmd += ["--shmtf-name", writers["shmtf"].name]
                    cmd += ["--tt-name", writers["transform-tree"].name]
                    env = dict(os.environ, PYTHONHASHSEED="0")
                    p = subprocess.run(
                        cmd, capture_output=True, text=True, env=env, cwd=td, check=False
                    )
                    info: dict[str, Any] = {}
                    for line in p.stdout.splitlines():
                        if line.startswith("{"):
                            info = json.loads(line)
                    row: dict[str, Any] = {"scenario": key, "impl": impl, "api": api, "n": n}
                    if p.returncode != 0 or "error" in info:
                        row["error"] = info.get("error") or p.stderr[-2000:]
                    else:
                        total = _count(Path(td))
                        row.update(info)
                        row["instructions"] = total
                        row["per_unit"] = total / (n * info["per_call"])
                    rows.append(row)
                    print(
                        f"  {key} {impl} {api}: {row.get('per_unit', row.get('error', '?'))}",
                        file=sys.stderr,
                    )
    finally:
        for w in writers.values():
            w.stop()
    repo = run.repo_state()
    result = {
        "what": "instructions per call (scalar, message) or per stamp (batch), callgrind",
        "python": sys.version.split()[0],
        "repo": repo,
        "skipped": {k: v for k, v in (("shmtf", why_shmtf), ("message", why_ros)) if v},
        "rows": rows,
    }
    md = render(rows, repo)
    a.out_dir.mkdir(parents=True, exist_ok=True)
    (a.out_dir / "instructions.json").write_text(json.dumps(result, indent=1) + "\n")
    (a.out_dir / "instructions.md").write_text(md)
    print(md)
    return 0


def render(rows: list[dict[str, Any]], repo: str) -> str:
    """One table: instructions per call or per stamp, and shmtf's ratio to each tt call."""
    lines = [
        "# Instructions per lookup (callgrind)",
        "",
        "Counted between two markers around the timed loop, so Python start-up and set-up are "
        "out; the loop's own overhead is in. Writers in their own processes, as in run.py. "
        f"Repository at {repo}.",
        "",
        "| scenario | impl | call | instructions | shmtf / this |",
        "|---|---|---|---|---|",
    ]
    by_scen: dict[str, float] = {}
    for r in rows:
        if r["impl"] == "shmtf" and r["role"] == "shmtf" and "per_unit" in r:
            by_scen[r["scenario"]] = r["per_unit"]
    for r in rows:
        if "per_unit" not in r:
            lines.append(f"| {r['scenario']} | {r['impl']} | `{r['api']}` | error | |")
            continue
        ratio = ""
        if r["impl"] == "transform-tree" and r["scenario"] in by_scen:
            ratio = f"{by_scen[r['scenario']] / r['per_unit']:.2f}x"
        unit = "/stamp" if r["scenario"].startswith("batch") else "/call"
        lines.append(
            f"| {r['scenario']} | {r['impl']} | `{r['api']}` | "
            f"{r['per_unit']:,.0f} {unit} | {ratio} |"
        )
    lines.append("")
    return "\n".join(lines)


if __name__ == "__main__":
    sys.exit(main())
