"""Messages built without their ``__init__`` (shmtf/core/msgblank.h) are like constructed ones.

Three builders make ROS messages by allocating them and setting their slots: ``shmtf._core``
(lookup_transform's TransformStamped), ``shmtf._msgkernels`` (transform()'s PointStamped) and
``shmtf._msgfast`` (the other conversions). They share one implementation, so every message
of each, nested ones included, has the ``_check_fields`` a default-constructed message has,
which rosidl takes from ROS_PYTHON_CHECK_FIELDS: checked here with it unset and set to 1, each
in a fresh interpreter (rosidl reads it when the message module is imported).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

pytest.importorskip("geometry_msgs.msg")

_SCRIPT = r"""
import json
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Point, PointStamped, Quaternion, Transform, TransformStamped, Vector3
from std_msgs.msg import Header

import shmtf.tf2_geometry_msgs  # registers PointStamped's classes with _msgkernels
from shmtf import _core, _msgfast, _msgkernels, messages

t = _core.Transform((1.0, 2.0, 3.0), (0.0, 0.0, 0.0, 1.0), 5_000_000_001, "map", "base")
ts = messages.to_transform_stamped(t)
ps = _msgkernels.point_stamped(t, 1.0, 0.0, 0.0)
built = {
    "_core TransformStamped": ts,
    "_core Header": ts.header,
    "_core Time": ts.header.stamp,
    "_core Transform": ts.transform,
    "_core Vector3": ts.transform.translation,
    "_core Quaternion": ts.transform.rotation,
    "_msgkernels PointStamped": ps,
    "_msgkernels Header": ps.header,
    "_msgkernels Time": ps.header.stamp,
    "_msgkernels Point": ps.point,
    "_msgfast Vector3": _msgfast.vector3(Vector3, 1.0, 2.0, 3.0),
    "_msgfast Quaternion": _msgfast.quaternion(Quaternion, 0.0, 0.0, 0.0, 1.0),
    "_msgfast Header": _msgfast.header(Header, Time, "map", 7),
}
print(json.dumps({
    "built": {k: m._check_fields for k, m in built.items()},
    "default": {k: type(m)()._check_fields for k, m in built.items()},
    "check_fields": _msgfast.check_fields(Point),
    "equal": ts == TransformStamped(
        header=Header(stamp=Time(sec=5, nanosec=1), frame_id="map"),
        child_frame_id="base",
        transform=Transform(translation=Vector3(x=1.0, y=2.0, z=3.0), rotation=Quaternion(w=1.0)),
    ) and ps == PointStamped(
        header=Header(stamp=Time(sec=5, nanosec=1), frame_id="map"),
        point=Point(x=2.0, y=2.0, z=3.0),
    ),
}))
"""


@pytest.mark.parametrize("check", [None, "1"], ids=["unset", "ROS_PYTHON_CHECK_FIELDS=1"])
def test_every_builder_gives_each_message_the_check_fields_a_constructed_one_has(check):
    env = {k: v for k, v in os.environ.items() if k != "ROS_PYTHON_CHECK_FIELDS"}
    if check is not None:
        env["ROS_PYTHON_CHECK_FIELDS"] = check
    out = subprocess.run(
        [sys.executable, "-c", _SCRIPT], env=env, capture_output=True, text=True, check=True
    ).stdout
    res = json.loads(out.splitlines()[-1])
    expected = check == "1"
    assert set(res["default"].values()) == {expected}  # rosidl's own answer
    assert res["built"] == res["default"]
    assert res["check_fields"] is expected
    assert res["equal"]


def test_blank_refuses_what_is_not_a_class():
    from shmtf import _msgkernels

    with pytest.raises(TypeError, match="message class"):
        _msgkernels.blank(object())
