"""Lookup benchmarks: shmtf against transform-tree, on the same chain, in one run.

Run from the repository root::

    .venv/bin/python bench/run.py            # full: 5 x 100k scalar calls, 5 x 20 batches
    .venv/bin/python bench/run.py --quick    # 3 x 20k scalar calls, 3 x 5 batches

Each library's writer runs in its own process (``multiprocessing``, ``spawn``), publishes
the chain of :mod:`_chain` (6 dynamic edges, 12 s at 100 Hz, so each 10 s cache is full and
has wrapped), then idles while this process reads. Every reader call is checked against a
NumPy reference before it is timed. Variants of one scenario are timed in turns (the order
rotating each repeat), so their ratios come from the same minutes of machine time.

Writes ``bench/results/lookup.json`` and ``bench/results/lookup.md`` (``--quick``:
``lookup-quick.*``) and prints the table. If shmtf does not import yet, its columns say why
and transform-tree is still measured.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import functools
import gc
import hashlib
import importlib
import importlib.metadata
import itertools
import json
import multiprocessing as mp
import os
import platform
import statistics
import subprocess
import sys
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
if str(HERE) not in sys.path:
    sys.path.insert(0, str(HERE))

import _chain as chain  # noqa: E402
import _writers  # noqa: E402
import numpy as np  # noqa: E402

DEPTHS = (1, 3, 6)
BATCH_N = 10_000
MID_STAMP = chain.T0 + chain.PHASE_NS + 7_004_567_000
"""Interpolated mid-window stamp: about 5 s old, between samples on every edge."""
TOL = 1e-9
"""Largest accepted difference from the NumPy reference, per matrix element."""

# ------------------------------------------------------------------------------------------
# timing


_LOOPS: dict[int, Callable[..., None]] = {}


def _loop(nargs: int) -> Callable[..., None]:
    """A loop that calls ``fn(a0, .., a{nargs-1})`` ``n`` times, with no lambda in between."""
    if nargs not in _LOOPS:
        names = ", ".join(f"a{i}" for i in range(nargs))
        src = (
            f"def loop(n, fn{', ' if nargs else ''}{names}):\n"
            f"    for _ in repeat(None, n):\n"
            f"        fn({names})\n"
        )
        ns: dict[str, Any] = {"repeat": itertools.repeat}
        exec(src, ns)
        _LOOPS[nargs] = ns["loop"]
    return _LOOPS[nargs]


def time_calls(fn: Callable[..., Any], args: tuple[Any, ...], n: int) -> int:
    """Nanoseconds for ``n`` calls of ``fn(*args)``, garbage collector off."""
    loop = _loop(len(args))
    gc.collect()
    gc.disable()
    try:
        t0 = time.perf_counter_ns()
        loop(n, fn, *args)
        return time.perf_counter_ns() - t0
    finally:
        gc.enable()


def _noop(*_a: object) -> None:
    return None


def calibrate() -> dict[str, float]:
    """Machine-speed yardsticks, so figures from another machine can be compared."""
    out = {}
    n = 200_000
    out["lambda_call_ns"] = time_calls(lambda: None, (), n) / n
    out["np_empty7_ns"] = time_calls(np.empty, (7,), n) / n
    out["py_call3_ns"] = time_calls(_noop, (1, 2, 3), n) / n
    t0 = time.perf_counter_ns()
    for _ in range(20_000):
        sum(range(100))
    out["sum_range100_ns"] = (time.perf_counter_ns() - t0) / 20_000
    return out


# ------------------------------------------------------------------------------------------
# scenarios


@dataclass
class Variant:
    """One way to answer a scenario: a callable, its arguments, and how to check it."""

    impl: str
    """``"shmtf"`` or ``"transform-tree"``."""
    api: str
    fn: Callable[..., Any]
    args: tuple[Any, ...]
    to_matrices: Callable[[Any], np.ndarray]
    role: str
    """``"shmtf"``; ``"tt-same"``: transform-tree's call of the same shape (frame names
    and stamps in, a fresh result out); ``"tt-plan"``: its precompiled fast paths; ``"info"``:
    timed but not compared (semantics differ)."""
    per_call: int = 1
    note: str = ""
    stamp_of: Callable[[Any], int] | None = None
    """Reads the stamp (ns) a scalar result reports; checked against the reference's."""
    check_diff: float | None = None
    stamp_error: str | None = None
    error: str | None = None
    samples: list[float] = field(default_factory=list)


