"""The README's `/tf` publisher, run as it stands there, feeds a real writer over Fast DDS."""

from __future__ import annotations

import os
import re
import signal
import sys
import uuid

import pytest
from support.paths import REPO
from support.writer import ros_missing, wait_alive, wait_until

pytestmark = pytest.mark.skipif(ros_missing() is not None, reason=str(ros_missing()))


def readme_publisher() -> str:
    """The README's python block that publishes TFMessage on /tf."""
    text = (REPO / "README.md").read_text()
    blocks = [b for b in re.findall(r"```python\n(.*?)```", text, flags=re.S) if '"/tf"' in b]
    assert len(blocks) == 1, "README: one /tf publisher snippet"
    return blocks[0]


def test_the_readmes_publisher_moves_base_link_in_the_writers_segment(procs, tmp_path):
    import shmtf

    segment = f"/shmtf_readme_{os.getpid()}_{uuid.uuid4().hex[:8]}"
    writer = procs.writer(segment)
    wait_alive(segment, writer)
    script = tmp_path / "publisher.py"
    script.write_text(readme_publisher())
    pub = procs.start([sys.executable, str(script)], name="readme-publisher")
    with shmtf.Buffer(name=segment, timeout=1.0) as buf:

        def moved() -> bool:
            if not pub.alive():
                raise AssertionError(f"the snippet exited:\n{pub.output()}")
            return buf.can_transform("map", "base_link", 0) and (
                buf.lookup("map", "base_link", 0).translation[0] >= 0.05
            )

        wait_until(moved, 30.0, "base_link moving along x in map")
        first = buf.lookup("map", "base_link", 0)
        wait_until(
            lambda: buf.lookup("map", "base_link", 0).stamp_ns > first.stamp_ns, 10.0, "a newer"
        )
        later = buf.lookup("map", "base_link", 0)
    assert later.translation[0] > first.translation[0]
    assert later.translation[1:].tolist() == [0.0, 0.0] and later.rotation.tolist() == [0, 0, 0, 1]
    pub.signal(signal.SIGINT)
