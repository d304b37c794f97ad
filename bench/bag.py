"""Recordings: loading a bag's /tf whole, its memory, deskew and lookups, against real tf2.

Run with the interpreter of the tf2 build's environment (the anchors are real tf2)::

    SHMTF_TF2_PREFIX=<dir> LD_LIBRARY_PATH=<dir>/install/lib \\
        <dir>/venv/bin/python bench/bag.py [--seconds 3600] [--anchor-seconds 60]

(with this checkout first on ``PYTHONPATH`` if that environment has another shmtf installed:
the script's directory, not the working directory, heads ``sys.path``).

The recording is an mcap bag (rosbags' writer) of ``--seconds`` at 100 Hz, one TFMessage per
tick with 30 transforms (``map -> odom -> base_link`` and 28 sensor and joint frames under
``base_link``, all dynamic), so 3000 transforms per second of recording. Its messages are
built as CDR here, byte for byte what rclpy would serialize, so that writing the bag is cheap.

Figures, each beside its anchor from the same run:

1. **load**: ``Buffer.from_bag`` of the whole bag (its one pass over the bag and the write of
   the segment), transforms per second; anchor: rosbags deserializing each message
   plus a tf2_py ``BufferCore.set_transform`` per transform, over the first
   ``--anchor-seconds`` of the same bag (the whole hour would take tf2 minutes);
2. **memory per stored sample**: the segment's memory (the blocks /dev/shm holds for it) over
   the samples stored; anchor: tf2's RSS growth per sample over the anchor load;
3. **deskew**: ``transform_points`` of 100k points, each at its own stamp over 0.1 s, against
   the recording; anchor: one tf2 ``lookup_transform_core`` per point (timed over 10k points,
   scaled);
4. **lookup at a random time**: ``Buffer.lookup`` at a time drawn uniformly over the whole
   recording; anchor: tf2 ``lookup_transform_core`` at a random time over its (shorter) history.
   tf2 searches a frame's history linearly, so its figure is flattered by the shorter history.

Writes ``bench/results/bag.{json,md}`` (``--seconds`` under 3600: ``bag-<N>s.*``).
"""

from __future__ import annotations

import argparse
import gc
import os
import random
import resource
import shutil
import statistics
import struct
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
if str(HERE) not in sys.path:
    sys.path.insert(0, str(HERE))

import _harness as h  # noqa: E402
import numpy as np  # noqa: E402

S = 1_000_000_000
T0 = 1_700_000_000 * S
HZ = 100
CHILDREN = ["odom", "base_link", *[f"link_{i:02d}" for i in range(28)]]
PARENTS = ["map", "odom", *["base_link"] * 28]


def _string(s: str, buf: bytearray) -> None:
    while len(buf) % 4:
        buf.append(0)
    raw = s.encode() + b"\0"
    buf += struct.pack("<I", len(raw)) + raw


def tfmessage_cdr(stamp: int, k: int) -> bytes:
    """One TFMessage of the 30 transforms at ``stamp`` (CDR, little-endian)."""
    body = bytearray(struct.pack("<I", len(CHILDREN)))
    sec, nsec = divmod(stamp, S)
    for j, (parent, child) in enumerate(zip(PARENTS, CHILDREN, strict=True)):
        while len(body) % 4:
            body.append(0)
        body += struct.pack("<iI", sec, nsec)
        _string(parent, body)
        _string(child, body)
        while len(body) % 8:
            body.append(0)
        a = 0.001 * k + 0.1 * j
        body += struct.pack("<7d", a, 0.5 * j, 0.0, 0.0, 0.0, np.sin(a / 2), np.cos(a / 2))
    return b"\x00\x01\x00\x00" + bytes(body)


