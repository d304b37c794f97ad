"""shmtf.tf2_sensor_msgs: PointCloud2 of any layout, bare point arrays, and de-skewing.

Expected coordinates are tf2_sensor_msgs' arithmetic done in numpy here: each of x, y, z
widened to double, ``R p + t`` with the quaternion's matrix (factor 2/|q|²), rounded back
to the field's type. Bytes that are not x, y or z must come out as they went in.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Transform, TransformStamped
from sensor_msgs.msg import PointCloud2, PointField
from std_msgs.msg import Header
from support.store import S, open_store_and_buffer

import shmtf.tf2_sensor_msgs as sm
from shmtf.errors import ExtrapolationException, InvalidArgumentException, TransformException

H = math.sqrt(0.5)
F32, F64 = PointField.FLOAT32, PointField.FLOAT64
RNG = np.random.default_rng(7)


def matrix(q):
    x, y, z, w = q
    n = x * x + y * y + z * z + w * w
    s = 2.0 / n
    return np.array(
        [
            [1 - s * (y * y + z * z), s * (x * y - w * z), s * (x * z + w * y)],
            [s * (x * y + w * z), 1 - s * (x * x + z * z), s * (y * z - w * x)],
            [s * (x * z - w * y), s * (y * z + w * x), 1 - s * (x * x + y * y)],
        ]
    )


def expected(xyz64, t, q, dtype):
    """tf2_sensor_msgs' result for double coordinates (N, 3), rounded to ``dtype``."""
    return (xyz64 @ matrix(q).T + np.asarray(t)).astype(dtype)


def make_cloud(dtype, fields, values, *, height=1, row_pad=0, bigendian=False, fill=0xA5):
    """A PointCloud2 holding structured ``values`` (height*width,), rows padded by ``row_pad``."""
    n = values.shape[0]
    width = n // height
    step = dtype.itemsize
    row = width * step + row_pad
    raw = bytearray([fill]) * (row * height)
    packed = values.astype(dtype.newbyteorder(">" if bigendian else "<")).tobytes()
    for r in range(height):
        raw[r * row : r * row + width * step] = packed[r * width * step : (r + 1) * width * step]
    return PointCloud2(
        header=Header(frame_id="lidar", stamp=Time(sec=3, nanosec=9)),
        height=height,
        width=width,
        fields=fields,
        is_bigendian=bigendian,
        point_step=step,
        row_step=row,
        data=bytes(raw),
        is_dense=True,
    )


def field(name, offset, datatype):
    return PointField(name=name, offset=offset, datatype=datatype, count=1)


def xyz32_cloud(points):
    dt = np.dtype({"names": list("xyz"), "formats": ["<f4"] * 3, "offsets": [0, 4, 8]})
    arr = np.zeros(len(points), dt)
    arr["x"], arr["y"], arr["z"] = points.T
    return make_cloud(dt, [field(n, 4 * i, F32) for i, n in enumerate("xyz")], arr)


def stamped(t, q, frame="base"):
    ts = TransformStamped()
    ts.header.frame_id = frame
    ts.transform.translation.x, ts.transform.translation.y, ts.transform.translation.z = t
    r = ts.transform.rotation
    r.x, r.y, r.z, r.w = q
    return ts


def read(cloud, name, dtype_char):
    """Field ``name`` of every point (row-major), honouring row_step and byte order."""
    f = next(f for f in cloud.fields if f.name == name)
    order = ">" if cloud.is_bigendian else "<"
    buf = bytes(cloud.data)
    return np.array(
        [
            np.frombuffer(
                buf, f"{order}{dtype_char}", 1, r * cloud.row_step + c * cloud.point_step + f.offset
            )[0]
            for r in range(cloud.height)
            for c in range(cloud.width)
        ]
    )


Q = (0.1, -0.3, 0.5, 0.8)
T = (1.5, -2.0, 0.25)


def test_float32_xyz_cloud_matches_tf2_arithmetic():
    pts = (RNG.standard_normal((500, 3)) * 40).astype(np.float32)
    out = sm.do_transform_cloud(xyz32_cloud(pts), stamped(T, Q))
    got = np.stack([read(out, n, "f4") for n in "xyz"], axis=1)
    assert np.array_equal(got, expected(pts.astype(np.float64), T, Q, np.float32))


