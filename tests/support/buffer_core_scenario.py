"""One scenario of tf2_py BufferCore calls, run on real tf2 or on shmtf; prints JSON.

The expected values of tests/reader/test_buffer_core_api.py come from real tf2 0.36.4 (Jazzy):

    source /work/oracle/env.sh     # a tf2_py build (see tools/tf2check)
    python tests/buffer_core_scenario.py fixpoints > tests/tf2_buffer_core_fixpoints.json
    python tests/buffer_core_scenario.py tf2 > tests/tf2_buffer_core_expected.json

``fixpoints`` picks, near each yaw the scenario uses, a quaternion that tf2's matrix round
trip maps to itself, so that the answers do not depend on the storage of rotations. The
test runs the same calls on a shmtf Buffer (``run(buffer, ...)``).

Floats are printed with repr; errors as ``[class name, message]``.
"""

from __future__ import annotations

import json
import math
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
FIXPOINTS = HERE / "tf2_buffer_core_fixpoints.json"
EXPECTED = HERE / "tf2_buffer_core_expected.json"
SUFFIXES = {0: "@0", 1_700_000_000: "@1700000000"}  # small and epoch-scale stamps


def yaw_of(k: int) -> float:
    t = k / 10.0
    return round(0.3 * t + 0.02 * t * t, 12)


def yaws() -> list[float]:
    return sorted({yaw_of(k) for k in range(31)} | {0.0, 0.7, -0.4})


def message(
    parent: str, child: str, ns: int, t: tuple[float, float, float], zw: list[float]
) -> Any:
    from geometry_msgs.msg import TransformStamped

    m = TransformStamped()
    m.header.frame_id, m.child_frame_id = parent, child
    m.header.stamp.sec, m.header.stamp.nanosec = divmod(ns, 10**9)
    m.transform.translation.x, m.transform.translation.y, m.transform.translation.z = t
    m.transform.rotation.z, m.transform.rotation.w = zw
    return m


def dynamic_edges(fix: dict[str, list[float]]) -> list[Any]:
    """map -> odom at 10 Hz over 3 s, moving and turning (twice, at small and epoch stamps)."""
    out = []
    for base_s, sfx in SUFFIXES.items():
        for k in range(31):
            t = k / 10.0
            ns = base_s * 10**9 + k * 100_000_000 + 1_000_000_000
            pos = (1.5 * t, 0.2 * t * t, 0.05 * t)
            out.append(message("map", "odom" + sfx, ns, pos, fix[repr(yaw_of(k))]))
    return out


def static_edges(fix: dict[str, list[float]]) -> list[Any]:
    out = []
    for base_s, sfx in SUFFIXES.items():
        b0 = base_s * 10**9
        out.append(message("odom" + sfx, "base" + sfx, b0, (0.4, -0.1, 0.2), fix["0.7"]))
        out.append(message("base" + sfx, "camera" + sfx, b0, (0.1, 0.05, 0.3), fix["-0.4"]))
    out.append(message("island", "rock", 0, (1.0, 0.0, 0.0), fix["0.0"]))
    return out


def _record(out: dict[str, Any], name: str, fn: Callable[[], Any]) -> None:
    try:
        r = fn()
    except Exception as exc:
        out[name] = [type(exc).__name__, str(exc)]
        return
    if hasattr(r, "nanoseconds"):
        out[name] = ["Time", r.nanoseconds]
    elif hasattr(r, "transform"):
        tr, rot, st = r.transform.translation, r.transform.rotation, r.header.stamp
        vals = (tr.x, tr.y, tr.z, rot.x, rot.y, rot.z, rot.w)
        out[name] = [
            [repr(v) for v in vals],
            [st.sec, st.nanosec],
            r.header.frame_id,
            r.child_frame_id,
        ]
    elif isinstance(r, tuple) and len(r) == 2 and isinstance(r[1], str):
        out[name] = [bool(r[0]), r[1]]
    else:
        out[name] = [[repr(v) for v in r[0]], [repr(v) for v in r[1]]]


