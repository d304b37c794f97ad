"""A one-shot static transform, published as its node starts, shows that node in shmtf-dump.

Fast DDS announces a node's name a little after its endpoints, so a writer can receive a
publisher's first message before the ROS graph names the publisher. A static broadcaster that
sends its one message as it starts never sends another, so the writer must not store it with an
empty authority for good (shmtf-dump would show ``-`` as its publisher forever). Real processes:
a real writer, real rclpy publishers over Fast DDS, the real shmtf-dump.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
import uuid

import pytest
from support.writer import ros_missing, wait_alive, wait_until

pytestmark = pytest.mark.skipif(ros_missing() is not None, reason=str(ros_missing()))

#: A static broadcaster that publishes once, as its node starts, then idles and exits.
ONE_SHOT = textwrap.dedent(
    """
    import sys, time, rclpy
    from rclpy.qos import DurabilityPolicy, QoSProfile
    from geometry_msgs.msg import TransformStamped
    from tf2_msgs.msg import TFMessage

    rclpy.init()
    node = rclpy.create_node(sys.argv[1])
    qos = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    pub = node.create_publisher(TFMessage, "/tf_static", qos)
    t = TransformStamped(child_frame_id=sys.argv[2])
    t.header.frame_id, t.transform.rotation.w = "base_link", 1.0
    pub.publish(TFMessage(transforms=[t]))
    time.sleep(float(sys.argv[3]))
    """
)


def dump_frames(segment: str) -> dict[str, dict[str, object]]:
    out = subprocess.run(
        [sys.executable, "-m", "shmtf.tools.dump", "--segment", segment, "--json"],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    ).stdout
    return {f["name"]: f for f in json.loads(out)["frames"]}


def test_one_shot_statics_published_as_their_nodes_start_show_their_publishers(procs, tmp_path):
    segment = f"/shmtf_oneshot_{os.getpid()}_{uuid.uuid4().hex[:8]}"
    writer = procs.writer(segment)
    wait_alive(segment, writer)
    script = tmp_path / "one_shot.py"
    script.write_text(ONE_SHOT)
    n = 8
    pubs = [
        procs.start(
            [sys.executable, str(script), f"one_shot_{k}", f"sensor_{k}", "6"], name=f"one-shot {k}"
        )
        for k in range(n)
    ]
    frames = wait_until(
        lambda: (f := dump_frames(segment)) and all(f"sensor_{k}" in f for k in range(n)) and f,
        30.0,
        "every one-shot static in the segment",
    )
    for p in pubs:
        p.proc.wait(30)
    frames = dump_frames(segment)  # after the publishers are gone: what stays
    publishers = {k: frames[f"sensor_{k}"]["authority"] for k in range(n)}
    assert publishers == {k: f"/one_shot_{k}" for k in range(n)}