def test_transform_stamped_sets_frame_and_keeps_cloud_stamp():
    cloud = xyz32_cloud(np.zeros((2, 3), np.float32))
    out = sm.do_transform_cloud(cloud, stamped(T, Q, frame="odom"))
    assert out.header.frame_id == "odom"
    assert (out.header.stamp.sec, out.header.stamp.nanosec) == (3, 9)


def test_bare_transform_keeps_cloud_frame():
    cloud = xyz32_cloud(np.ones((2, 3), np.float32))
    out = sm.do_transform_cloud(cloud, stamped(T, Q).transform)
    assert out.header.frame_id == "lidar"


def test_float64_unaligned_fields_and_extra_fields_pass_through():
    dt = np.dtype(
        {
            "names": ["flag", "x", "y", "z", "intensity", "ring"],
            "formats": ["u1", "<f8", "<f8", "<f8", "<f4", "<u2"],
            "offsets": [0, 1, 9, 17, 25, 29],
            "itemsize": 37,  # three padding bytes at the end of each point
        }
    )
    n = 300
    arr = np.zeros(n, dt)
    arr["flag"] = 3
    arr["x"], arr["y"], arr["z"] = RNG.standard_normal((3, n)) * 1e3
    arr["intensity"] = RNG.random(n).astype(np.float32)
    arr["ring"] = np.arange(n) % 32
    fields = [
        field("flag", 0, PointField.UINT8),
        field("x", 1, F64),
        field("y", 9, F64),
        field("z", 17, F64),
        field("intensity", 25, F32),
        field("ring", 29, PointField.UINT16),
    ]
    cloud = make_cloud(dt, fields, arr)
    before = bytes(cloud.data)
    out = sm.do_transform_cloud(cloud, stamped(T, Q))
    got = np.stack([read(out, c, "f8") for c in "xyz"], axis=1)
    want = expected(np.stack([arr["x"], arr["y"], arr["z"]], axis=1), T, Q, np.float64)
    np.testing.assert_allclose(got, want, rtol=1e-15, atol=1e-12)
    # every byte outside x, y, z is unchanged (flag, intensity, ring, the padding)
    mask = np.ones(len(before), bool)
    for p in range(n):
        mask[p * 37 + 1 : p * 37 + 25] = False
    assert np.array_equal(
        np.frombuffer(bytes(out.data), np.uint8)[mask], np.frombuffer(before, np.uint8)[mask]
    )
    assert bytes(cloud.data) == before  # the input is not modified
    assert (out.point_step, out.row_step, out.is_dense) == (37, cloud.row_step, True)


def test_mixed_float32_and_float64_coordinates():
    dt = np.dtype({"names": list("xyz"), "formats": ["<f4", "<f8", "<f4"], "offsets": [0, 4, 12]})
    arr = np.zeros(50, dt)
    arr["x"], arr["y"], arr["z"] = RNG.standard_normal((3, 50))
    cloud = make_cloud(dt, [field("x", 0, F32), field("y", 4, F64), field("z", 12, F32)], arr)
    out = sm.do_transform_cloud(cloud, stamped(T, Q))
    src = np.stack([arr["x"].astype(np.float64), arr["y"], arr["z"].astype(np.float64)], axis=1)
    full = src @ matrix(Q).T + np.asarray(T)
    assert np.array_equal(read(out, "x", "f4"), full[:, 0].astype(np.float32))
    np.testing.assert_allclose(read(out, "y", "f8"), full[:, 1], rtol=1e-15, atol=1e-14)
    assert np.array_equal(read(out, "z", "f4"), full[:, 2].astype(np.float32))


