"""The benchmark chain: frames, sample stamps, poses, and a NumPy reference lookup.

Both writers (shmtf and transform-tree) publish exactly these samples, and every reader's
answer is checked against :func:`reference_lookup` before it is timed.

The chain is ``map -> odom -> base_link -> torso -> shoulder -> wrist -> camera``: six
dynamic edges, each sampled at 100 Hz. Edge ``k`` (1-based, child ``FRAMES[k]``) is
sampled at ``T0 + k * PHASE_NS + i * PERIOD_NS``, so no two edges share a stamp and an
interpolated lookup brackets a different pair of samples on each edge.

Quaternions are (x, y, z, w) everywhere in this module, as in ROS.
"""

from __future__ import annotations

import numpy as np

FRAMES: tuple[str, ...] = ("map", "odom", "base_link", "torso", "shoulder", "wrist", "camera")
"""Root first; ``FRAMES[k]`` is the child of ``FRAMES[k - 1]``."""

EDGES: tuple[tuple[str, str], ...] = tuple(
    (FRAMES[k - 1], FRAMES[k]) for k in range(1, len(FRAMES))
)
"""(parent, child) pairs, root first."""

T0 = 1_700_000_000_000_000_000
"""First stamp, in nanoseconds (a 2023 wall-clock epoch, so stamps are realistically large)."""

PERIOD_NS = 10_000_000  # 100 Hz
PHASE_NS = 1_300_000  # per-edge offset, so edges never share a stamp
CACHE_TIME_NS = 10_000_000_000  # tf2's default cache length
WRITE_SECONDS = 12.0
"""How much history the writers publish: more than the cache time, so the rings have
wrapped and pruned, as in a long-running system."""

N_SAMPLES = round(WRITE_SECONDS * 1e9 / PERIOD_NS)


def edge_stamps(k: int) -> np.ndarray:
    """Stamps (int64 ns) published on edge ``k`` (1-based), ascending."""
    return T0 + k * PHASE_NS + np.arange(N_SAMPLES, dtype=np.int64) * PERIOD_NS


