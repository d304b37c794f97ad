"""shmtf's tf2_geometry_msgs / tf2_sensor_msgs / transform() against the real ones.

Needs a real tf2 build (``$SHMTF_TF2_PREFIX``, as tools/tf2check uses: ``install/`` with
tf2_py and tf2_msgs, ``src/`` with geometry2's Python packages and sensor_msgs_py); CI has
none, so there this is skipped and the hand-computed tests (test_tf2_geometry_msgs.py,
test_tf2_sensor_msgs.py, test_transform_api.py) stand alone. The comparison runs in a child
process (tests/tf2_oracle_conversions.py) with the build on its paths.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from support.paths import SUPPORT

PREFIX = os.environ.get("SHMTF_TF2_PREFIX", "")


def tf2_env(prefix: Path) -> dict[str, str]:
    v = f"python{sys.version_info.major}.{sys.version_info.minor}"
    paths = [
        prefix / "install" / "lib" / v / "site-packages",
        prefix / "src" / "tf2_ros_py",
        prefix / "src" / "tf2_geometry_msgs" / "src",
        prefix / "src" / "tf2_sensor_msgs",
        prefix / "src" / "sensor_msgs_py",
        SUPPORT,
    ]
    env = dict(os.environ)
    env.pop("_ROS_WHEELS_BOOTSTRAP_COMPLETE", None)  # let the wheels' bootstrap see our paths
    env["PYTHONPATH"] = os.pathsep.join(map(str, paths))
    env["LD_LIBRARY_PATH"] = os.pathsep.join(
        [str(prefix / "install" / "lib"), env.get("LD_LIBRARY_PATH", "")]
    )
    venv = Path(sys.prefix)
    env["AMENT_PREFIX_PATH"] = os.pathsep.join([str(prefix / "install"), str(venv)])
    return env


@pytest.mark.skipif(
    not PREFIX or not (Path(PREFIX) / "install").is_dir(),
    reason="no real tf2 build: set SHMTF_TF2_PREFIX (see tools/tf2check)",
)
def test_conversions_and_transform_match_real_tf2():
    done = subprocess.run(
        [sys.executable, str(SUPPORT / "tf2_oracle_conversions.py")],
        check=False,
        env=tf2_env(Path(PREFIX)),
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert done.returncode == 0, done.stderr[-4000:]
    report = json.loads(done.stdout.strip().splitlines()[-1])
    for name, r in report.items():
        if "max_diff" in r:
            assert r["max_diff"] <= 1e-9, (name, r)
    assert report["do_transform_cloud_f32"].get("bytes_equal") == 1.0
    assert report["extrapolation_class"] == {
        "tf2_ros.buffer": "ExtrapolationException",
        "shmtf.reader.buffer": "ExtrapolationException",
    }
    expected = {
        "do_transform_point",
        "do_transform_vector3",
        "do_transform_pose",
        "do_transform_pose_stamped",
        "transform_covariance",
        "do_transform_pose_with_covariance_stamped",
        "do_transform_polygon_stamped",
        "transform_points",
        "do_transform_cloud_f32",
        "do_transform_cloud_f64_extra_fields",
        "Buffer.transform(PointStamped)",
        "Buffer.transform(PoseStamped)",
        "Buffer.transform_full(PointStamped)",
        "Buffer.transform(PointCloud2)",
        "registry_shared",
    }
    assert expected <= set(report), sorted(expected - set(report))