def test_organised_cloud_with_row_padding_keeps_its_layout():
    dt = np.dtype(
        {"names": list("xyz"), "formats": ["<f4"] * 3, "offsets": [0, 4, 8], "itemsize": 16}
    )
    arr = np.zeros(4 * 6, dt)
    arr["x"], arr["y"], arr["z"] = RNG.standard_normal((3, 24))
    cloud = make_cloud(
        dt, [field(n, 4 * i, F32) for i, n in enumerate("xyz")], arr, height=4, row_pad=8
    )
    out = sm.do_transform_cloud(cloud, stamped(T, Q))
    assert (out.height, out.width, out.row_step) == (4, 6, 6 * 16 + 8)
    pts = np.stack([arr[c].astype(np.float64) for c in "xyz"], axis=1)
    got = np.stack([read(out, c, "f4") for c in "xyz"], axis=1)
    assert np.array_equal(got, expected(pts, T, Q, np.float32))
    for r in range(4):  # the row padding is untouched
        end = r * out.row_step + 6 * 16
        assert bytes(out.data[end : end + 8]) == b"\xa5" * 8


def test_big_endian_cloud_is_read_and_written_big_endian():
    dt = np.dtype({"names": list("xyz"), "formats": ["f8"] * 3, "offsets": [0, 8, 16]})
    arr = np.zeros(20, dt)
    arr["x"], arr["y"], arr["z"] = RNG.standard_normal((3, 20))
    cloud = make_cloud(dt, [field(n, 8 * i, F64) for i, n in enumerate("xyz")], arr, bigendian=True)
    out = sm.do_transform_cloud(cloud, stamped(T, Q))
    assert out.is_bigendian
    got = np.stack([read(out, c, "f8") for c in "xyz"], axis=1)
    want = expected(np.stack([arr[c] for c in "xyz"], axis=1), T, Q, np.float64)
    np.testing.assert_allclose(got, want, rtol=1e-15, atol=1e-14)
    x0 = np.frombuffer(bytes(out.data[:8]), ">f8")[0]  # the bytes themselves are big-endian
    assert x0 == got[0, 0] and np.frombuffer(bytes(out.data[:8]), "<f8")[0] != x0


def test_cloud_without_z_is_refused_as_invalid_argument():
    dt = np.dtype({"names": ["x", "y"], "formats": ["<f4"] * 2, "offsets": [0, 4]})
    cloud = make_cloud(dt, [field("x", 0, F32), field("y", 4, F32)], np.zeros(3, dt))
    with pytest.raises(InvalidArgumentException, match="x, y, and z"):
        sm.do_transform_cloud(cloud, stamped(T, Q))


def test_integer_coordinates_are_refused():
    dt = np.dtype({"names": list("xyz"), "formats": ["<i4"] * 3, "offsets": [0, 4, 8]})
    fields = [field(n, 4 * i, PointField.INT32) for i, n in enumerate("xyz")]
    with pytest.raises(InvalidArgumentException, match="FLOAT32 or FLOAT64"):
        sm.do_transform_cloud(make_cloud(dt, fields, np.zeros(2, dt)), stamped(T, Q))


def test_data_shorter_than_its_layout_is_refused_not_overrun():
    cloud = xyz32_cloud(np.zeros((10, 3), np.float32))
    cloud.width = 11
    cloud.row_step = 11 * 12
    with pytest.raises(InvalidArgumentException, match="need"):
        sm.do_transform_cloud(cloud, stamped(T, Q))


def test_field_past_point_step_is_refused():
    cloud = xyz32_cloud(np.zeros((4, 3), np.float32))
    cloud.fields[2].offset = 10  # z would end at byte 14 of a 12-byte point
    with pytest.raises(InvalidArgumentException, match="point_step"):
        sm.do_transform_cloud(cloud, stamped(T, Q))


def test_c_kernel_checks_the_layout_itself():
    from shmtf import _msgkernels

    data = bytearray(24)
    ident = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0)
    with pytest.raises(ValueError, match="do not fit"):
        _msgkernels.transform_xyz(data, 1, 3, 36, 12, (0, 4, 8), (4, 4, 4), False, ident)
    with pytest.raises(ValueError, match="outside its point"):
        _msgkernels.transform_xyz(data, 1, 2, 24, 12, (0, 4, 9), (4, 4, 4), False, ident)


def test_empty_cloud_gives_empty_cloud():
    cloud = xyz32_cloud(np.zeros((0, 3), np.float32))
    out = sm.do_transform_cloud(cloud, stamped(T, Q))
    assert (out.width, len(out.data)) == (0, 0)