def _per_base(b: Any, out: dict[str, Any], b0: int, sfx: str) -> None:
    """The calls at one stamp base (small or epoch-scale), frames suffixed with ``sfx``."""
    from rclpy.duration import Duration
    from rclpy.time import Time

    def f(name: str) -> str:
        return name if name == "map" else name + sfx

    def velocity(tracking: str, observation: str, t: int, iv: int) -> Callable[[], Any]:
        return lambda: b.lookupVelocityCore(
            tracking, observation, Time(nanoseconds=t), Duration(nanoseconds=iv)
        )

    for tracking, observation, t_ns, iv_ns in [
        ("base", "map", 2_250_000_000, 500_000_000),
        ("camera", "odom", 2_500_000_000, 200_000_000),
        ("camera", "map", 3_900_000_000, 500_000_000),  # clamped to the latest data
        ("map", "camera", 1_333_333_333, 300_000_000),
        ("camera", "map", 777_000_000, 500_000_000),  # before the data
        ("camera", "map", 5_000_000_000, 500_000_000),  # after the data
    ]:
        _record(
            out,
            f"velocity {tracking} {observation} {t_ns} {iv_ns}{sfx}",
            velocity(f(tracking), f(observation), b0 + t_ns, iv_ns),
        )
    _record(
        out,
        f"velocity full 1{sfx}",
        lambda: b.lookupVelocityFullCore(
            f("camera"),
            "map",
            f("base"),
            (0.1, 0.2, 0.3),
            f("camera"),
            Time(nanoseconds=b0 + 2_500_000_000),
            Duration(nanoseconds=400_000_000),
        ),
    )
    _record(
        out,
        f"velocity full 2{sfx}",
        lambda: b.lookupVelocityFullCore(
            f("base"),
            "map",
            f("camera"),
            (-0.3, 0.0, 1.0),
            f("odom"),
            Time(nanoseconds=b0 + 1_900_000_000),
            Duration(nanoseconds=100_000_000),
        ),
    )
    _record(out, f"latest common time{sfx}", lambda: b.get_latest_common_time("map", f("camera")))
    _record(
        out,
        f"lookup_transform_core{sfx}",
        lambda: b.lookup_transform_core("map", f("camera"), Time(nanoseconds=b0 + 2_345_678_901)),
    )
    _record(
        out,
        f"lookup_transform_full_core{sfx}",
        lambda: b.lookup_transform_full_core(
            f("camera"),
            Time(nanoseconds=b0 + 1_500_000_000),
            f("camera"),
            Time(nanoseconds=b0 + 3_000_000_000),
            "map",
        ),
    )


def queries(b: Any) -> dict[str, Any]:
    """The calls, on a buffer holding dynamic_edges and static_edges."""
    from rclpy.duration import Duration
    from rclpy.time import Time

    out: dict[str, Any] = {}
    for base_s, sfx in SUFFIXES.items():
        _per_base(b, out, base_s * 10**9, sfx)
    two = Time(nanoseconds=2 * 10**9)
    for name, fn in [
        ("latest common time unknown", lambda: b.get_latest_common_time("map", "nowhere")),
        ("latest common time empty", lambda: b.get_latest_common_time("", "map")),
        ("latest common time slash", lambda: b.get_latest_common_time("map", "/odom@0")),
        ("latest common time disconnected", lambda: b.get_latest_common_time("rock", "camera@0")),
        ("latest common time same dynamic", lambda: b.get_latest_common_time("odom@0", "odom@0")),
        (
            "latest common time same static",
            lambda: b.get_latest_common_time("camera@0", "camera@0"),
        ),
        (
            "velocity unknown",
            lambda: b.lookupVelocityCore("nowhere", "map", two, Duration(nanoseconds=10**8)),
        ),
        (
            "velocity disconnected",
            lambda: b.lookupVelocityCore("rock", "map", two, Duration(nanoseconds=10**8)),
        ),
        (
            "can_transform_core future",
            lambda: b.can_transform_core("map", "camera@0", Time(nanoseconds=10 * 10**9)),
        ),
        ("can_transform_core unknown", lambda: b.can_transform_core("map", "nowhere", Time())),
        ("can_transform_core ok", lambda: b.can_transform_core("map", "camera@0", two)),
        (
            "can_transform_full_core disconnected",
            lambda: b.can_transform_full_core("camera@0", two, "rock", two, "map"),
        ),
    ]:
        _record(out, name, fn)
    b.clear()
    for name, fn in [
        ("after clear dynamic", lambda: b.lookup_transform_core("map", "odom@0", two)),
        ("after clear static", lambda: b.lookup_transform_core("island", "rock", two)),
        ("after clear latest common time", lambda: b.get_latest_common_time("map", "camera@0")),
    ]:
        _record(out, name, fn)
    return out


def run(b: Any, fix: dict[str, list[float]]) -> dict[str, Any]:
    for m in dynamic_edges(fix):
        b.set_transform(m, "scenario")
    for m in static_edges(fix):
        b.set_transform_static(m, "scenario")
    return queries(b)


def fixpoints() -> dict[str, list[float]]:
    """Near each yaw, a quaternion (0, 0, z, w) that real tf2 stores unchanged."""
    import tf2_py
    from rclpy.time import Time

    core = tf2_py.BufferCore()
    out = {}
    for yaw in yaws():
        for j in range(200):
            zw = [math.sin((yaw + j * 1e-7) / 2), math.cos((yaw + j * 1e-7) / 2)]
            core.set_transform_static(message("p", "c", 0, (0.0, 0.0, 0.0), zw), "x")
            r = core.lookup_transform_core("p", "c", Time()).transform.rotation
            if [r.z, r.w] == zw:
                out[repr(yaw)] = zw
                break
        else:
            raise SystemExit(f"no fixed point near yaw {yaw}")
    return out


if __name__ == "__main__":
    if sys.argv[1] == "fixpoints":
        print(json.dumps(fixpoints(), indent=1, sort_keys=True))
    else:
        import tf2_py

        print(
            json.dumps(
                run(tf2_py.BufferCore(), json.loads(FIXPOINTS.read_text())),
                indent=1,
                sort_keys=True,
            )
        )