def write_recording(path: Path, seconds: int) -> int:
    """Write the mcap bag; return its transform count."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_JAZZY)
    n = seconds * HZ
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        c = w.add_connection("/tf", "tf2_msgs/msg/TFMessage", typestore=ts)
        for k in range(n):
            stamp = T0 + k * (S // HZ)
            w.write(c, stamp, tfmessage_cdr(stamp, k))
    # check the hand-made CDR once against rosbags' own deserializer
    msg = ts.deserialize_cdr(tfmessage_cdr(T0, 0), "tf2_msgs/msg/TFMessage")
    assert msg.transforms[29].child_frame_id == "link_27"
    return n * len(CHILDREN)


def _rss() -> int:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * resource.getpagesize()


class _Ns:
    __slots__ = ("nanoseconds",)

    def __init__(self, ns: int) -> None:
        self.nanoseconds = ns


def tf2_anchor(path: Path, seconds: int, rng: random.Random, lookups: int) -> dict[str, Any]:
    """rosbags deserialize + tf2_py set_transform over the first ``seconds``; then lookups."""
    from shmtf.tools.tf2check.locate import locate_build

    locate_build().activate()  # $SHMTF_TF2_PREFIX's tf2_py and geometry2 packages on sys.path
    import tf2_py
    from geometry_msgs.msg import TransformStamped
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_JAZZY)
    core = tf2_py.BufferCore(_Ns(3600 * S * 2))
    stop = T0 + seconds * S
    gc.collect()
    rss0 = _rss()
    n = 0
    t0, c0 = time.perf_counter(), time.process_time()
    with AnyReader([path], default_typestore=ts) as reader:
        for conn, _t, raw in reader.messages(stop=stop):
            msg = reader.deserialize(raw, conn.msgtype)
            for tr in msg.transforms:
                m = TransformStamped()
                m.header.frame_id = tr.header.frame_id
                m.header.stamp.sec = tr.header.stamp.sec
                m.header.stamp.nanosec = tr.header.stamp.nanosec
                m.child_frame_id = tr.child_frame_id
                v, q = tr.transform.translation, tr.transform.rotation
                m.transform.translation.x, m.transform.translation.y = v.x, v.y
                m.transform.translation.z = v.z
                m.transform.rotation.x, m.transform.rotation.y = q.x, q.y
                m.transform.rotation.z, m.transform.rotation.w = q.z, q.w
                core.set_transform(m, "bag")
                n += 1
    load_s, load_cpu = time.perf_counter() - t0, time.process_time() - c0
    gc.collect()
    rss_growth = _rss() - rss0
    hi = T0 + seconds * S - S // HZ
    times = [rng.randint(T0, hi) for _ in range(lookups)]
    t0 = time.perf_counter()
    for t in times:
        core.lookup_transform_core("map", "link_13", _Ns(t))
    per_lookup = (time.perf_counter() - t0) / lookups
    stamps = np.linspace(T0 + S, T0 + S + S // 10, 10_000).astype(np.int64)
    t0 = time.perf_counter()
    for t in stamps:
        core.lookup_transform_core("odom", "link_13", _Ns(int(t)))
    per_point = (time.perf_counter() - t0) / len(stamps)
    return {
        "transforms": n,
        "load_s": load_s,
        "transforms_per_s": n / load_s,
        "load_cpu_s": load_cpu,
        "transforms_per_cpu_s": n / load_cpu,
        "rss_growth_bytes": rss_growth,
        "bytes_per_sample": rss_growth / n,
        "lookup_us": per_lookup * 1e6,
        "deskew_100k_ms_scaled": per_point * 100_000 * 1e3,
    }


def shmtf_side(path: Path, seconds: int, rng: random.Random, lookups: int) -> dict[str, Any]:
    """Buffer.from_bag of the whole bag; memory; deskew; random lookups."""
    import shmtf
    from shmtf.segment import unlink_segment

    name = f"/shmtf_bench_bag_{os.getpid()}"
    from shmtf.bag import BagSource

    gc.collect()
    with BagSource.open(path) as src:  # what one rosbags pass over the bag costs, alone
        t0 = time.perf_counter()
        for _rec in src.records():
            pass
        read_s = time.perf_counter() - t0
    gc.collect()
    rss0 = _rss()
    t0, c0 = time.perf_counter(), time.process_time()
    buf = shmtf.Buffer.from_bag(path, segment=name)
    load_s, load_cpu = time.perf_counter() - t0, time.process_time() - c0
    peak_rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024  # KiB on Linux
    try:
        rep = buf.report  # type: ignore[attr-defined]
        st = os.stat("/dev/shm" + name)
        seg_bytes = st.st_blocks * 512
        hi = T0 + seconds * S - S // HZ
        times = [rng.randint(T0, hi) for _ in range(lookups)]
        buf.lookup("map", "link_13", times[0])
        t0 = time.perf_counter()
        for t in times:
            buf.lookup("map", "link_13", t)
        per_lookup = (time.perf_counter() - t0) / lookups
        start = T0 + (seconds // 2) * S
        stamps = np.sort(np.linspace(start, start + S // 10, 100_000).astype(np.int64))
        pts = np.random.default_rng(1).normal(size=(100_000, 3))
        buf.transform_points(pts, "odom", "link_13", stamps)
        runs = []
        for _ in range(20):
            t0 = time.perf_counter()
            buf.transform_points(pts, "odom", "link_13", stamps)
            runs.append(time.perf_counter() - t0)
        return {
            "transforms": rep.transforms,
            "stored": rep.stored,
            "overwritten": rep.overwritten,
            "refused": rep.refused,
            "load_s": load_s,
            "load_cpu_s": load_cpu,
            "read_s": rep.read_s,
            "write_s": rep.write_s,
            "passes": rep.passes,
            "rosbags_read_s": read_s,
            "transforms_per_s": rep.stored / load_s,
            "transforms_per_cpu_s": rep.stored / load_cpu,
            "segment_bytes": seg_bytes,
            "rss_before_load_bytes": rss0,
            "peak_rss_bytes": peak_rss,
            "segment_size": rep.capacities.segment_size(),
            "bytes_per_sample": seg_bytes / rep.stored,
            "lookup_us": per_lookup * 1e6,
            "deskew_100k_ms": statistics.median(runs) * 1e3,
            "deskew_100k_ms_best": min(runs) * 1e3,
        }
    finally:
        buf.close()
        unlink_segment(name)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--seconds", type=int, default=3600, help="recording length (3600)")
    p.add_argument("--anchor-seconds", type=int, default=60, help="tf2's part of it (60)")
    p.add_argument("--lookups", type=int, default=20_000)
    args = p.parse_args(argv)
    meta = h.metadata(sys.argv)
    rng = random.Random(7)
    work = Path(tempfile.mkdtemp(prefix="shmtf-bench-bag-"))
    try:
        path = work / "drive"
        t0 = time.perf_counter()
        total = write_recording(path, args.seconds)
        write_s = time.perf_counter() - t0
        bag_bytes = sum(f.stat().st_size for f in path.iterdir())
        sh = shmtf_side(path, args.seconds, rng, args.lookups)
        tf = tf2_anchor(path, min(args.anchor_seconds, args.seconds), rng, args.lookups)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    h.finish(meta)
    data = {
        "meta": meta,
        "recording": {
            "seconds": args.seconds,
            "transforms": total,
            "mcap_bytes": bag_bytes,
            "write_s": write_s,
        },
        "shmtf": sh,
        "tf2": tf,
    }
    rows = [
        [
            "load /tf (mcap), transforms/s",
            f"{sh['transforms_per_s'] / 1e6:.2f} M/s ({sh['stored']} in {sh['load_s']:.1f} s)",
            f"{tf['transforms_per_s'] / 1e3:.1f} k/s ({tf['transforms']} in {tf['load_s']:.1f} s)",
            f"{sh['transforms_per_s'] / tf['transforms_per_s']:.0f}x",
            ">= 3 M/s, >= 50x",
        ],
        [
            "load, per CPU second of this process",
            f"{sh['transforms_per_cpu_s'] / 1e6:.2f} M/CPU-s",
            f"{tf['transforms_per_cpu_s'] / 1e3:.1f} k/CPU-s",
            f"{sh['transforms_per_cpu_s'] / tf['transforms_per_cpu_s']:.0f}x",
            "(less sensitive to the load)",
        ],
        [
            "memory per stored sample",
            f"{sh['bytes_per_sample']:.1f} B",
            f"{tf['bytes_per_sample']:.1f} B",
            f"{sh['bytes_per_sample'] / tf['bytes_per_sample']:.2f}x",
            "<= 80 B, <= 0.5x",
        ],
        [
            "deskew 100k points",
            f"{sh['deskew_100k_ms']:.2f} ms (best {sh['deskew_100k_ms_best']:.2f})",
            f"{tf['deskew_100k_ms_scaled']:.0f} ms",
            f"{tf['deskew_100k_ms_scaled'] / sh['deskew_100k_ms']:.0f}x faster",
            "<= 1 ms",
        ],
        [
            "lookup at a random time",
            f"{sh['lookup_us']:.2f} µs",
            f"{tf['lookup_us']:.2f} µs",
            f"{sh['lookup_us'] / tf['lookup_us']:.2f}x",
            "<= tf2's",
        ],
    ]
    md = "\n\n".join(
        [
            "# Recordings: a bag's /tf loaded whole, against real tf2",
            f"{meta['date']}, {meta['machine']}, Python {meta['python']}, commit {meta['commit']}. "
            + h.load_line(meta),
            f"Recording: mcap, {args.seconds} s at 100 Hz x 30 frames = {total} transforms "
            f"({bag_bytes / 1e6:.0f} MB). shmtf loads all of it; tf2's anchor loads "
            f"its first {min(args.anchor_seconds, args.seconds)} s ({tf['transforms']} transforms) "
            "and answers over that shorter history. Segment: "
            f"{sh['segment_bytes'] / 1e6:.0f} MB held of {sh['segment_size'] / 1e6:.0f} MB of "
            f"address space; {sh['overwritten']} overwritten, refused: {sh['refused'] or 'none'}.",
            h.md_table(["figure", "shmtf", "tf2 (anchor)", "ratio", "target"], rows),
            f"Where shmtf's load goes: {sh['passes']} pass(es) over the bag (rosbags read + C "
            f"parse and tf2's insert rules into per-frame histories) {sh['read_s']:.2f} s, "
            f"creating and writing the segment {sh['write_s']:.2f} s; one rosbags read of the "
            f"bag alone (through shmtf.bag's record iterator) takes {sh['rosbags_read_s']:.2f} s. "
            "The process's peak RSS during the load (its histories in process memory, then the "
            f"segment's pages as they are written) was {sh['peak_rss_bytes'] / 1e6:.0f} MB, from "
            f"{sh['rss_before_load_bytes'] / 1e6:.0f} MB before it. "
            "Wall times are from a shared machine (load average above).",
        ]
    )
    name = "bag" if args.seconds >= 3600 else f"bag-{args.seconds}s"
    h.publish(name, data, md)
    return 0


if __name__ == "__main__":
    sys.exit(main())
