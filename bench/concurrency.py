"""Seqlock stress for minutes: the writer and readers of tests/test_concurrency.py, longer.

    python bench/concurrency.py --seconds 60 --readers 2 [--json out.json]

One writer process rewrites a self-checking transform chain as fast as it can (16-sample rings,
shuffled stamps, so rings wrap and shift constantly); each reader process checks every lookup,
interpolation, latest-time lookup and batch against the stamp it carries. Prints what was checked,
how many answers were torn or mixed (must be 0), how many lookups were refused as contended while
the writer was alive (must be 0), and how many stamps had left the ring before their lookup
(legitimate ExtrapolationExceptions). Exit status 1 if anything was bad.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))

import support.seqlock_stress as seqlock_stress


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--readers", type=int, default=2)
    ap.add_argument("--json", default=None, help="also write the full report here")
    args = ap.parse_args()
    load_before = os.getloadavg()
    summary = seqlock_stress.run(args.seconds, args.readers)
    summary["loadavg_before"] = load_before
    summary["loadavg_after"] = os.getloadavg()
    w = summary["writer"]
    print(
        f"{args.seconds:g} s, {args.readers} readers, load {load_before[0]:.1f} -> "
        f"{summary['loadavg_after'][0]:.1f}"
    )
    print(
        f"writer: {w['stored']} transforms stored ({w['stored'] / args.seconds:,.0f}/s), "
        f"{w['overwritten']} overwritten, {w['refused']} refused"
    )
    for kind, n in sorted(summary["checked"].items()):
        print(f"  checked {kind:22s} {n:>10,}")
    print(f"  checked total          {summary['checked_total']:>10,}")
    print(f"  torn or mixed          {summary['bad']:>10,}")
    print(f"  contended (live writer){summary['contended']:>10,}")
    print(f"  left the ring first    {summary['unavailable']:>10,}")
    for r in summary["readers"]:
        for e in r["examples"][:3]:
            print(f"  reader {r['seed']}: {e}")
    if args.json:
        Path(args.json).write_text(json.dumps(summary, indent=1))
    return 1 if summary["bad"] or summary["contended"] else 0


if __name__ == "__main__":
    sys.exit(main())
