"""Local transforms and speed: the fast paths with and without transforms set on the Buffer.

Run from the repository root::

    .venv/bin/python bench/local.py            # 5 x 100k scalar calls, 5 x 20 batches
    .venv/bin/python bench/local.py --quick    # 3 x 20k, 3 x 5

One writer process publishes run.py's chain (6 dynamic edges at 100 Hz). This process reads
it through three Buffers on the same segment:

* ``plain``: nothing set locally (the state every Buffer starts in);
* ``local``: one static transform set locally on a frame hanging off the chain, so lookups
  of the shared chain go through the overlay walk (frame names resolved across both);
* the same ``local`` Buffer for a chain that ends in the local frame (mixed chain).

Every variant is timed in turns with the order rotating, so the ratios come from the same
minutes of machine time; the load average is recorded. Writes ``bench/results/local.json``
and ``bench/results/local.md`` (``--quick``: ``local-quick.*``).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import uuid
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
if str(HERE) not in sys.path:
    sys.path.insert(0, str(HERE))

import _chain as chain  # noqa: E402
import _writers  # noqa: E402
import numpy as np  # noqa: E402
from run import MID_STAMP, Writer, time_calls  # noqa: E402

DEPTH = 3
BATCH_N = 10_000


def _local_msg(parent: str, child: str) -> Any:
    from geometry_msgs.msg import TransformStamped

    m = TransformStamped()
    m.header.frame_id = parent
    m.child_frame_id = child
    m.transform.translation.x = 0.25
    m.transform.rotation.w = 1.0
    return m


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args(argv)
    repeats, n_scalar, n_batches = (3, 20_000, 5) if args.quick else (5, 100_000, 20)

    import shmtf

    name = f"shmtf_bench_local_{uuid.uuid4().hex[:8]}"
    w = Writer(_writers.shmtf_writer, name)
    try:
        w.wait_ready()
        plain = shmtf.Buffer(name=name, timeout=5.0, require_writer=True)
        local = shmtf.Buffer(name=name, timeout=5.0, require_writer=True)
        local.set_transform_static(_local_msg(chain.FRAMES[DEPTH], "tool"), "bench")
        target, source = chain.FRAMES[0], chain.FRAMES[DEPTH]
        stamps = np.linspace(*chain.query_window(), BATCH_N).astype(np.int64)
        # same answers first
        a, b = plain.lookup(target, source, MID_STAMP), local.lookup(target, source, MID_STAMP)
        assert np.array_equal(a.translation, b.translation)
        assert np.array_equal(a.rotation, b.rotation)
        mixed = local.lookup(target, "tool", MID_STAMP)
        assert np.allclose(mixed.as_matrix() @ [0, 0, 0, 1], a.as_matrix() @ [0.25, 0, 0, 1])
        pt, pq = plain.lookup_many(target, source, stamps)
        lt, lq = local.lookup_many(target, source, stamps)
        assert np.array_equal(pt, lt) and np.array_equal(pq, lq)

        scalar = {
            "lookup plain": (plain.lookup, (target, source, MID_STAMP)),
            "lookup local-set": (local.lookup, (target, source, MID_STAMP)),
            "lookup mixed chain": (local.lookup, (target, "tool", MID_STAMP)),
            "lookup_transform plain": (plain.lookup_transform, (target, source, MID_STAMP)),
            "lookup_transform local-set": (local.lookup_transform, (target, source, MID_STAMP)),
            "lookup_transform mixed chain": (local.lookup_transform, (target, "tool", MID_STAMP)),
        }
        batch = {
            "lookup_many plain": (plain.lookup_many, (target, source, stamps)),
            "lookup_many local-set": (local.lookup_many, (target, source, stamps)),
            "lookup_many mixed chain": (local.lookup_many, (target, "tool", stamps)),
        }
        res: dict[str, list[float]] = {k: [] for k in (*scalar, *batch)}
        for rep in range(repeats):
            keys = list(scalar)
            keys = keys[rep % len(keys) :] + keys[: rep % len(keys)]
            for k in keys:
                fn, a_ = scalar[k]
                res[k].append(time_calls(fn, a_, n_scalar) / n_scalar / 1000.0)
            keys = list(batch)
            keys = keys[rep % len(keys) :] + keys[: rep % len(keys)]
            for k in keys:
                fn, a_ = batch[k]
                res[k].append(time_calls(fn, a_, n_batches) / n_batches / BATCH_N)  # ns/stamp
        plain.close()
        local.close()
    finally:
        w.stop()
    med = {k: statistics.median(v) for k, v in res.items()}
    out = {
        "load_average": os.getloadavg(),
        "depth": DEPTH,
        "repeats": repeats,
        "scalar_calls": n_scalar,
        "batches": n_batches,
        "batch_stamps": BATCH_N,
        "median": med,
        "ratios": {k: med[k] / med[k.split(" ")[0] + " plain"] for k in med},
    }
    lines = [
        f"# Local transforms, depth {DEPTH} (load average {out['load_average'][0]:.2f})",
        "",
        "| call | median | vs plain |",
        "|---|---|---|",
    ]
    for k, v in med.items():
        unit = "ns/stamp" if k.startswith("lookup_many") else "µs"
        lines.append(f"| {k} | {v:.3f} {unit} | {out['ratios'][k]:.2f} |")
    text = "\n".join(lines) + "\n"
    print(text)
    stem = "local-quick" if args.quick else "local"
    results = HERE / "results"
    results.mkdir(exist_ok=True)
    (results / f"{stem}.json").write_text(json.dumps(out, indent=2) + "\n")
    (results / f"{stem}.md").write_text(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
