"""Buffer.transform(): a PointStamped and a PointCloud2, shmtf against real tf2 in one run.

```sh
.venv/bin/python bench/transform.py                 # shmtf only, unless SHMTF_TF2_PREFIX is set
SHMTF_TF2_PREFIX=/path/to/tf2-build .venv/bin/python bench/transform.py   # both sides
.venv/bin/python bench/transform.py --quick         # fewer repeats
.venv/bin/python bench/transform.py --instructions  # also count instructions (callgrind), ~10 min
```

Scenarios (the chain of ``_chain.py``, 12 s at 100 Hz per edge into a 10 s cache):

* ``transform(PointStamped)`` from ``torso`` into ``map`` (depth 3), at a stamp in the middle
  of the window, so each edge is interpolated;
* ``transform(PointCloud2)`` of 100,000 points from ``torso`` into ``map`` at such a stamp:
  x, y, z float32 (12-byte points, as in tf2's figure), and x, y, z, intensity (16 bytes);
* for reference, shmtf's ``lookup_transform`` and tf2_ros's on the same query, and shmtf's
  de-skew of the cloud (one stamp per point over 100 ms), which tf2 has no call for.

shmtf's side is a ``shmtf.Buffer`` on a segment that a ``TransformStore`` in this process
wrote; tf2's side is a ``tf2_ros.Buffer`` given the same samples with ``set_transform``, its
conversions from the real tf2_geometry_msgs and tf2_sensor_msgs. Both conversion modules
register into tf2_ros's one registry, so before each side's turn its own function is
registered for the type (outside the timed loop). tf2 needs its build's libraries on
``LD_LIBRARY_PATH`` from process start: with ``SHMTF_TF2_PREFIX`` set this script re-executes
itself with the build's paths. Every answer is compared between the sides before timing.

How: ``time.perf_counter_ns`` around a loop of calls, garbage collector off, a warm-up; the
variants of a scenario are timed in turns, their order rotating each repeat; a ratio is taken
per repeat, summarised as median [min-max]. Results: ``results/transform.{json,md}``.

With ``--instructions``, each side of the point and cloud scenarios also runs in a process of
its own under ``valgrind --tool=callgrind``, and the instructions executed between two
markers around a loop of calls (``os.getpgrp()``, as in ``instructions.py``) are counted:
a figure the machine's load cannot move.
"""

from __future__ import annotations

import argparse
import gc
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
import uuid
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import _chain  # noqa: E402
import _harness  # noqa: E402
from shmtf.tools.tf2check.locate import PREFIX_ENV  # noqa: E402

_REEXEC = "_SHMTF_BENCH_TF2_ENV"
PREFIX = os.environ.get(PREFIX_ENV, "")
POINTS = 100_000
TARGET_POINT_US = 5.0
TARGET_CLOUD_MS = 1.0


def tf2_env(prefix: str) -> dict[str, str]:
    """This environment with the tf2 build's Python packages and libraries first.

    Where the build's pieces are is ``shmtf.tools.tf2check.locate``'s to say.
    """
    from shmtf.tools.tf2check.locate import Tf2Build

    env = Tf2Build(Path(prefix).resolve()).child_env()
    env[_REEXEC] = "1"
    return env


def timed(fn: Callable[[], Any], calls: int) -> float:
    """Seconds per call of ``fn`` over ``calls`` calls (gc off)."""
    gc.disable()
    try:
        t0 = time.perf_counter_ns()
        for _ in range(calls):
            fn()
        return (time.perf_counter_ns() - t0) / calls / 1e9
    finally:
        gc.enable()


