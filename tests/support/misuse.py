"""Running a misuse case in a child interpreter, so that a crash fails a test, not all of pytest.

Each case is a snippet of Python. Its prelude puts tests/ on the path and defines ``golden()``:
the golden segment ``tests/golden/tree.bin`` copied into a fresh page-aligned anonymous mapping
(writable, so that a case can damage it). The child must exit 0 and print what the test expects.
"""

from __future__ import annotations

import subprocess
import sys
import textwrap

from support import children
from support.paths import GOLDEN, TESTS

PRELUDE = f"""
import sys, mmap, struct
sys.path.insert(0, {str(TESTS)!r})
from support import cdr
from shmtf import _core
import shmtf
GOLDEN = open({str(GOLDEN / "tree.bin")!r}, "rb").read()

def golden(data=GOLDEN):
    mem = mmap.mmap(-1, len(data))
    mem[:] = data
    return mem

# tree.bin's layout, from its header (docs/format.md sections 3, 4 and 6): frame records start
# at frames_offset, frame_stride apart; a record's ring starts after its name, 64-byte aligned.
FRAMES_OFFSET, = struct.unpack_from("<Q", GOLDEN, 40)
FRAME_STRIDE, = struct.unpack_from("<I", GOLDEN, 36)
NAME_CAPACITY, = struct.unpack_from("<I", GOLDEN, 32)
SAMPLES_OFFSET = (192 + NAME_CAPACITY + 63) // 64 * 64  # 192: the name's offset in a record

def frame_offset(index):
    return FRAMES_OFFSET + FRAME_STRIDE * index

def slot_offset(index, pos):  # ring slot `pos` of frame `index`
    return frame_offset(index) + SAMPLES_OFFSET + 72 * pos

def tfmessage(*transforms):
    # a serialized tf2_msgs/TFMessage (support.cdr) of identity transforms, each given as
    # (sec, nanosec, parent, child)
    return cdr.tfmessage((sec, ns, p, c, (0, 0, 0), (0, 0, 0, 1)) for sec, ns, p, c in transforms)

def bump_seq(mem, index):  # as the writer's seqlock would: readers drop their cached copies
    base = frame_offset(index)
    struct.pack_into("<Q", mem, base, struct.unpack_from("<Q", mem, base)[0] + 2)
"""


def run_child(code: str, timeout: float = 120) -> subprocess.CompletedProcess[str]:
    """Run ``code`` (dedented) after the prelude in a fresh interpreter with faulthandler on."""
    return children.run_child(
        [sys.executable, "-X", "faulthandler", "-c", PRELUDE + textwrap.dedent(code)],
        timeout=timeout,
    )


def child_output(code: str, timeout: float = 120) -> list[str]:
    """The stdout lines of a child that must not crash (a crash fails the calling test)."""
    proc = run_child(code, timeout)
    assert proc.returncode == 0, (
        f"child died with return code {proc.returncode} (negative: a signal)\n"
        f"stdout:\n{proc.stdout[-2000:]}\nstderr:\n{proc.stderr[-4000:]}"
    )
    return proc.stdout.splitlines()
