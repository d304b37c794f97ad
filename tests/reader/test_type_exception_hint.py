"""An unregistered message type's TypeException names the shmtf module that registers it.

``Buffer.transform()`` of a PointStamped before ``import shmtf.tf2_geometry_msgs`` (or of a
PointCloud2 before ``import shmtf.tf2_sensor_msgs``) raises tf2_ros's TypeException text, then
says which module to import. Each case runs in a fresh interpreter, where nothing imported
the conversion modules yet.
"""

from __future__ import annotations

import subprocess
import sys

import pytest

SCRIPT = """
import shmtf
from {package}.msg import {type_name}
from shmtf.errors import TypeException
obj = {type_name}()
obj.header.frame_id = "map"
with shmtf.Buffer(name="shmtf_test_type_hint_unused") as buf:
    try:
        buf.transform(obj, "map")
    except TypeException as exc:
        print(exc)
{then}
"""


def _message(package: str, type_name: str, then: str = "") -> str:
    code = SCRIPT.format(package=package, type_name=type_name, then=then)
    done = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True
    )
    return done.stdout.strip()


@pytest.mark.parametrize(
    ("package", "type_name", "module"),
    [
        ("geometry_msgs", "PointStamped", "shmtf.tf2_geometry_msgs"),
        ("geometry_msgs", "PoseStamped", "shmtf.tf2_geometry_msgs"),
        ("sensor_msgs", "PointCloud2", "shmtf.tf2_sensor_msgs"),
    ],
)
def test_an_unregistered_ros_type_names_the_module_to_import(package, type_name, module):
    text = _message(package, type_name)
    assert text.startswith("Type <class '") and "is not loaded or supported" in text
    assert text.endswith(f"(import {module} to register the conversions of {package} types)")


def test_no_module_is_named_once_it_is_imported_and_the_type_still_is_not_registered():
    then = """
import shmtf.tf2_geometry_msgs
from geometry_msgs.msg import TwistStamped
t = TwistStamped()
t.header.frame_id = "map"
with shmtf.Buffer(name="shmtf_test_type_hint_unused") as buf:
    try:
        buf.transform(t, "map")
    except TypeException as exc:
        print(exc)
"""
    last = _message("geometry_msgs", "PointStamped", then).splitlines()[-1]
    assert last.endswith("is not loaded or supported")
