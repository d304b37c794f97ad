"""Child of test_conversions_vs_tf2.py: shmtf's conversions against real tf2, in one process.

Run with a real tf2 build importable (tf2_py, tf2_ros, tf2_geometry_msgs, tf2_sensor_msgs,
sensor_msgs_py). Prints one JSON object: per check, how many cases ran and the largest
difference found. Random cases come from a fixed seed.
"""

from __future__ import annotations

import json
import sys
import uuid

import numpy as np

CASES = 300


def main() -> None:
    import tf2_geometry_msgs as real_g
    import tf2_ros
    import tf2_sensor_msgs as real_s
    from builtin_interfaces.msg import Time
    from geometry_msgs.msg import (
        Point32,
        PointStamped,
        PolygonStamped,
        Pose,
        PoseStamped,
        PoseWithCovarianceStamped,
        TransformStamped,
        Vector3Stamped,
    )
    from sensor_msgs.msg import PointField
    from sensor_msgs_py.point_cloud2 import create_cloud, read_points
    from std_msgs.msg import Header

    import shmtf
    import shmtf.tf2_geometry_msgs as our_g
    import shmtf.tf2_sensor_msgs as our_s
    from shmtf.ingest import TransformStore
    from shmtf.registration import TransformRegistration, tf2_ros_registries

    rng = np.random.default_rng(20261215)
    report: dict[str, dict[str, float]] = {}

    def note(name: str, diff: float) -> None:
        r = report.setdefault(name, {"cases": 0, "max_diff": 0.0})
        r["cases"] += 1
        r["max_diff"] = max(r["max_diff"], float(diff))

    def quat(kind: int) -> tuple[float, float, float, float]:
        q = rng.standard_normal(4)
        if kind == 0:
            q /= np.linalg.norm(q)  # unit
        elif kind == 1:
            q *= rng.uniform(0.2, 3.0) / np.linalg.norm(q)  # off-norm: tf2 normalises by 2/|q|²
        elif kind == 2:
            q = np.zeros(4)
            q[rng.integers(4)] = rng.choice([-1.0, 1.0])  # axis half-turns, exact numbers
        return (float(q[0]), float(q[1]), float(q[2]), float(q[3]))

    def transform(kind: int) -> TransformStamped:
        t = TransformStamped()
        t.header.frame_id = "target"
        t.header.stamp = Time(
            sec=int(rng.integers(0, 2**31 - 1)), nanosec=int(rng.integers(0, 10**9))
        )
        t.child_frame_id = "source"
        tx, ty, tz = (rng.standard_normal(3) * 10).tolist()
        t.transform.translation.x, t.transform.translation.y, t.transform.translation.z = tx, ty, tz
        r = t.transform.rotation
        r.x, r.y, r.z, r.w = quat(kind)
        return t

    def copy_t(t: TransformStamped) -> TransformStamped:
        import copy

        return copy.deepcopy(t)  # tf2's do_transform_vector3 zeroes its argument's translation

    def vec(msg: object, *names: str) -> np.ndarray:
        return np.array([getattr(msg, n) for n in names], dtype=np.float64)

    for i in range(CASES):
        t = transform(i % 3)
        p = PointStamped()
        p.point.x, p.point.y, p.point.z = (rng.standard_normal(3) * 50).tolist()
        a, b = real_g.do_transform_point(p, copy_t(t)), our_g.do_transform_point(p, t)
        note(
            "do_transform_point",
            np.max(np.abs(vec(a.point, "x", "y", "z") - vec(b.point, "x", "y", "z"))),
        )
        assert a.header == b.header

        v = Vector3Stamped()
        v.vector.x, v.vector.y, v.vector.z = (rng.standard_normal(3) * 50).tolist()
        a, b = real_g.do_transform_vector3(v, copy_t(t)), our_g.do_transform_vector3(v, t)
        note(
            "do_transform_vector3",
            np.max(np.abs(vec(a.vector, "x", "y", "z") - vec(b.vector, "x", "y", "z"))),
        )

        pose = Pose()
        pose.position.x, pose.position.y, pose.position.z = (rng.standard_normal(3) * 50).tolist()
        o = pose.orientation
        o.x, o.y, o.z, o.w = quat((i // 3) % 3)
        a, b = real_g.do_transform_pose(pose, copy_t(t)), our_g.do_transform_pose(pose, t)
        qa, qb = vec(a.orientation, "x", "y", "z", "w"), vec(b.orientation, "x", "y", "z", "w")
        if abs(qa[3]) < 1e-9:  # w ~ 0: the sign of the read-back quaternion is arbitrary in tf2
            qd = min(np.max(np.abs(qa - qb)), np.max(np.abs(qa + qb)))
        else:
            qd = np.max(np.abs(qa - qb))
        pd = np.max(np.abs(vec(a.position, "x", "y", "z") - vec(b.position, "x", "y", "z")))
        note("do_transform_pose", max(qd, pd))

        ps = PoseStamped(pose=pose)
        a, b = (
            real_g.do_transform_pose_stamped(ps, copy_t(t)),
            our_g.do_transform_pose_stamped(ps, t),
        )
        note(
            "do_transform_pose_stamped",
            np.max(
                np.abs(vec(a.pose.position, "x", "y", "z") - vec(b.pose.position, "x", "y", "z"))
            ),
        )
        assert a.header == b.header

        cov = (rng.standard_normal(36) * 3).tolist()
        ca, cb = real_g.transform_covariance(cov, copy_t(t)), our_g.transform_covariance(cov, t)
        note("transform_covariance", np.max(np.abs(np.asarray(ca) - np.asarray(cb))))

        pc = PoseWithCovarianceStamped()
        pc.pose.pose = pose
        pc.pose.covariance = cov
        a = real_g.do_transform_pose_with_covariance_stamped(pc, copy_t(t))
        b = our_g.do_transform_pose_with_covariance_stamped(pc, t)
        note(
            "do_transform_pose_with_covariance_stamped",
            max(
                np.max(np.abs(np.asarray(a.pose.covariance) - np.asarray(b.pose.covariance))),
                np.max(
                    np.abs(
                        vec(a.pose.pose.position, "x", "y", "z")
                        - vec(b.pose.pose.position, "x", "y", "z")
                    )
                ),
            ),
        )

        poly = PolygonStamped()
        for _ in range(int(rng.integers(0, 6))):
            x, y, z = (rng.standard_normal(3) * 20).astype(np.float32).tolist()
            poly.polygon.points.append(Point32(x=x, y=y, z=z))
        a, b = (
            real_g.do_transform_polygon_stamped(poly, copy_t(t)),
            our_g.do_transform_polygon_stamped(poly, t),
        )
        d = max(
            [0.0]
            + [
                float(np.max(np.abs(vec(pa, "x", "y", "z") - vec(pb, "x", "y", "z"))))
                for pa, pb in zip(a.polygon.points, b.polygon.points, strict=True)
            ]
        )
        note("do_transform_polygon_stamped", d)

        pts = rng.standard_normal((50, 3)) * 30
        note(
            "transform_points",
            np.max(
                np.abs(
                    real_s.transform_points(pts, t.transform)
                    - our_s.transform_points(pts, t.transform)
                )
            ),
        )

    # PointCloud2: float32 xyz, and float64 xyz with other fields (tf2 needs packed points)
    layouts = [
        (
            [
                PointField(name=n, offset=4 * k, datatype=PointField.FLOAT32, count=1)
                for k, n in enumerate("xyz")
            ],
            np.dtype({"names": list("xyz"), "formats": ["<f4"] * 3, "offsets": [0, 4, 8]}),
        ),
        (
            [PointField(name="ring", offset=0, datatype=PointField.UINT16, count=1)]
            + [
                PointField(name=n, offset=2 + 8 * k, datatype=PointField.FLOAT64, count=1)
                for k, n in enumerate("xyz")
            ]
            + [PointField(name="intensity", offset=26, datatype=PointField.FLOAT32, count=1)],
            np.dtype(
                {
                    "names": ["ring", "x", "y", "z", "intensity"],
                    "formats": ["<u2", "<f8", "<f8", "<f8", "<f4"],
                    "offsets": [0, 2, 10, 18, 26],
                }
            ),
        ),
    ]
    for i in range(40):
        fields, dt = layouts[i % 2]
        arr = np.zeros(int(rng.integers(1, 2000)), dt)
        for n in dt.names:
            arr[n] = (rng.standard_normal(arr.shape[0]) * 40).astype(dt[n])
        cloud = create_cloud(Header(frame_id="source"), fields, arr)
        t = transform(i % 3)
        a, b = real_s.do_transform_cloud(cloud, t), our_s.do_transform_cloud(cloud, t)
        ra, rb = read_points(a), read_points(b)
        d = max(
            float(np.max(np.abs(ra[n].astype(np.float64) - rb[n].astype(np.float64))))
            for n in dt.names
        )
        note(f"do_transform_cloud_{'f32' if i % 2 == 0 else 'f64_extra_fields'}", d)
        if i % 2 == 0:
            assert bytes(a.data) == bytes(b.data), "float32 cloud bytes differ"
            report["do_transform_cloud_f32"]["bytes_equal"] = 1.0

    # Buffer.transform() and transform_full(): shmtf.Buffer on a segment, tf2_ros.Buffer fed the
    # same samples. Both modules registered into tf2_ros's one registry, shmtf's last, so tf2's
    # side is spelt out as tf2_ros's transform() does it, with tf2_geometry_msgs' functions.
    assert TransformRegistration().get(PointStamped) is our_g.do_transform_point

    def tf2_transform(obj: object, target: str, fn: object) -> object:
        h = obj.header  # type: ignore[attr-defined]
        return fn(obj, theirs.lookup_transform(target, h.frame_id, h.stamp))  # type: ignore[operator]

    def tf2_transform_full(obj: object, target: str, tt: object, fixed: str) -> object:
        h = obj.header  # type: ignore[attr-defined]
        t = theirs.lookup_transform_full(target, tt, h.frame_id, h.stamp, fixed)
        return real_g.do_transform_point(obj, t)

    name = f"shmtf_oracle_{uuid.uuid4().hex[:12]}"
    store = TransformStore.create(name=name, max_frames=16, ring_capacity=64, cache_time_ns=10**10)
    ours = shmtf.Buffer(name=name, timeout=1.0)
    theirs = tf2_ros.Buffer()
    try:
        chain = [("map", "odom"), ("odom", "base"), ("base", "lidar")]
        for sec in range(1, 6):
            for parent, child in chain:
                ts = TransformStamped()
                ts.header.frame_id, ts.child_frame_id = parent, child
                ts.header.stamp = Time(sec=1_700_000_000 + sec)
                tr = ts.transform.translation
                tr.x, tr.y, tr.z = (rng.standard_normal(3) * 5).tolist()
                q = ts.transform.rotation
                q.x, q.y, q.z, q.w = quat(0)
                theirs.set_transform(ts, "oracle")
                store.set_transform(
                    parent,
                    child,
                    (1_700_000_000 + sec) * 10**9,
                    (tr.x, tr.y, tr.z),
                    (q.x, q.y, q.z, q.w),
                    authority="oracle",
                )
        for _ in range(CASES):
            stamp = Time(
                sec=1_700_000_001 + int(rng.integers(0, 4)), nanosec=int(rng.integers(0, 10**9))
            )
            p = PointStamped()
            p.header.frame_id, p.header.stamp = "lidar", stamp
            p.point.x, p.point.y, p.point.z = (rng.standard_normal(3) * 20).tolist()
            a, b = tf2_transform(p, "map", real_g.do_transform_point), ours.transform(p, "map")
            assert a.header == b.header, (a.header, b.header)
            assert theirs.transform(p, "map") == tf2_transform(p, "map", our_g.do_transform_point)
            note(
                "Buffer.transform(PointStamped)",
                np.max(np.abs(vec(a.point, "x", "y", "z") - vec(b.point, "x", "y", "z"))),
            )
            ps = PoseStamped()
            ps.header = p.header
            o = ps.pose.orientation
            o.x, o.y, o.z, o.w = quat(0)
            a = tf2_transform(ps, "map", real_g.do_transform_pose_stamped)
            b = ours.transform(ps, "map")
            qa, qb = (
                vec(a.pose.orientation, "x", "y", "z", "w"),
                vec(b.pose.orientation, "x", "y", "z", "w"),
            )
            note(
                "Buffer.transform(PoseStamped)",
                max(
                    np.max(np.abs(qa - qb)),
                    np.max(
                        np.abs(
                            vec(a.pose.position, "x", "y", "z")
                            - vec(b.pose.position, "x", "y", "z")
                        )
                    ),
                ),
            )
            target_time = Time(
                sec=1_700_000_001 + int(rng.integers(0, 4)), nanosec=int(rng.integers(0, 10**9))
            )
            a = tf2_transform_full(p, "base", target_time, "map")
            b = ours.transform_full(p, "base", target_time, "map")
            assert a.header == b.header
            note(
                "Buffer.transform_full(PointStamped)",
                np.max(np.abs(vec(a.point, "x", "y", "z") - vec(b.point, "x", "y", "z"))),
            )
        fields, dt = layouts[0]
        arr = np.zeros(1000, dt)
        for n in "xyz":
            arr[n] = rng.standard_normal(1000).astype(np.float32) * 30
        cloud = create_cloud(
            Header(frame_id="lidar", stamp=Time(sec=1_700_000_002, nanosec=5)), fields, arr
        )
        a = tf2_transform(cloud, "map", real_s.do_transform_cloud)
        b = ours.transform(cloud, "map")
        assert a.header == b.header
        note(
            "Buffer.transform(PointCloud2)",
            max(float(np.max(np.abs(read_points(a)[n] - read_points(b)[n]))) for n in "xyz"),
        )
        # the errors tf2 raises for a bad lookup are raised by shmtf as its own TransformExceptions
        p.header.stamp = Time(sec=1_800_000_000)
        for buf, exc in ((theirs, tf2_ros.TransformException), (ours, shmtf.TransformException)):
            try:
                buf.transform(p, "map")
            except exc as e:
                report.setdefault("extrapolation_class", {})[type(buf).__module__] = type(
                    e
                ).__name__
    finally:
        ours.close()
        store.close()
        store.unlink()

    # the registries are tf2_ros's: a type registered through tf2_ros is found by shmtf, and
    # shmtf's registrations are visible to tf2_ros
    assert tf2_ros_registries() is not None, "tf2_ros not used as the registry"

    class Custom:
        pass

    def cb(obj: object, t: object) -> str:
        return "custom"

    tf2_ros.TransformRegistration().add(Custom, cb)
    assert TransformRegistration().get(Custom) is cb
    assert tf2_ros.TransformRegistration().get(PointStamped) in (
        real_g.do_transform_point,
        our_g.do_transform_point,
    )
    report["registry_shared"] = {"cases": 1, "max_diff": 0.0}
    print(json.dumps(report))


if __name__ == "__main__":
    sys.exit(main())
