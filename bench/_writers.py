"""Writer processes for the lookup benchmark.

Each writer runs in its own process (``multiprocessing`` with the ``spawn`` start method),
publishes the whole chain of :mod:`_chain` into shared memory, reports ready on a pipe, and
then keeps the segment alive until the parent sets the stop event. It publishes nothing
while the reader measures: this benchmark times lookups, not lookups under write load.
"""

from __future__ import annotations

import time
import traceback
from typing import TYPE_CHECKING

import _chain as chain
import numpy as np

if TYPE_CHECKING:
    from multiprocessing.connection import Connection
    from multiprocessing.synchronize import Event

TT_CAPACITY = 1024
"""Ring capacity per edge for transform-tree: the shmtf ``ring_capacity``."""


def _samples() -> list[tuple[int, int, np.ndarray, np.ndarray]]:
    """All samples of all edges as ``(stamp, k, translation, rotation_xyzw)``, by stamp.

    Interleaved by time across edges, as a real broadcaster publishes them.
    """
    out: list[tuple[int, int, np.ndarray, np.ndarray]] = []
    for k in range(1, len(chain.FRAMES)):
        st = chain.edge_stamps(k)
        tr, rot = chain.edge_poses(k, st)
        out.extend((int(st[i]), k, tr[i], rot[i]) for i in range(st.size))
    out.sort(key=lambda s: s[0])
    return out


def shmtf_writer(name: str, conn: Connection, stop: Event) -> None:
    """Fill a shmtf segment named ``name`` with the chain, then hold it until ``stop``."""
    store = None
    try:
        from shmtf.writer import TransformStore

        store = TransformStore.create(
            name=name,
            max_frames=64,
            ring_capacity=1024,
            name_capacity=128,
            cache_time_ns=chain.CACHE_TIME_NS,
        )
        t0 = time.perf_counter_ns()
        samples = _samples()
        for stamp, k, tr, rot in samples:
            store.set_transform(
                chain.FRAMES[k - 1],
                chain.FRAMES[k],
                stamp,
                (float(tr[0]), float(tr[1]), float(tr[2])),
                (float(rot[0]), float(rot[1]), float(rot[2]), float(rot[3])),
                static=False,
                authority="bench",
            )
        fill_ns = time.perf_counter_ns() - t0
        conn.send({"ok": True, "samples": len(samples), "fill_ns": fill_ns})
        stop.wait()
    except BaseException:
        conn.send({"ok": False, "error": traceback.format_exc()})
    finally:
        if store is not None:
            try:
                store.close()
            finally:
                store.unlink()
        conn.close()


def tt_writer(name: str, conn: Connection, stop: Event) -> None:
    """Create a transform-tree shared arena named ``name``, fill it, hold it until ``stop``.

    transform-tree's own conventions: ``open(create=[(parent, child), ...], mode="rw")``
    creates the arena and makes this process its owner; ``Tree.publisher(child, parent)``
    claims an edge; ``Publisher.push(stamp, [qw, qx, qy, qz, tx, ty, tz])`` publishes.
    ``interp="lerpslerp"`` is its tf2-compatible interpolation (lerp + slerp), the one shmtf
    implements; its default, ``"sclerp"``, gives different numbers.
    """
    pubs = {}
    try:
        import tf_tree

        tree = tf_tree.open(
            name=name,
            mode="rw",
            create=list(chain.EDGES),
            capacity=TT_CAPACITY,
            interp="lerpslerp",
        )
        pubs = {child: tree.publisher(child, parent) for parent, child in chain.EDGES}
        t0 = time.perf_counter_ns()
        samples = _samples()
        for stamp, k, tr, rot in samples:
            pubs[chain.FRAMES[k]].push(
                stamp,
                [
                    float(rot[3]),
                    float(rot[0]),
                    float(rot[1]),
                    float(rot[2]),
                    float(tr[0]),
                    float(tr[1]),
                    float(tr[2]),
                ],
            )
        fill_ns = time.perf_counter_ns() - t0
        conn.send(
            {
                "ok": True,
                "samples": len(samples),
                "fill_ns": fill_ns,
                "shared": tree.is_shared(),
                "has_shared_memory": tf_tree.has_shared_memory(),
            }
        )
        stop.wait()
    except BaseException:
        conn.send({"ok": False, "error": traceback.format_exc()})
    finally:
        for p in pubs.values():
            p.release()
        conn.close()