@dataclass
class Scenario:
    """A depth and a time (or stamp distribution), and the variants that answer it."""

    kind: str  # "scalar" | "batch" | "message"
    depth: int
    when: str  # "latest" | "mid" | "sweep" | "random"
    stamps: np.ndarray  # what the reference is evaluated at
    variants: list[Variant]

    @property
    def key(self) -> str:
        return f"{self.kind}/depth{self.depth}/{self.when}"


def _m_out(conv: Callable[[Any], np.ndarray], out: Any, _result: object) -> np.ndarray:
    """For ``*_into`` calls: convert the caller's output buffer, not the return value."""
    return conv(out)


def _m_single(m: Any) -> np.ndarray:
    return np.asarray(m, dtype=np.float64).reshape(1, 4, 4)


def _m_quat7(r: Any) -> np.ndarray:
    """transform-tree's ``layout="quat"``: ``[qw qx qy qz tx ty tz]``."""
    r = np.atleast_2d(np.asarray(r))
    return chain.matrices(r[:, 4:7], r[:, [1, 2, 3, 0]])


def _m_shmtf_transform(t: Any) -> np.ndarray:
    return chain.matrices(
        np.asarray(t.translation).reshape(1, 3), np.asarray(t.rotation).reshape(1, 4)
    )


def _m_pair(res: Any) -> np.ndarray:
    tr, rot = res
    return chain.matrices(np.asarray(tr), np.asarray(rot))


def _m_msg(msg: Any) -> np.ndarray:
    tt = msg.transform.translation
    rr = msg.transform.rotation
    return chain.matrices(np.array([[tt.x, tt.y, tt.z]]), np.array([[rr.x, rr.y, rr.z, rr.w]]))


def batch_stamps() -> dict[str, np.ndarray]:
    """The two stamp distributions of a ``lookup_many`` call, 10,000 stamps each.

    ``sweep``: a lidar sweep, sorted, evenly spread over 100 ms, ending 50 ms before the
    newest common stamp. ``random``: uniform over the whole answerable window, unsorted.
    """
    newest = chain.newest_common_stamp(len(chain.EDGES))
    end = newest - 50_000_000
    sweep = np.linspace(end - 100_000_000, end, BATCH_N, endpoint=False).astype(np.int64)
    lo, hi = chain.query_window()
    rnd = np.random.default_rng(20240613).integers(lo, hi, BATCH_N, dtype=np.int64)
    return {"sweep": sweep, "random": rnd}


def _shmtf_core_reader(buf: Any) -> Any | None:
    """The C reader a Buffer wraps (private attribute; None if the layout changed)."""
    try:
        return buf._att.reader
    except AttributeError:
        return None


def tt_plan_at_quat(tree: Any, target: str, source: str, stamps: np.ndarray) -> np.ndarray:
    """transform-tree's name-based batch: compile the plan, evaluate all stamps."""
    out: np.ndarray = tree.plan(target, source).at(stamps, layout="quat")
    return out


