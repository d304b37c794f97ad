"""docs/dump.md's examples against what shmtf-dump prints today."""

from __future__ import annotations

import json
import re
import subprocess
import sys

from shmtf.writer.config import PARAMETERS
from support.dump import S, store
from support.paths import REPO


def documented_json_head() -> list[str]:
    """The lines of dump.md's ``shmtf-dump --json | head -20`` example, after the command."""
    doc = (REPO / "docs" / "dump.md").read_text()
    (block,) = re.findall(r"\$ shmtf-dump --json \| head -20\n(.*?)```", doc, flags=re.S)
    return block.splitlines()


def test_the_json_example_is_a_segment_of_todays_format_with_the_default_capacities():
    caps = {k: PARAMETERS[k][0] for k in ("max_frames", "ring_capacity", "name_capacity")}
    with store(heartbeat_hz=20.0, cache_time_ns=int(PARAMETERS["cache_time"][0] * S), **caps) as st:
        st.set_transform("map", "odom", 1_797_166_083 * S, (1.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0))
        out = subprocess.run(
            [sys.executable, "-m", "shmtf.tools.dump", "--segment", st.name, "--json"],
            capture_output=True,
            text=True,
            check=True,
        ).stdout
    real = out.splitlines()[:20]
    shown = documented_json_head()
    assert len(shown) == 20

    def key(line: str) -> str:
        return line.split(":", 1)[0]

    assert [key(ln) for ln in shown] == [key(ln) for ln in real]
    segment = json.loads(out)["segment"]
    for field in ("format_version", "segment_size", "mapped_size"):
        (line,) = [ln for ln in shown if ln.strip().startswith(f'"{field}"')]
        assert json.loads(line.split(":", 1)[1].rstrip(",")) == segment[field], field
