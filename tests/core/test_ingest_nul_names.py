"""Two parsers, one rule: a frame id with an embedded NUL byte is refused on every ingest path.

The raw CDR path used to cut a name at its first NUL, so ``base_link\\0evil`` was stored as
``base_link`` and overwrote that frame's pose, while the Python path kept the NUL. Both now
refuse it with ``TF_INVALID_NAME`` and leave every frame as it was.
"""

from __future__ import annotations

import struct

import pytest
from support.store import open_store_and_buffer

S = 1_000_000_000


def tfmessage(*transforms: tuple[int, bytes, bytes, float]) -> bytes:
    """A serialized tf2_msgs/TFMessage (little-endian CDR) of (sec, parent, child, x) rows."""
    out = bytearray(struct.pack("<I", len(transforms)))

    def pad(n: int) -> None:
        out.extend(bytes(-len(out) % n))

    def string(b: bytes) -> None:
        pad(4)
        out.extend(struct.pack("<I", len(b) + 1) + b + b"\0")

    for sec, parent, child, x in transforms:
        pad(4)
        out.extend(struct.pack("<iI", sec, 0))
        string(parent)
        string(child)
        pad(8)
        out.extend(struct.pack("<7d", x, 0, 0, 0, 0, 0, 1))
    return b"\0\1\0\0" + bytes(out)


@pytest.mark.parametrize("which", ["child", "parent"])
def test_the_cdr_path_refuses_a_name_with_an_embedded_nul_and_keeps_the_real_frame(which):
    with open_store_and_buffer() as (store, buf):
        assert store.ingest_cdr(tfmessage((1, b"map", b"base_link", 1.0)), static=False) == 1
        evil = (2, b"map", b"base_link\0evil", 666.0)
        if which == "parent":
            evil = (2, b"base_link\0evil", b"map", 666.0)
        assert store.ingest_cdr(tfmessage(evil), static=False) == 0
        assert store.counters()["TF_INVALID_NAME"] == 1
        assert buf.lookup("map", "base_link", 0).translation[0] == 1.0
        assert buf._att.reader.frame_names() == ["base_link", "map"]


def test_the_python_path_refuses_a_name_with_an_embedded_nul_as_the_cdr_path_does():
    with open_store_and_buffer() as (store, buf):
        assert store.set_transform("map", "base_link", S, (1.0, 0, 0), (0, 0, 0, 1.0))
        assert not store.set_transform(
            "map", "base_link\0evil", 2 * S, (666.0, 0, 0), (0, 0, 0, 1.0)
        )
        assert not store.set_transform(
            "base_link\0evil", "odom", 2 * S, (666.0, 0, 0), (0, 0, 0, 1.0)
        )
        assert store.counters()["TF_INVALID_NAME"] == 2
        assert buf.lookup("map", "base_link", 0).translation[0] == 1.0
        assert sorted(buf._att.reader.frame_names()) == ["base_link", "map"]
