"""Children of the segment-life and start-up tests: a store writer that obeys, a one-shot create.

The parent's side is ``support/lifecycle.py``.

    python tests/support/lifecycle_procs.py writer NAME   # {"event": "ready", "pid", ...}
    python tests/support/lifecycle_procs.py create NAME   # the outcome of one create, then exits

The writer's first line is ``{"event": "ready", "pid": ..., "incarnation": ..., "name": ...}``.

NAME ``-`` means the default name (from ``SHMTF_SEGMENT`` / ``ROS_DOMAIN_ID``). Writer commands,
one a line: ``write STAMP_NS X`` stores map -> base at STAMP_NS with translation (X, 0, 0) and
answers ``ok``; ``close`` closes the store cleanly and exits. A writer killed by a signal leaves
its segment as a crashed writer would.
"""

from __future__ import annotations

import json
import os
import sys

from shmtf.writer import TransformStore

from shmtf.errors import SegmentError

CAPS = {"max_frames": 8, "ring_capacity": 8, "name_capacity": 16}


def writer(name: str | None) -> int:
    store = TransformStore.create(name, **CAPS)
    head = store.header()
    print(
        json.dumps(
            {
                "event": "ready",
                "pid": os.getpid(),
                "incarnation": head["incarnation"],
                "name": store.name,
            }
        ),
        flush=True,
    )
    for line in sys.stdin:
        cmd = line.split()
        if not cmd:
            continue
        if cmd[0] == "write":
            ok = store.set_transform(
                "map",
                "base",
                int(cmd[1]),
                (float(cmd[2]), 0.0, 0.0),
                (0.0, 0.0, 0.0, 1.0),
                authority=f"pid{os.getpid()}",
            )
            print("ok" if ok else "refused", flush=True)
        elif cmd[0] == "close":
            break
    store.close()
    return 0


def create(name: str | None) -> int:
    try:
        store = TransformStore.create(name, **CAPS)
    except SegmentError as exc:
        print(json.dumps({"ok": False, "error": type(exc).__name__, "message": str(exc)}))
        return 0
    print(
        json.dumps({"ok": True, "pid": os.getpid(), "incarnation": store.header()["incarnation"]})
    )
    store.close()
    return 0


if __name__ == "__main__":
    role, seg = sys.argv[1], sys.argv[2]
    sys.exit({"writer": writer, "create": create}[role](None if seg == "-" else seg))