def test_transform_points_is_r_p_plus_t():
    pts = RNG.standard_normal((100, 3))
    tf = Transform()
    tf.translation.x, tf.translation.y, tf.translation.z = T
    tf.rotation.x, tf.rotation.y, tf.rotation.z, tf.rotation.w = Q
    got = sm.transform_points(pts, tf)
    np.testing.assert_allclose(got, pts @ matrix(Q).T + np.asarray(T), rtol=1e-14, atol=1e-14)


def test_transform_points_turns_by_half_a_turn_about_x():
    tf = Transform()
    tf.translation.z = 100.0
    tf.rotation.x, tf.rotation.w = 1.0, 0.0
    got = sm.transform_points(np.array([[1.0, 2.0, 0.0], [10.0, 20.0, 30.0]]), tf)
    assert np.array_equal(got, [[1.0, -2.0, 100.0], [10.0, -20.0, 70.0]])


# ------------------------------------------------------------------ through a Buffer


def moving_tree(store):
    """odom -> base moves 1 m/s along x from t = 1 s to 3 s; base -> lidar is static, up 1 m."""
    for sec in (1, 2, 3):
        store.set_transform(
            "odom", "base", sec * S, (float(sec), 0, 0), (0, 0, 0, 1), authority="t"
        )
    store.set_transform("base", "lidar", 0, (0, 0, 1), (0, 0, H, H), static=True, authority="t")


def test_buffer_transform_maps_a_cloud_at_its_stamp():
    with open_store_and_buffer() as (store, buf):
        moving_tree(store)
        pts = (RNG.standard_normal((64, 3))).astype(np.float32)
        cloud = xyz32_cloud(pts)
        cloud.header.stamp = Time(sec=1, nanosec=500_000_000)
        out = buf.transform(cloud, "odom")
        assert out.header.frame_id == "odom"
        assert (out.header.stamp.sec, out.header.stamp.nanosec) == (1, 500_000_000)
        got = np.stack([read(out, c, "f4") for c in "xyz"], axis=1)
        t = buf.lookup("odom", "lidar", 1_500_000_000)  # interpolated: x = 1.5, up 1, turned 90°
        assert t.translation == pytest.approx((1.5, 0.0, 1.0), abs=1e-15)
        assert np.array_equal(
            got, expected(pts.astype(np.float64), t.translation, t.rotation, np.float32)
        )


def test_deskew_maps_each_point_at_its_own_stamp():
    with open_store_and_buffer() as (store, buf):
        moving_tree(store)
        n = 200
        pts = RNG.standard_normal((n, 3)).astype(np.float32)
        stamps = np.linspace(1 * S, 3 * S, n).astype(np.int64)
        out = sm.deskew_cloud(buf, xyz32_cloud(pts), "odom", stamps)
        got = np.stack([read(out, c, "f4") for c in "xyz"], axis=1)
        rot = pts.astype(np.float64) @ matrix((0, 0, H, H)).T
        want = (rot + np.stack([stamps / S, np.zeros(n), np.ones(n)], axis=1)).astype(np.float32)
        np.testing.assert_allclose(got, want, rtol=0, atol=2e-6)
        # per point, exactly what one lookup at that stamp gives
        for i in (0, 57, n - 1):
            t = buf.lookup("odom", "lidar", int(stamps[i]))
            one = (t.as_matrix()[:3, :3] @ pts[i].astype(np.float64) + t.translation).astype(
                np.float32
            )
            assert np.array_equal(got[i], one)
        assert out.header.frame_id == "odom"


def test_deskew_past_the_data_raises_extrapolation():
    with open_store_and_buffer() as (store, buf):
        moving_tree(store)
        stamps = np.array([2 * S, 4 * S], dtype=np.int64)
        with pytest.raises(ExtrapolationException):
            sm.deskew_cloud(buf, xyz32_cloud(np.zeros((2, 3), np.float32)), "odom", stamps)


def test_deskew_needs_one_stamp_per_point():
    with open_store_and_buffer() as (store, buf):
        moving_tree(store)
        with pytest.raises(TransformException, match="one stamp per point"):
            sm.deskew_cloud(buf, xyz32_cloud(np.zeros((3, 3), np.float32)), "odom", [S, S])
