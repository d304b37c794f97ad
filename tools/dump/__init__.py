"""``shmtf-dump``: the inspector for the shmtf segment.

It answers what tf2_echo, tf2_monitor and view_frames answer (what frames
exist, who publishes them, how fast and how late, what the tree looks like,
what one transform is) straight from shared memory, without rclpy, mapping the
segment read-only. See docs/dump.md.

Modules, one job each: ``cli`` (arguments, exit codes), ``model`` (rows, tree,
capacity use), ``views`` (text), ``formats`` (JSON, YAML, DOT), ``echo``
(one transform), ``watch`` (rates and delays over time), ``term`` (colour and
width), ``errors`` (exit codes).
"""

from __future__ import annotations

from shmtf.tools.dump.cli import main
from shmtf.tools.dump.errors import ExitCode

__all__ = ["ExitCode", "main"]