def build_scenarios(
    buf: Any | None, tree: Any | None, ros: dict[str, Any] | None
) -> list[Scenario]:
    """All scenarios, with the variants of whichever libraries are present."""
    scen: list[Scenario] = []
    target = chain.FRAMES[0]
    for depth in DEPTHS:
        source = chain.FRAMES[depth]
        latest = chain.newest_common_stamp(depth)
        plan = tree.plan(target, source) if tree is not None else None
        for when in ("latest", "mid"):
            stamp = latest if when == "latest" else MID_STAMP
            vs: list[Variant] = []
            if buf is not None:
                vs.append(
                    Variant(
                        "shmtf",
                        "Buffer.lookup(t, s, 0)" if when == "latest" else "Buffer.lookup",
                        buf.lookup,
                        (target, source, 0 if when == "latest" else stamp),
                        _m_shmtf_transform,
                        "shmtf",
                        stamp_of=lambda r: int(r.stamp_ns),
                    )
                )
                core = _shmtf_core_reader(buf)
                if core is not None:
                    vs.append(
                        Variant(
                            "shmtf",
                            "_core.Reader.lookup",
                            core.lookup,
                            (target, source, 0 if when == "latest" else stamp),
                            _m_shmtf_transform,
                            "info",
                            note="private C reader under Buffer.lookup, for diagnosis: "
                            "the difference is the Python wrapper",
                        )
                    )
                if when == "latest":
                    vs.append(
                        Variant(
                            "shmtf",
                            "Buffer.lookup(t, s, latest stamp)",
                            buf.lookup,
                            (target, source, stamp),
                            _m_shmtf_transform,
                            "info",
                            note="explicit stamp instead of 0, for diagnosis",
                        )
                    )
            if tree is not None and plan is not None:
                out4 = np.empty((4, 4))
                note = "explicit latest common stamp (no time-0 in transform-tree)"
                vs += [
                    Variant(
                        "transform-tree",
                        "Tree.lookup",
                        tree.lookup,
                        (target, source, stamp),
                        _m_single,
                        "tt-same",
                        note=note if when == "latest" else "",
                    ),
                    Variant("transform-tree", "Plan.at", plan.at, (stamp,), _m_single, "tt-plan"),
                    Variant(
                        "transform-tree",
                        "Plan.at_into",
                        plan.at_into,
                        (stamp, out4),
                        functools.partial(_m_out, _m_single, out4),
                        "tt-plan",
                        note="preallocated (4, 4) output",
                    ),
                ]
                if when == "latest":
                    vs.append(
                        Variant(
                            "transform-tree",
                            "Plan.latest",
                            plan.latest,
                            (),
                            _m_single,
                            "info",
                            note="composes each edge's own newest sample, not tf2's "
                            "latest common time: not comparable",
                        )
                    )
            scen.append(Scenario("scalar", depth, when, np.array([stamp]), vs))
    stamps = batch_stamps()
    for depth in DEPTHS:
        source = chain.FRAMES[depth]
        plan = tree.plan(target, source) if tree is not None else None
        for when, st in stamps.items():
            vs = []
            if buf is not None:
                vs.append(
                    Variant(
                        "shmtf",
                        "Buffer.lookup_many",
                        buf.lookup_many,
                        (target, source, st),
                        _m_pair,
                        "shmtf",
                        per_call=st.size,
                    )
                )
                core = _shmtf_core_reader(buf)
                if core is not None:
                    ot, oq = np.empty((st.size, 3)), np.empty((st.size, 4))
                    vs.append(
                        Variant(
                            "shmtf",
                            "_core.Reader.lookup_many(..., out_t, out_q)",
                            core.lookup_many,
                            (target, source, st, ot, oq),
                            functools.partial(_m_out, _m_pair, (ot, oq)),
                            "info",
                            per_call=st.size,
                            note="private C reader, preallocated outputs, for diagnosis",
                        )
                    )
            if tree is not None and plan is not None:
                out7 = np.empty((st.size, 7))
                vs += [
                    Variant(
                        "transform-tree",
                        "Tree.plan(t, s).at(stamps, layout='quat')",
                        tt_plan_at_quat,
                        (tree, target, source, st),
                        _m_quat7,
                        "tt-same",
                        per_call=st.size,
                    ),
                    Variant(
                        "transform-tree",
                        "Plan.at(stamps, layout='quat')",
                        lambda s, p=plan: p.at(s, layout="quat"),
                        (st,),
                        _m_quat7,
                        "tt-plan",
                        per_call=st.size,
                    ),
                    Variant(
                        "transform-tree",
                        "Plan.at_into(stamps, out, layout='quat')",
                        lambda s, p=plan, o=out7: p.at_into(s, o, layout="quat"),
                        (st,),
                        functools.partial(_m_out, _m_quat7, out7),
                        "tt-plan",
                        per_call=st.size,
                        note="preallocated (N, 7) output",
                    ),
                ]
            scen.append(Scenario("batch", depth, when, st, vs))
    if buf is not None and ros is not None:
        time_cls = ros["Time"]
        for when in ("latest", "mid"):
            depth = 3
            source = chain.FRAMES[depth]
            stamp = chain.newest_common_stamp(depth) if when == "latest" else MID_STAMP
            t_arg = time_cls() if when == "latest" else time_cls(nanoseconds=stamp)
            scen.append(
                Scenario(
                    "message",
                    depth,
                    when,
                    np.array([stamp]),
                    [
                        Variant(
                            "shmtf",
                            "Buffer.lookup_transform",
                            buf.lookup_transform,
                            (target, source, t_arg),
                            _m_msg,
                            "shmtf",
                            note="returns geometry_msgs/TransformStamped",
                            stamp_of=lambda m: (
                                m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec
                            ),
                        )
                    ],
                )
            )
    return scen


