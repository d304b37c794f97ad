"""The header offsets and magic the C core exports (``_core.HEADER_OFFSETS``, ``_core.MAGIC``).

Python code that reads a header before or without a Reader (shmtf.segment: the magic and the
state word) takes them from the core, which owns the layout (segment.h).
They must be the specification's: here against the spec decoder's own struct layout, written
from docs/format.md independently of the core.
"""

from __future__ import annotations

import re
import struct

from support import format_decoder as spec

from shmtf import _core


def _spec_offsets() -> dict[str, int]:
    fmt = spec._HEADER.format
    names = [*spec._HEADER_FIELDS, "rejected", *spec._HEADER_TAIL]
    offsets, pos = {}, 0
    for i, (count, code) in enumerate(re.findall(r"(\d*)([a-zA-Z])", fmt.lstrip("<"))):
        n = int(count or 1)
        size = struct.calcsize("<" + (count if code == "s" else "") + code)
        offsets[names[i]] = pos
        pos += size if code == "s" else size * n
    return offsets


def test_the_core_exports_the_specification_header_offsets_and_magic():
    exported = _core.HEADER_OFFSETS
    expected = {k: v for k, v in _spec_offsets().items() if k != "notify_reserved"}
    assert exported == expected
    assert _core.MAGIC == b"SHMTFSEG"


def test_segment_reads_the_magic_and_state_where_the_core_puts_them():
    from shmtf import segment

    assert segment.HEADER_MAGIC == _core.MAGIC
    assert segment._STATE_END == _core.HEADER_OFFSETS["state"] + 4 == 72
