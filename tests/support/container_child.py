"""A reader child for tests/writer/test_containers.py, run on the host or inside namespaces.

    python container_child.py reader SEGMENT

No ROS: an ``shmtf.Buffer(name=SEGMENT)``. It prints ``{"event": "ready", ...}`` with who it is
(uid, pid, pid namespace), then answers one JSON command per line on stdin (the protocol of
rosproc.py):

``lookup`` (``target``, ``source``, ``time``: ns)
    ``ok`` and ``stamp``, ``translation`` and ``rotation`` as hex floats (equal bits, not merely
    equal values), or ``ok: false`` with the exception's ``type`` and ``message``;
``status``
    the Buffer's ``writer_status()`` and a fresh ``snapshot()``'s status and header pid.
"""

from __future__ import annotations

import os
import sys
from typing import Any

from rosproc import commands, emit


def _lookup(buf: Any, cmd: dict[str, Any]) -> dict[str, Any]:
    try:
        t = buf.lookup(cmd["target"], cmd["source"], int(cmd["time"]))
    except Exception as exc:
        return {"ok": False, "type": type(exc).__name__, "message": str(exc)}
    return {
        "ok": True,
        "stamp": int(t.stamp_ns),
        "translation": [float(v).hex() for v in t.translation],
        "rotation": [float(v).hex() for v in t.rotation],
    }


def role_reader(segment: str) -> None:
    from shmtf.reader import snapshot

    import shmtf

    buf = shmtf.Buffer(name=segment)
    emit("ready", uid=os.getuid(), pid=os.getpid(), pidns=os.readlink("/proc/self/ns/pid"))
    for cmd in commands():
        op = cmd["op"]
        reply: dict[str, Any] = {}
        if op == "lookup":
            reply = _lookup(buf, cmd)
        elif op == "status":
            reply["buffer"] = buf.writer_status().value
            try:
                snap = snapshot(segment)
                reply["snapshot"] = snap.status.value
                reply["header_pid"] = int(snap.header["writer_pid"])
                reply["incarnation"] = int(snap.header["incarnation"])
            except Exception as exc:
                reply["snapshot"] = f"{type(exc).__name__}: {exc}"
        emit("reply", op=op, **reply)
    buf.close()


if __name__ == "__main__":
    if sys.argv[1:2] != ["reader"] or len(sys.argv) != 3:
        sys.exit(__doc__)
    role_reader(sys.argv[2])
