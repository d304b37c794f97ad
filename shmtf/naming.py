"""Which shared-memory segment a process uses by default.

One segment per ROS domain: two domains on one host never share transforms,
just as they never share topics. ``SHMTF_SEGMENT`` overrides the default for
every process that does not pass a name explicitly.
"""

from __future__ import annotations

import os

from shmtf._core import SEGMENT_NAME_MAX

__all__ = ["default_segment_name", "normalize_segment_name"]


def default_segment_name() -> str:
    """Return ``$SHMTF_SEGMENT``, else ``/shmtf_domain_<ROS_DOMAIN_ID>`` (domain 0 when unset)."""
    override = os.environ.get("SHMTF_SEGMENT", "").strip()
    if override:
        return normalize_segment_name(override)
    domain = os.environ.get("ROS_DOMAIN_ID", "").strip() or "0"
    if not domain.isdigit():
        raise ValueError(f"ROS_DOMAIN_ID must be a non-negative integer, not {domain!r}")
    return f"/shmtf_domain_{int(domain)}"


def normalize_segment_name(name: str | None) -> str:
    """Return a POSIX shared-memory name: one leading '/', no other slash.

    The rest is at most ``SEGMENT_NAME_MAX`` bytes of UTF-8 (shmtf.h's SHMTF_SEGMENT_NAME_MAX).
    """
    if name is None:
        return default_segment_name()
    bare = name.lstrip("/")
    if not bare or "/" in bare or len(bare.encode("utf-8", "surrogateescape")) > SEGMENT_NAME_MAX:
        raise ValueError(
            f"invalid segment name {name!r}: one path component of at most {SEGMENT_NAME_MAX} bytes"
        )
    return "/" + bare