def edge_poses(k: int, stamps: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Smooth poses of ``FRAMES[k]`` in ``FRAMES[k - 1]`` at ``stamps``.

    Args:
        k: Edge index, 1-based.
        stamps: int64 nanoseconds.

    Returns:
        ``(translation (N, 3), rotation (N, 4) xyzw)``; the rotation takes points from the
        child frame into the parent frame. Small rotations (under 0.5 rad) and translations
        (under a metre) that change slowly (0.5 Hz), as on a moving robot.
    """
    t = (np.asarray(stamps, dtype=np.int64) - T0).astype(np.float64) * 1e-9
    w = 2.0 * np.pi * 0.5
    ph = 0.7 * k
    trans = np.stack(
        [
            0.1 * k + 0.05 * np.sin(w * t + ph),
            0.03 * np.cos(w * t + ph),
            0.02 * k + 0.01 * np.sin(2.0 * w * t + ph),
        ],
        axis=1,
    )
    axis = np.array([1.0, 0.3 * k, 0.5])
    axis /= np.linalg.norm(axis)
    angle = 0.2 * np.sin(w * t + ph) + 0.05 * k
    rot = np.empty((t.size, 4))
    rot[:, :3] = axis[None, :] * np.sin(angle / 2.0)[:, None]
    rot[:, 3] = np.cos(angle / 2.0)
    return trans, rot


def newest_common_stamp(depth: int) -> int:
    """tf2's "latest common time" for ``lookup(FRAMES[0], FRAMES[depth], 0)``."""
    return int(min(edge_stamps(k)[-1] for k in range(1, depth + 1)))


def query_window() -> tuple[int, int]:
    """A stamp interval every edge can answer in both stores, with margins.

    shmtf keeps ``CACHE_TIME_NS`` behind each edge's newest sample; transform-tree keeps its
    ring capacity (1024 samples, a little more). The window is the shmtf one shrunk by
    50 ms at each end.
    """
    newest = newest_common_stamp(len(EDGES))
    oldest = max(int(edge_stamps(k)[-1]) - CACHE_TIME_NS for k in range(1, len(FRAMES)))
    return oldest + 50_000_000, newest - 50_000_000


# --- reference math (NumPy, independent of both libraries) -------------------------------


def _qmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product of (N, 4) xyzw quaternions."""
    ax, ay, az, aw = a.T
    bx, by, bz, bw = b.T
    return np.stack(
        [
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz,
        ],
        axis=1,
    )


def _qrot(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate (N, 3) vectors by (N, 4) xyzw unit quaternions."""
    u = q[:, :3]
    w = q[:, 3:4]
    t = 2.0 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


def _slerp(q0: np.ndarray, q1: np.ndarray, r: np.ndarray) -> np.ndarray:
    """Shortest-arc slerp between (N, 4) quaternions, ratio (N,)."""
    dot = np.sum(q0 * q1, axis=1)
    q1 = np.where(dot[:, None] < 0.0, -q1, q1)
    dot = np.abs(dot)
    theta = np.arccos(np.clip(dot, -1.0, 1.0))
    s = np.sin(theta)
    small = s < 1e-12
    safe = np.where(small, 1.0, s)
    w0 = np.where(small, 1.0 - r, np.sin((1.0 - r) * theta) / safe)
    w1 = np.where(small, r, np.sin(r * theta) / safe)
    out = w0[:, None] * q0 + w1[:, None] * q1
    unit: np.ndarray = out / np.linalg.norm(out, axis=1, keepdims=True)
    return unit


def _edge_at(k: int, stamps: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Edge ``k`` interpolated as tf2 does: lerp translation, slerp rotation."""
    st = edge_stamps(k)
    tr, rot = edge_poses(k, st)
    stamps = np.asarray(stamps, dtype=np.int64)
    i = np.searchsorted(st, stamps, side="right") - 1
    i = np.clip(i, 0, st.size - 2)
    j = i + 1
    r = (stamps - st[i]).astype(np.float64) / (st[j] - st[i]).astype(np.float64)
    t = tr[i] + (tr[j] - tr[i]) * r[:, None]
    q = _slerp(rot[i], rot[j], r)
    return t, q


def reference_lookup(depth: int, stamps: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``lookup(FRAMES[0], FRAMES[depth], stamps)`` by brute force.

    Returns:
        ``(translation (N, 3), rotation (N, 4) xyzw)`` of the transform that takes points
        from ``FRAMES[depth]`` into ``FRAMES[0]``.
    """
    stamps = np.atleast_1d(np.asarray(stamps, dtype=np.int64))
    t = np.zeros((stamps.size, 3))
    q = np.tile(np.array([0.0, 0.0, 0.0, 1.0]), (stamps.size, 1))
    for k in range(1, depth + 1):
        tk, qk = _edge_at(k, stamps)
        t = t + _qrot(q, tk)
        q = _qmul(q, qk)
    return t, q


def matrices(trans: np.ndarray, rot: np.ndarray) -> np.ndarray:
    """(N, 4, 4) homogeneous matrices from (N, 3) translations and (N, 4) xyzw rotations."""
    x, y, z, w = np.asarray(rot, dtype=np.float64).T
    m = np.zeros((x.size, 4, 4))
    m[:, 0, 0] = 1 - 2 * (y * y + z * z)
    m[:, 0, 1] = 2 * (x * y - z * w)
    m[:, 0, 2] = 2 * (x * z + y * w)
    m[:, 1, 0] = 2 * (x * y + z * w)
    m[:, 1, 1] = 1 - 2 * (x * x + z * z)
    m[:, 1, 2] = 2 * (y * z - x * w)
    m[:, 2, 0] = 2 * (x * z - y * w)
    m[:, 2, 1] = 2 * (y * z + x * w)
    m[:, 2, 2] = 1 - 2 * (x * x + y * y)
    m[:, :3, 3] = trans
    m[:, 3, 3] = 1.0
    return m
