"""shmtf's tf2_geometry_msgs / tf2_sensor_msgs / transform() against the real ones.

Needs a real tf2 build (``$SHMTF_TF2_PREFIX``, as tools/tf2check uses: ``install/`` with
tf2_py and tf2_msgs, ``src/`` with geometry2's Python packages and sensor_msgs_py); CI has
none, so there this is skipped and the hand-computed tests (test_tf2_geometry_msgs.py,
test_tf2_sensor_msgs.py, test_transform_api.py) stand alone. The comparison runs in a child
process (support/tf2_oracle_conversions.py) with the build on its paths (``locate.py``).
"""

from __future__ import annotations

import json
import sys

import pytest
from shmtf.tools.tf2check.locate import locate_build, missing_build
from support.children import run_child
from support.paths import SUPPORT

NO_TF2 = missing_build()  # where a tf2 build's pieces are is locate.py's to say


@pytest.mark.skipif(NO_TF2 is not None, reason=f"no real tf2 build: {NO_TF2}")
def test_conversions_and_transform_match_real_tf2():
    done = run_child(
        [sys.executable, SUPPORT / "tf2_oracle_conversions.py"],
        env=locate_build().child_env(extra_paths=[SUPPORT]),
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