def run_turns(
    variants: dict[str, tuple[Callable[[], None], Callable[[], Any]]], calls: int, repeats: int
) -> dict[str, list[float]]:
    """Time each variant ``repeats`` times in rotating order; seconds per call per repeat.

    A variant is ``(prepare, call)``: ``prepare`` runs (untimed) before each of its turns.
    """
    names = list(variants)
    out: dict[str, list[float]] = {n: [] for n in names}
    for prepare, fn in variants.values():  # warm-up
        prepare()
        timed(fn, max(1, calls // 10))
    for r in range(repeats):
        order = names[r % len(names) :] + names[: r % len(names)]
        for n in order:
            prepare, fn = variants[n]
            prepare()
            out[n].append(timed(fn, calls))
    return out


def summary(values: list[float]) -> dict[str, float]:
    return {"median": statistics.median(values), "min": min(values), "max": max(values)}


def ratio_summary(ours: list[float], theirs: list[float]) -> dict[str, float]:
    return summary([a / b for a, b in zip(ours, theirs, strict=True)])


def build_store(name: str) -> Any:
    from shmtf.ingest import TransformStore

    store = TransformStore.create(
        name=name, max_frames=16, ring_capacity=1024, cache_time_ns=_chain.CACHE_TIME_NS
    )
    for k, (parent, child) in enumerate(_chain.EDGES, start=1):
        stamps = _chain.edge_stamps(k)
        trans, rot = _chain.edge_poses(k, stamps)
        for s, t, q in zip(stamps.tolist(), trans.tolist(), rot.tolist(), strict=True):
            store.set_transform(parent, child, s, t, q, authority="bench")
    return store


def feed_tf2(tf2_buf: Any) -> None:
    from builtin_interfaces.msg import Time
    from geometry_msgs.msg import TransformStamped

    for k, (parent, child) in enumerate(_chain.EDGES, start=1):
        stamps = _chain.edge_stamps(k)
        trans, rot = _chain.edge_poses(k, stamps)
        for s, t, q in zip(stamps.tolist(), trans.tolist(), rot.tolist(), strict=True):
            ts = TransformStamped()
            ts.header.frame_id, ts.child_frame_id = parent, child
            ts.header.stamp = Time(sec=s // 10**9, nanosec=s % 10**9)
            tr, r = ts.transform.translation, ts.transform.rotation
            tr.x, tr.y, tr.z = t
            r.x, r.y, r.z, r.w = q
            tf2_buf.set_transform(ts, "bench")


def make_cloud(stamp_ns: int, with_intensity: bool) -> Any:
    from builtin_interfaces.msg import Time
    from sensor_msgs.msg import PointCloud2, PointField
    from std_msgs.msg import Header

    names = ["x", "y", "z", "intensity"] if with_intensity else ["x", "y", "z"]
    dt = np.dtype(
        {"names": names, "formats": ["<f4"] * len(names), "offsets": [0, 4, 8, 12][: len(names)]}
    )
    arr = np.zeros(POINTS, dt)
    rng = np.random.default_rng(5)
    for n in names:
        arr[n] = (rng.standard_normal(POINTS) * 20).astype(np.float32)
    fields = [
        PointField(name=n, offset=4 * i, datatype=PointField.FLOAT32, count=1)
        for i, n in enumerate(names)
    ]
    return PointCloud2(
        header=Header(
            frame_id="torso", stamp=Time(sec=stamp_ns // 10**9, nanosec=stamp_ns % 10**9)
        ),
        height=1,
        width=POINTS,
        fields=fields,
        is_bigendian=False,
        point_step=dt.itemsize,
        row_step=dt.itemsize * POINTS,
        data=arr.tobytes(),
        is_dense=True,
    )


def cloud_xyz(cloud: Any) -> np.ndarray:
    raw = np.frombuffer(bytes(cloud.data), np.uint8).reshape(-1, cloud.point_step)
    return np.stack(
        [raw[:, 4 * i : 4 * i + 4].copy().view("<f4").ravel() for i in range(3)], axis=1
    )


CG_VARIANTS = {
    "shmtf transform(PointStamped)": 2000,
    "tf2_ros transform(PointStamped)": 300,
    "shmtf lookup_transform": 2000,
    "tf2_ros lookup_transform": 300,
    "shmtf transform(PointCloud2)": 3,
    "tf2 do_transform_cloud": 3,
}


def cg_child(variant: str, n: int) -> int:
    """Under callgrind: set one side up, warm up, then ``n`` calls between two markers."""
    from builtin_interfaces.msg import Time
    from geometry_msgs.msg import PointStamped
    from sensor_msgs.msg import PointCloud2

    from shmtf.registration import TransformRegistration

    mid = int(_chain.T0 + (_chain.WRITE_SECONDS - _chain.CACHE_TIME_NS / 1e9 / 2) * 1e9) + 3_456_789
    stamp = Time(sec=mid // 10**9, nanosec=mid % 10**9)
    p = PointStamped()
    p.header.frame_id, p.header.stamp = "torso", stamp
    p.point.x, p.point.y, p.point.z = 1.0, -2.0, 0.5
    cloud = make_cloud(mid, False)
    reg = TransformRegistration()
    store = None
    if variant.startswith("shmtf"):
        import shmtf
        import shmtf.tf2_geometry_msgs as our_g
        import shmtf.tf2_sensor_msgs as our_s

        name = f"/shmtf_bench_cg_{uuid.uuid4().hex[:8]}"
        store = build_store(name)
        target: Any = shmtf.Buffer(name=name, timeout=1.0)
        reg.add(PointStamped, our_g.do_transform_point)
        reg.add(PointCloud2, our_s.do_transform_cloud)
    else:
        import tf2_geometry_msgs as real_g
        import tf2_ros
        import tf2_sensor_msgs as real_s

        target = tf2_ros.Buffer()
        feed_tf2(target)
        reg.add(PointStamped, real_g.do_transform_point)
        reg.add(PointCloud2, real_s.do_transform_cloud)
    if "lookup_transform" in variant:
        fn: Callable[[], Any] = lambda: target.lookup_transform("map", "torso", stamp)  # noqa: E731
    elif "PointStamped" in variant:
        fn = lambda: target.transform(p, "map")  # noqa: E731
    else:
        fn = lambda: target.transform(cloud, "map")  # noqa: E731
    try:
        for _ in range(3):
            fn()
        gc.collect()
        gc.disable()
        os.getpgrp()  # marker: callgrind dumps the counts so far
        for _ in range(n):
            fn()
        os.getpgrp()  # marker: the dump between the two is the loop
        gc.enable()
    finally:
        if store is not None:
            target.close()
            store.close()
            store.unlink()
    return 0


def count_instructions(variant: str, n: int) -> float:
    """Instructions per call of ``variant``, in a child under callgrind."""
    with tempfile.TemporaryDirectory(prefix="shmtf_bench_cg.") as td:
        cmd = [
            "valgrind", "--tool=callgrind", "--trace-children=yes", "--dump-before=getpgrp",
            f"--callgrind-out-file={td}/cg.%p", sys.executable, str(Path(__file__).resolve()),
            "--cg-child", variant, "--cg-n", str(n),
        ]  # fmt: skip
        env = dict(os.environ, PYTHONHASHSEED="0")
        done = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=td, check=False)
        if done.returncode != 0:
            raise RuntimeError(f"{variant}: {done.stderr[-2000:]}")
        parts = sorted(Path(td).glob("cg.*.2"))
        if len(parts) != 1:
            raise RuntimeError(f"{variant}: expected one marker dump, found {parts}")
        for line in parts[0].read_text().splitlines():
            if line.startswith("summary:"):
                return int(line.split()[1]) / n
    raise RuntimeError(f"{variant}: no summary line")


def fmt(us: float) -> str:
    return f"{us:,.2f}" if us < 100 else f"{us:,.0f}"


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="fewer repeats")
    ap.add_argument("--instructions", action="store_true", help="also count instructions")
    ap.add_argument("--cg-child", help=argparse.SUPPRESS)
    ap.add_argument("--cg-n", type=int, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if PREFIX and not os.environ.get(_REEXEC):
        os.execve(sys.executable, [sys.executable, *sys.argv], tf2_env(PREFIX))
    if args.cg_child:
        return cg_child(args.cg_child, args.cg_n)

    meta = _harness.metadata(sys.argv)
    busy0, steal0 = _harness.machine_ticks()
    t_start = time.monotonic()
    from builtin_interfaces.msg import Time
    from geometry_msgs.msg import PointStamped
    from sensor_msgs.msg import PointCloud2

    import shmtf
    import shmtf.tf2_geometry_msgs as our_g
    import shmtf.tf2_sensor_msgs as our_s
    from shmtf.registration import TransformRegistration

    tf2 = None
    tf2_why = "SHMTF_TF2_PREFIX is not set: no real tf2 build to compare with"
    if PREFIX:
        try:
            import tf2_geometry_msgs as real_g
            import tf2_ros
            import tf2_sensor_msgs as real_s

            tf2 = tf2_ros.Buffer(cache_time=None)
            feed_tf2(tf2)
            tf2_why = ""
        except Exception as exc:  # the build is incomplete or not importable
            tf2, tf2_why = None, f"tf2 build at {PREFIX} not usable: {exc!r}"

    name = f"/shmtf_bench_transform_{uuid.uuid4().hex[:8]}"
    store = build_store(name)
    buf = shmtf.Buffer(name=name, timeout=1.0)
    reg = TransformRegistration()
    results: dict[str, Any] = {"meta": meta, "tf2": tf2_why or "real tf2 (tf2_ros.Buffer)"}
    rows: list[list[str]] = []
    try:
        mid = (
            int(_chain.T0 + (_chain.WRITE_SECONDS - _chain.CACHE_TIME_NS / 1e9 / 2) * 1e9)
            + 3_456_789
        )
        stamp = Time(sec=mid // 10**9, nanosec=mid % 10**9)
        p = PointStamped()
        p.header.frame_id, p.header.stamp = "torso", stamp
        p.point.x, p.point.y, p.point.z = 1.0, -2.0, 0.5

        def use_ours_point() -> None:
            reg.add(PointStamped, our_g.do_transform_point)

        def use_ours_cloud() -> None:
            reg.add(PointCloud2, our_s.do_transform_cloud)

        point_variants: dict[str, tuple[Callable[[], None], Callable[[], Any]]] = {
            "shmtf transform": (use_ours_point, lambda: buf.transform(p, "map")),
            "shmtf lookup_transform": (
                lambda: None,
                lambda: buf.lookup_transform("map", "torso", stamp),
            ),
        }
        use_ours_point()
        ours_p = buf.transform(p, "map")
        if tf2 is not None:

            def use_real_point() -> None:
                reg.add(PointStamped, real_g.do_transform_point)

            use_real_point()
            theirs_p = tf2.transform(p, "map")
            diff = max(
                abs(a - b)
                for a, b in zip(
                    (ours_p.point.x, ours_p.point.y, ours_p.point.z),
                    (theirs_p.point.x, theirs_p.point.y, theirs_p.point.z),
                    strict=True,
                )
            )
            assert diff < 1e-9 and ours_p.header == theirs_p.header, (ours_p, theirs_p)
            results["point_max_diff"] = diff
            point_variants["tf2_ros transform"] = (use_real_point, lambda: tf2.transform(p, "map"))
            point_variants["tf2_ros lookup_transform"] = (
                lambda: None,
                lambda: tf2.lookup_transform("map", "torso", stamp),
            )
        calls = 2_000 if args.quick else 20_000
        repeats = 5 if args.quick else 15
        pt = run_turns(point_variants, calls, repeats)
        results["point"] = {n: summary([v * 1e6 for v in vals]) for n, vals in pt.items()}
        if tf2 is not None:
            results["point_ratio"] = ratio_summary(pt["shmtf transform"], pt["tf2_ros transform"])
            results["lookup_transform_ratio"] = ratio_summary(
                pt["shmtf lookup_transform"], pt["tf2_ros lookup_transform"]
            )

        clouds = {
            "xyz float32, 12 B": make_cloud(mid, False),
            "xyz + intensity, 16 B": make_cloud(mid, True),
        }
        results["cloud"] = {}
        for label, cloud in clouds.items():
            use_ours_cloud()
            ours_c = buf.transform(cloud, "map")
            variants: dict[str, tuple[Callable[[], None], Callable[[], Any]]] = {
                "shmtf transform": (use_ours_cloud, lambda c=cloud: buf.transform(c, "map")),
            }
            if tf2 is not None:

                def use_real_cloud() -> None:
                    reg.add(PointCloud2, real_s.do_transform_cloud)

                use_real_cloud()
                theirs_c = tf2.transform(cloud, "map")
                assert bytes(theirs_c.data) == bytes(ours_c.data), "cloud bytes differ"
                variants["tf2 do_transform_cloud"] = (
                    use_real_cloud,
                    lambda c=cloud: tf2.transform(c, "map"),
                )
            ccalls = 3 if args.quick else 10
            crep = 5 if args.quick else 11
            ct = run_turns(variants, ccalls, crep)
            entry = {n: summary([v * 1e3 for v in vals]) for n, vals in ct.items()}
            if tf2 is not None:
                entry["ratio"] = ratio_summary(ct["shmtf transform"], ct["tf2 do_transform_cloud"])
            results["cloud"][label] = entry

        # de-skew, shmtf only: one stamp per point over a 100 ms sweep
        sweep = make_cloud(mid, False)
        stamps = np.linspace(mid - 50_000_000, mid + 50_000_000, POINTS).astype(np.int64)
        dk = run_turns(
            {"deskew": (lambda: None, lambda: our_s.deskew_cloud(buf, sweep, "map", stamps))},
            3 if args.quick else 10,
            5 if args.quick else 11,
        )
        results["deskew_ms"] = summary([v * 1e3 for v in dk["deskew"]])
        check = our_s.deskew_cloud(buf, sweep, "map", stamps)
        one = buf.lookup("map", "torso", int(stamps[777]))
        p777 = cloud_xyz(sweep)[777].astype(np.float64)
        want = (one.as_matrix()[:3, :3] @ p777 + one.translation).astype(np.float32)
        assert np.array_equal(cloud_xyz(check)[777], want)
    finally:
        buf.close()
        store.close()
        store.unlink()
    if args.instructions:
        if shutil.which("valgrind") is None:
            results["instructions"] = "valgrind not found"
        else:
            counts: dict[str, float] = {}
            for variant, n in CG_VARIANTS.items():
                if variant.startswith("shmtf") or tf2 is not None:
                    counts[variant] = count_instructions(variant, n)
                    print(
                        f"  callgrind: {variant}: {counts[variant]:,.0f} instructions a call",
                        flush=True,
                    )
            results["instructions"] = counts
    _harness.finish(meta)
    busy1, steal1 = _harness.machine_ticks()
    wall = time.monotonic() - t_start
    from shmtf.tools import procs

    results["machine_busy_pct"] = 100.0 * (busy1 - busy0) / procs.CLK_TCK / wall
    results["steal_pct"] = 100.0 * (steal1 - steal0) / procs.CLK_TCK / wall

    def cell(s: dict[str, float], unit: str) -> str:
        return f"{fmt(s['median'])} {unit} ({fmt(s['min'])}–{fmt(s['max'])})"  # noqa: RUF001

    def rcell(s: dict[str, float]) -> str:
        return f"{s['median']:.3f}x ({s['min']:.3f}–{s['max']:.3f})"  # noqa: RUF001

    pr = results["point"]
    rows.append(
        [
            "`transform(PointStamped)`, depth 3, interpolated",
            cell(pr["shmtf transform"], "µs"),
            cell(pr["tf2_ros transform"], "µs") if tf2 is not None else "not measured",
            rcell(results["point_ratio"]) if tf2 is not None else "",
            f"≤ {TARGET_POINT_US:g} µs: "
            + ("met" if pr["shmtf transform"]["median"] <= TARGET_POINT_US else "NOT met"),
        ]
    )
    rows.append(
        [
            "`lookup_transform()` (same query, for reference)",
            cell(pr["shmtf lookup_transform"], "µs"),
            cell(pr["tf2_ros lookup_transform"], "µs") if tf2 is not None else "not measured",
            rcell(results["lookup_transform_ratio"]) if tf2 is not None else "",
            "",
        ]
    )
    for label, entry in results["cloud"].items():
        rows.append(
            [
                f"`transform(PointCloud2)`, 100,000 points, {label}",
                cell(entry["shmtf transform"], "ms"),
                cell(entry["tf2 do_transform_cloud"], "ms") if tf2 is not None else "not measured",
                rcell(entry["ratio"]) if tf2 is not None else "",
                f"≤ {TARGET_CLOUD_MS:g} ms: "
                f"{'met' if entry['shmtf transform']['median'] <= TARGET_CLOUD_MS else 'NOT met'}",
            ]
        )
    rows.append(
        [
            "de-skew of that cloud (one stamp per point, 100 ms sweep)",
            cell(results["deskew_ms"], "ms"),
            "no tf2 call",
            "",
            "",
        ]
    )
    md_cg: list[str] = []
    counts_any = results.get("instructions")
    if isinstance(counts_any, dict):
        cg_rows = []
        for ours_v, theirs_v in (
            ("shmtf transform(PointStamped)", "tf2_ros transform(PointStamped)"),
            ("shmtf lookup_transform", "tf2_ros lookup_transform"),
            ("shmtf transform(PointCloud2)", "tf2 do_transform_cloud"),
        ):
            a, b = counts_any.get(ours_v), counts_any.get(theirs_v)
            cg_rows.append(
                [
                    ours_v.removeprefix("shmtf "),
                    f"{a:,.0f}" if a else "",
                    f"{b:,.0f}" if b else "",
                    f"{a / b:.3f}x" if a and b else "",
                ]
            )
        md_cg = [
            "",
            "Instructions per call (callgrind; load cannot move these):",
            "",
            _harness.md_table(["what", "shmtf", "tf2", "shmtf / tf2"], cg_rows),
        ]
    elif counts_any:
        md_cg = ["", f"Instructions: {counts_any}."]
    md = "\n".join(
        [
            "# Buffer.transform(): shmtf against real tf2",
            "",
            f"{meta['date']}, {meta['machine']}, Python {meta['python']}, commit {meta['commit']}.",
            f"tf2 side: {results['tf2']}.",
            "",
            _harness.md_table(["what", "shmtf", "tf2", "shmtf / tf2", "target"], rows),
            *md_cg,
            "",
            "Median (min–max) over the repeats; ratios per repeat, in the same run, sides "  # noqa: RUF001
            "timed in turns. Every answer was compared between the sides first (cloud bytes "
            "identical; point within "
            f"{results.get('point_max_diff', float('nan')):.1e}).",
            "",
            _harness.load_line(meta),
            f"Machine CPU busy over the run: {results['machine_busy_pct']:.0f} % of one core "
            f"(the benchmark included); hypervisor steal: {results['steal_pct']:.0f} %.",
        ]
    )
    _harness.publish("transform-quick" if args.quick else "transform", results, md)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