def check(s: Scenario) -> None:
    """Call each variant once and compare it with the NumPy reference."""
    ref = chain.matrices(*chain.reference_lookup(s.depth, s.stamps))
    for v in s.variants:
        try:
            res = v.fn(*v.args)
            v.check_diff = float(np.max(np.abs(v.to_matrices(res) - ref)))
        except Exception as e:
            v.error = f"{type(e).__name__}: {e}"
            continue
        if v.stamp_of is not None:
            try:
                got = v.stamp_of(res)
            except Exception as e:
                v.stamp_error = f"stamp unreadable ({type(e).__name__}: {e})"
            else:
                if got != int(s.stamps[0]):
                    v.stamp_error = f"reports stamp {got}, expected {int(s.stamps[0])}"


def measure(s: Scenario, repeats: int, n_scalar: int, n_batches: int) -> None:
    """Time every working variant of ``s``, in turns, ``repeats`` times."""
    live = [v for v in s.variants if v.error is None]
    for v in live:  # warm-up
        time_calls(v.fn, v.args, max(1, (n_scalar // 20) if v.per_call == 1 else 2))
    for r in range(repeats):
        k = r % len(live) if live else 0
        for v in live[k:] + live[:k]:
            n = n_scalar if v.per_call == 1 else n_batches
            ns = time_calls(v.fn, v.args, n)
            v.samples.append(ns / (n * v.per_call))


# ------------------------------------------------------------------------------------------
# processes


class Writer:
    """A writer process started with ``spawn``; see :mod:`_writers`."""

    def __init__(self, target: Callable[..., None], name: str) -> None:
        ctx = mp.get_context("spawn")
        self.name = name
        self._rx, tx = ctx.Pipe(duplex=False)
        self._stop = ctx.Event()
        self.proc = ctx.Process(target=target, args=(name, tx, self._stop), daemon=True)
        self.proc.start()
        tx.close()
        self.info: dict[str, Any] = {}

    def wait_ready(self, timeout: float = 300.0) -> dict[str, Any]:
        if not self._rx.poll(timeout):
            raise TimeoutError(f"writer {self.name} not ready after {timeout} s")
        try:
            msg: dict[str, Any] = self._rx.recv()
        except EOFError:
            self.proc.join(5)
            raise RuntimeError(
                f"writer {self.name} exited (code {self.proc.exitcode}) before it was ready"
            ) from None
        if not msg.get("ok"):
            raise RuntimeError(f"writer {self.name} failed:\n{msg.get('error')}")
        self.info = msg
        self.info["pid"] = self.proc.pid
        return msg

    def stop(self) -> None:
        self._stop.set()
        self.proc.join(15)
        if self.proc.is_alive():
            self.proc.terminate()
            self.proc.join(5)


def _import_shmtf() -> tuple[Any, str]:
    try:
        shmtf = importlib.import_module("shmtf")
        _ = shmtf.Buffer, importlib.import_module("shmtf.writer").TransformStore
    except Exception as e:
        return None, f"shmtf not importable ({type(e).__name__}: {e})"
    return shmtf, ""


def _import_ros() -> tuple[dict[str, Any] | None, str]:
    try:
        importlib.import_module("geometry_msgs.msg")
        rclpy_time = importlib.import_module("rclpy.time")
    except Exception as e:
        return None, f"geometry_msgs/rclpy not importable ({type(e).__name__}: {e})"
    return {"Time": rclpy_time.Time}, ""


def _tf2_status() -> str:
    try:
        importlib.import_module("tf2_py")
    except Exception:
        return (
            "tf2_py not installable here: ROS 2's tf2_py is published neither on PyPI "
            "(the ros-jazzy-* wheels have no tf2, tf2_ros or tf2_py) nor in Debian 12, whose "
            "python3-tf2 is ROS 1's tf2 0.7.6 for the system Python. No tf2 column."
        )
    return "tf2_py importable but not benchmarked by this script"


def _version(dist: str) -> str | None:
    try:
        return importlib.metadata.version(dist)
    except importlib.metadata.PackageNotFoundError:
        return None


# ------------------------------------------------------------------------------------------
# report


def _stats(xs: list[float]) -> dict[str, float]:
    return {"median": float(statistics.median(xs)), "min": float(min(xs)), "max": float(max(xs))}


def _paired_ratio(a: Variant, b: Variant) -> dict[str, float] | None:
    """a/b per repeat (same repeat, adjacent in time), then median/min/max."""
    if not a.samples or not b.samples:
        return None
    rs = [x / y for x, y in zip(a.samples, b.samples, strict=False)]
    return _stats(rs)


def _best_tt(s: Scenario) -> Variant | None:
    cands = [v for v in s.variants if v.role in ("tt-same", "tt-plan") and v.samples]
    return min(cands, key=lambda v: statistics.median(v.samples)) if cands else None


def _get(s: Scenario, role: str) -> Variant | None:
    return next((v for v in s.variants if v.role == role), None)


def _us(v: Variant | None, digits: int = 3) -> str:
    if v is None:
        return "—"
    if v.error:
        return "error"
    if not v.samples:
        return "—"
    st = _stats(v.samples)
    f = f"{{:.{digits}f}}"
    flag = "" if v.check_diff is None or v.check_diff <= TOL else " ⚠wrong"
    return (
        f"{f.format(st['median'] / 1e3)} "
        f"[{f.format(st['min'] / 1e3)}-{f.format(st['max'] / 1e3)}]{flag}"
    )


def _ratio(r: dict[str, float] | None) -> str:
    if r is None:
        return "—"
    return f"{r['median']:.2f}x [{r['min']:.2f}-{r['max']:.2f}]"


def evaluate_targets(scen: list[Scenario]) -> list[dict[str, Any]]:
    """The issue's figures, each with what was measured and whether it was reached."""
    by = {s.key: s for s in scen}
    out: list[dict[str, Any]] = []

    def med(v: Variant | None) -> float | None:
        return statistics.median(v.samples) if v is not None and v.samples else None

    for when in ("latest", "mid"):
        s = by.get(f"scalar/depth3/{when}")
        sh = _get(s, "shmtf") if s else None
        m = med(sh)
        out.append(
            {
                "target": f"lookup() depth 3, {when}: median <= 0.5 µs",
                "measured_us": None if m is None else m / 1e3,
                "met": None if m is None else m <= 500.0,
            }
        )
        for label, tv in (
            ("transform-tree Tree.lookup (same call shape)", _get(s, "tt-same") if s else None),
            ("fastest transform-tree call", _best_tt(s) if s else None),
        ):
            mt = med(tv)
            out.append(
                {
                    "target": f"lookup() depth 3, {when}: no slower than {label}"
                    + (f" = {tv.api}" if tv is not None and "fastest" in label else ""),
                    "measured_us": None if m is None else m / 1e3,
                    "reference_us": None if mt is None else mt / 1e3,
                    "met": None if m is None or mt is None else m <= mt,
                }
            )
    for when in ("sweep", "random"):
        s = by.get(f"batch/depth3/{when}")
        m = med(_get(s, "shmtf") if s else None)
        out.append(
            {
                "target": f"lookup_many() depth 3, 10,000 {when} stamps: <= 0.1 µs per stamp",
                "measured_us": None if m is None else m / 1e3,
                "met": None if m is None else m <= 100.0,
            }
        )
    s = by.get("message/depth3/mid")
    m = med(_get(s, "shmtf") if s else None)
    out.append(
        {
            "target": "lookup_transform() depth 3, mid: <= 5 µs",
            "measured_us": None if m is None else m / 1e3,
            "met": None if m is None else m <= 5000.0,
        }
    )
    return out


def render_md(result: dict[str, Any], scen: list[Scenario]) -> str:
    """The markdown report: settings, two tables, the targets, and what was skipped."""
    meta = result["meta"]
    lines = [
        "# Lookup benchmark: shmtf vs transform-tree",
        "",
        f"{meta['date']}, {meta['machine']}, Python {meta['python']}, "
        f"shmtf {meta['versions']['shmtf'] or 'absent'} (repo {meta['repo']}), "
        f"transform-tree {meta['versions']['transform-tree'] or 'absent'}, "
        f"numpy {meta['versions']['numpy']}. "
        f"{'QUICK run. ' if meta['quick'] else ''}"
        f"Load average before/after: {meta['loadavg_before'][0]:.2f}/"
        f"{meta['loadavg_after'][0]:.2f}. "
        f"Scalar: {meta['repeats']} x {meta['n_scalar']:,} calls; batch: "
        f"{meta['repeats']} x {meta['n_batches']} batches of {BATCH_N:,} stamps. "
        "Median [min-max] over repeats; ratio = shmtf time / transform-tree time, paired "
        "per repeat (below 1: shmtf faster).",
        "",
        f"Chain `{' -> '.join(chain.FRAMES)}`, every edge dynamic at 100 Hz, 12 s "
        "published into a 10 s cache (full, wrapped). Lookups are "
        f"`({chain.FRAMES[0]}, FRAMES[depth])`. Each writer in its own process; readers in "
        f"this one (pid {meta['reader_pid']}; writers "
        + ", ".join(f"{k} pid {w.get('pid')}" for k, w in result["writers"].items())
        + '). transform-tree is opened with `interp="lerpslerp"` (tf2\'s lerp + slerp).',
        "",
    ]
    for note in result["skipped"].values():
        lines.append(f"- **Skipped:** {note}")
    lines.append("")
    lines += [
        "## lookup(): µs per call",
        "",
        "| depth | time | shmtf `Buffer.lookup` | tt `Tree.lookup` | tt `Plan.at` "
        "| tt `Plan.at_into` | shmtf / tt.lookup | shmtf / fastest tt |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for s in scen:
        if s.kind != "scalar":
            continue
        sh = _get(s, "shmtf")
        same = _get(s, "tt-same")
        plans = [v for v in s.variants if v.role == "tt-plan"]
        best = _best_tt(s)
        lines.append(
            f"| {s.depth} | {s.when} | {_us(sh)} | {_us(same)} | "
            f"{_us(plans[0] if plans else None)} | {_us(plans[1] if len(plans) > 1 else None)} | "
            f"{_ratio(_paired_ratio(sh, same) if sh and same else None)} | "
            f"{_ratio(_paired_ratio(sh, best) if sh and best else None)} |"
        )
    lines += [
        "",
        "## lookup_many(): µs per stamp, 10,000 stamps per call",
        "",
        "sweep = sorted, evenly over 100 ms, ending 50 ms before the newest common stamp; "
        "random = uniform over the 10 s window, unsorted.",
        "",
        "| depth | stamps | shmtf `lookup_many` | tt `plan().at(quat)` | tt `Plan.at(quat)` "
        "| tt `Plan.at_into(quat)` | shmtf / tt plan().at | shmtf / fastest tt |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for s in scen:
        if s.kind != "batch":
            continue
        sh = _get(s, "shmtf")
        same = _get(s, "tt-same")
        plans = [v for v in s.variants if v.role == "tt-plan"]
        best = _best_tt(s)
        lines.append(
            f"| {s.depth} | {s.when} | {_us(sh, 4)} | {_us(same, 4)} | "
            f"{_us(plans[0] if plans else None, 4)} | "
            f"{_us(plans[1] if len(plans) > 1 else None, 4)} | "
            f"{_ratio(_paired_ratio(sh, same) if sh and same else None)} | "
            f"{_ratio(_paired_ratio(sh, best) if sh and best else None)} |"
        )
    msg = [s for s in scen if s.kind == "message"]
    lines += ["", "## lookup_transform(): µs per call (geometry_msgs/TransformStamped)", ""]
    if msg:
        lines += ["| depth | time | shmtf `lookup_transform` |", "|---|---|---|"]
        lines += [f"| {s.depth} | {s.when} | {_us(_get(s, 'shmtf'))} |" for s in msg]
    else:
        lines.append("Not measured; see Skipped.")
    info = [(s, v) for s in scen for v in s.variants if v.role == "info" and v.samples]
    if info:
        lines += ["", "Also timed, not compared:"]
        lines += [
            f"- {s.kind} depth {s.depth} {s.when}: {v.impl} `{v.api}` "
            f"{_us(v, 4 if s.kind == 'batch' else 3).replace(' ⚠wrong', '')} µs; "
            f"max diff from tf2's answer {v.check_diff:.2g} ({v.note})"
            for s, v in info
        ]
    lines += ["", "## Targets", "", "| target | measured µs | met |", "|---|---|---|"]
    for t in result["targets"]:
        meas = "—" if t["measured_us"] is None else f"{t['measured_us']:.4f}"
        if t.get("reference_us") is not None:
            meas += f" vs {t['reference_us']:.4f}"
        met = {True: "yes", False: "**no**", None: "not measured"}[t["met"]]
        lines.append(f"| {t['target']} | {meas} | {met} |")
    bad = [
        (s, v)
        for s in scen
        for v in s.variants
        if v.role != "info"
        and (v.error or v.stamp_error or (v.check_diff is not None and v.check_diff > TOL))
    ]
    lines += ["", "## Correctness", ""]
    lines.append(
        f"Every variant was compared with a NumPy reference (tf2's lerp + slerp) before "
        f"timing; tolerance {TOL:g} per matrix element. "
        + (
            "All agree."
            if not bad
            else "Disagreements or errors: "
            + "; ".join(
                f"{s.key} {v.impl} {v.api}: "
                + ", ".join(
                    x
                    for x in (
                        v.error,
                        v.stamp_error,
                        f"max diff {v.check_diff:.3g}" if v.check_diff is not None else None,
                    )
                    if x
                )
                for s, v in bad
            )
        )
    )
    cal = result["calibration"]
    lines += [
        "",
        "Machine yardsticks (same run): a loop calling `lambda: None` "
        f"{cal['lambda_call_ns']:.0f} ns/iter, "
        f"`np.empty(7)` {cal['np_empty7_ns']:.0f} ns, Python call with 3 args "
        f"{cal['py_call3_ns']:.0f} ns, `sum(range(100))` {cal['sum_range100_ns']:.0f} ns.",
        "",
    ]
    return "\n".join(lines)


def _write_atomic(path: Path, text: str) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="3 x 20k calls, 3 x 5 batches")
    ap.add_argument("--repeats", type=int)
    ap.add_argument("--calls", type=int, help="scalar calls per repeat")
    ap.add_argument("--batches", type=int, help="batches per repeat")
    ap.add_argument("--out-dir", type=Path, default=HERE / "results")
    ap.add_argument("--skip-tt", action="store_true", help="measure shmtf only")
    ap.add_argument("--skip-shmtf", action="store_true", help="measure transform-tree only")
    a = ap.parse_args(argv)
    repeats = a.repeats or (3 if a.quick else 5)
    n_scalar = a.calls or (20_000 if a.quick else 100_000)
    n_batches = a.batches or (5 if a.quick else 20)
    stem = "lookup-quick" if a.quick else "lookup"

    skipped: dict[str, str] = {}
    shmtf_mod: Any
    shmtf_mod, why = (None, "shmtf skipped (--skip-shmtf)") if a.skip_shmtf else _import_shmtf()
    if shmtf_mod is None:
        skipped["shmtf"] = why
    ros, why = _import_ros()
    if ros is None:
        skipped["lookup_transform"] = f"lookup_transform() not measured: {why}"
    skipped["tf2"] = _tf2_status()
    tt_mod: Any = None
    if a.skip_tt:
        skipped["transform-tree"] = "transform-tree skipped (--skip-tt)"
    else:
        try:
            tt_mod = importlib.import_module("tf_tree")
        except Exception as e:
            skipped["transform-tree"] = f"transform-tree not importable ({e})"

    load_before = os.getloadavg()
    tag = f"{os.getpid()}"
    writers: dict[str, Writer] = {}
    buf = tree = None
    tt_reader: dict[str, bool] = {}
    try:
        if shmtf_mod is not None:
            writers["shmtf"] = Writer(_writers.shmtf_writer, f"shmtf_bench_{tag}")
        if tt_mod is not None:
            writers["transform-tree"] = Writer(_writers.tt_writer, f"shmtf_bench_tt_{tag}")
        for k, w in list(writers.items()):
            try:
                w.wait_ready()
                print(
                    f"{k} writer pid {w.proc.pid}: {w.info['samples']} samples in "
                    f"{w.info['fill_ns'] / 1e9:.2f} s",
                    file=sys.stderr,
                )
            except Exception as e:
                skipped[k] = f"{k} writer failed: {e}"
                w.stop()
                del writers[k]
        if "shmtf" in writers:
            try:
                buf = shmtf_mod.Buffer(name=writers["shmtf"].name, timeout=2.0)
            except Exception:
                skipped["shmtf"] = f"shmtf Buffer failed:\n{traceback.format_exc()}"
        if "transform-tree" in writers:
            tree = tt_mod.open(name=writers["transform-tree"].name)  # mode="ro"
            tt_reader = {"shared": tree.is_shared(), "writable": tree.is_writable()}
            if not tree.is_shared():
                skipped["tt-shared"] = "transform-tree reader is NOT on a shared arena"

        scen = build_scenarios(buf, tree, ros if buf is not None else None)
        cal = calibrate()
        for s in scen:
            check(s)
            t0 = time.perf_counter()
            measure(s, repeats, n_scalar, n_batches)
            print(f"  {s.key}: {time.perf_counter() - t0:.1f} s", file=sys.stderr)
    finally:
        buf = None
        tree = None
        for w in writers.values():
            w.stop()

    result: dict[str, Any] = {
        "meta": {
            "date": _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC"),
            "machine": f"{platform.machine()}, {os.cpu_count()} CPUs, {_cpu_model()}",
            "python": platform.python_version(),
            "versions": {
                "shmtf": (_version("shmtf") or getattr(shmtf_mod, "__version__", "unknown"))
                if shmtf_mod is not None
                else None,
                "transform-tree": _version("transform_tree") if tt_mod is not None else None,
                "numpy": np.__version__,
            },
            "repo": repo_state(),
            "quick": a.quick,
            "repeats": repeats,
            "n_scalar": n_scalar,
            "n_batches": n_batches,
            "batch_n": BATCH_N,
            "reader_pid": os.getpid(),
            "loadavg_before": list(load_before),
            "loadavg_after": list(os.getloadavg()),
            "chain": list(chain.FRAMES),
            "cache_time_ns": chain.CACHE_TIME_NS,
            "write_seconds": chain.WRITE_SECONDS,
            "mid_stamp_ns": MID_STAMP,
            "query_window_ns": list(chain.query_window()),
            "tt_interp": "lerpslerp",
            "tt_reader": tt_reader,
            "tt_capacity": _writers.TT_CAPACITY,
            "units": "ns per call (scalar, message) or per stamp (batch)",
        },
        "writers": {k: w.info for k, w in writers.items()},
        "skipped": skipped,
        "calibration": cal,
        "results": [
            {
                "scenario": s.key,
                "kind": s.kind,
                "depth": s.depth,
                "when": s.when,
                "impl": v.impl,
                "api": v.api,
                "role": v.role,
                "note": v.note,
                "error": v.error,
                "max_abs_diff_vs_reference": v.check_diff,
                "stamp_error": v.stamp_error,
                "samples_ns": v.samples,
                **({k: val for k, val in _stats(v.samples).items()} if v.samples else {}),
            }
            for s in scen
            for v in s.variants
        ],
        "ratios": [
            {
                "scenario": s.key,
                "shmtf_over": other.api,
                **r,
            }
            for s in scen
            if (sh := _get(s, "shmtf")) is not None
            for other in s.variants
            if other.role in ("tt-same", "tt-plan") and (r := _paired_ratio(sh, other)) is not None
        ],
    }
    result["targets"] = evaluate_targets(scen)
    md = render_md(result, scen)
    a.out_dir.mkdir(parents=True, exist_ok=True)
    _write_atomic(a.out_dir / f"{stem}.json", json.dumps(result, indent=1) + "\n")
    _write_atomic(a.out_dir / f"{stem}.md", md)
    print(md)
    return 0


def repo_state() -> str:
    """``git describe --always --dirty`` of the repository, so a result names its code."""
    try:
        out = subprocess.run(
            ["git", "-C", str(HERE.parent), "describe", "--always", "--dirty"],
            capture_output=True,
            text=True,
            check=False,
            timeout=10,
        )
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    state = out.stdout.strip() or "unknown"
    core = sorted((HERE.parent / "shmtf").glob("_core*.so"))
    if core:
        state += f", _core sha256 {hashlib.sha256(core[0].read_bytes()).hexdigest()[:12]}"
    return state


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown CPU"


if __name__ == "__main__":
    sys.exit(main())
