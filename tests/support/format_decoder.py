"""A decoder of shmtf segments written from docs/format.md alone (format version 2).

It does not import shmtf: it is the "reader in any language" that docs/format.md promises, in
plain ``struct``, so that the golden segments check the document as much as the C core. Section
numbers below (``§3``) refer to docs/format.md.

``decode(data)`` validates the header as §10 asks, then returns the header, every published frame
record and every frame's samples (oldest first) as plain dicts and lists, the shape of the
``tests/golden/*.json`` files. It reads a static copy of the bytes, so the seqlock (§8) is only
checked for being even (a frame whose ``seq`` is odd was being written).
"""

from __future__ import annotations

import itertools
import struct
from typing import Any

__all__ = [
    "FORMAT_VERSION",
    "HEADER_SIZE",
    "KINDS",
    "REASON_TAGS",
    "SAMPLE_SIZE",
    "STATES",
    "FormatError",
    "VersionError",
    "decode",
    "decode_header",
    "frame_stride",
    "samples_offset",
    "segment_size",
]

MAGIC = b"SHMTFSEG"  # §3
FORMAT_VERSION = 2
HEADER_SIZE = 4096
SAMPLE_SIZE = 72  # §5
FRAME_NAME_OFFSET = 192  # §4
AUTHORITY_CAPACITY = 64  # §4: u8[64], authority_length < 64
MAX_CAPACITY = 2**20  # §3: F and R at most 2^20
MAX_NAME_CAPACITY = 4096

STATES = {0: "INITIALIZING", 1: "OPEN", 2: "CLOSED", 3: "SUPERSEDED"}  # §3, state
KINDS = {0: "none", 1: "dynamic", 2: "static"}  # §4, kind
#: §7: reason code -> tag; index into ``rejected``; index 0 unused, 12..15 not assigned.
REASON_TAGS = {
    1: "TF_SELF_TRANSFORM",
    2: "TF_NO_CHILD_FRAME_ID",
    3: "TF_NO_FRAME_ID",
    4: "TF_NAN_INPUT",
    5: "TF_DENORMALIZED_QUATERNION",
    6: "TF_OLD_DATA",
    7: "TF_FRAME_CAPACITY",
    8: "TF_NAME_TOO_LONG",
    9: "TF_DUPLICATE",
    10: "TF_MALFORMED_MESSAGE",
    11: "TF_RING_FULL",
    12: "TF_INVALID_NAME",
}

# §3 header, little-endian (§1), offsets 0..280.
_HEADER = struct.Struct("<8sIIQIIIIQqQIIQQqIIQQQQ16QIIQ")
_HEADER_FIELDS = (
    "magic",
    "format_version",
    "header_size",
    "segment_size",
    "max_frames",
    "ring_capacity",
    "name_capacity",
    "frame_stride",
    "frames_offset",
    "cache_time_ns",
    "incarnation",
    "writer_pid",
    "state",
    "created_realtime_ns",
    "heartbeat_mono_ns",
    "writer_time_ns",
    "clock_kind",
    "frame_count",
    "stored",
    "overwritten",
    "clears",
    "messages",
)
_HEADER_TAIL = ("notify", "notify_reserved", "authority_changes")  # after rejected[16]
assert _HEADER.size == 280
# §4 frame record, offsets 0..192: seq, kind, start, count, name_length, inserts,
# last_insert_mono_ns, authority_length, other_authority_length, authority[64],
# other_authority[64], authority_changes, reserved.
_FRAME = struct.Struct("<QIIIIQQII64s64sQQ")
assert _FRAME.size == FRAME_NAME_OFFSET
# §5 sample: stamp_ns, parent, reserved, translation[3], rotation[4].
_SAMPLE = struct.Struct("<qII3d4d")
assert _SAMPLE.size == SAMPLE_SIZE


class FormatError(ValueError):
    """The bytes are not a valid segment of format version 2 (§10)."""


class VersionError(FormatError):
    """The segment declares another format version (§10, §11)."""


def _round_up(value: int, to: int) -> int:
    return (value + to - 1) // to * to


def samples_offset(name_capacity: int) -> int:
    """§6: where the ring starts inside a frame record."""
    return _round_up(FRAME_NAME_OFFSET + name_capacity, 64)


def frame_stride(name_capacity: int, ring_capacity: int) -> int:
    """§6: bytes per frame record."""
    return _round_up(samples_offset(name_capacity) + SAMPLE_SIZE * ring_capacity, 64)


def segment_size(max_frames: int, name_capacity: int, ring_capacity: int) -> int:
    """§6: bytes the whole layout needs."""
    return _round_up(HEADER_SIZE + max_frames * frame_stride(name_capacity, ring_capacity), 4096)


def decode_header(data: bytes) -> dict[str, Any]:
    """Validate and decode the header (§3, §10). Raises FormatError or VersionError."""
    if len(data) < HEADER_SIZE:
        raise FormatError(f"{len(data)} bytes: smaller than the {HEADER_SIZE}-byte header")
    values = _HEADER.unpack_from(data, 0)
    nfields = len(_HEADER_FIELDS)
    head = dict(zip(_HEADER_FIELDS, values[:nfields], strict=True))
    rejected = list(values[nfields : nfields + 16])
    head.update(zip(_HEADER_TAIL, values[nfields + 16 :], strict=True))
    if head["magic"] != MAGIC:
        raise FormatError(f"bad magic {head['magic']!r}")
    if head["format_version"] != FORMAT_VERSION:
        raise VersionError(
            f"format version {head['format_version']}, this decoder reads version {FORMAT_VERSION}"
        )
    if head["header_size"] != HEADER_SIZE:
        raise FormatError(f"header_size {head['header_size']}")
    f, r, n = head["max_frames"], head["ring_capacity"], head["name_capacity"]
    if not 1 <= f <= MAX_CAPACITY:
        raise FormatError(f"max_frames {f} out of range")
    if not 2 <= r <= MAX_CAPACITY:
        raise FormatError(f"ring_capacity {r} out of range")
    if n % 8 or not 8 <= n <= MAX_NAME_CAPACITY:
        raise FormatError(f"name_capacity {n} out of range")
    if head["frame_stride"] != frame_stride(n, r):
        raise FormatError(f"frame_stride {head['frame_stride']} != {frame_stride(n, r)}")
    if head["segment_size"] != segment_size(f, n, r):
        raise FormatError(f"segment_size {head['segment_size']} != {segment_size(f, n, r)}")
    if head["frames_offset"] != HEADER_SIZE:
        raise FormatError(f"frames_offset {head['frames_offset']}")
    if head["cache_time_ns"] <= 0:
        raise FormatError(f"cache_time_ns {head['cache_time_ns']} not positive")
    if len(data) < head["segment_size"]:
        raise FormatError(f"{len(data)} bytes: truncated (segment_size {head['segment_size']})")
    if head["frame_count"] > f:
        raise FormatError(f"frame_count {head['frame_count']} > max_frames {f}")
    head["magic"] = head["magic"].decode("ascii")
    head["state_name"] = STATES.get(head["state"], f"unknown({head['state']})")
    head["rejected"] = rejected
    reserved = data[_HEADER.size : HEADER_SIZE]
    head["reserved_is_zero"] = not any(reserved)
    return head


def _decode_frame(data: bytes, head: dict[str, Any], index: int) -> dict[str, Any]:
    r, n = head["ring_capacity"], head["name_capacity"]
    base = head["frames_offset"] + index * head["frame_stride"]
    (
        seq,
        kind,
        start,
        count,
        name_length,
        inserts,
        last_insert,
        auth_len,
        other_len,
        authority,
        other_authority,
        auth_changes,
        reserved,
    ) = _FRAME.unpack_from(data, base)
    where = f"frame {index + 1}"
    if seq % 2:
        raise FormatError(f"{where}: seq {seq} is odd (a write was in progress)")
    if kind not in KINDS:
        raise FormatError(f"{where}: kind {kind}")
    if name_length > n:
        raise FormatError(f"{where}: name_length {name_length} > name_capacity {n}")
    if start >= r or count > r:
        raise FormatError(f"{where}: start {start} / count {count} out of range for R = {r}")
    if auth_len >= AUTHORITY_CAPACITY or other_len >= AUTHORITY_CAPACITY:
        raise FormatError(f"{where}: authority_length {auth_len} / {other_len}")
    name_bytes = data[base + FRAME_NAME_OFFSET : base + FRAME_NAME_OFFSET + n]
    try:
        name = name_bytes[:name_length].decode("utf-8")
        auth = authority[:auth_len].decode("utf-8")
        other = other_authority[:other_len].decode("utf-8")
    except UnicodeDecodeError as exc:
        raise FormatError(f"{where}: name or authority is not UTF-8") from exc
    ring = base + samples_offset(n)
    if kind == 2:  # §4: a STATIC frame's one sample is at ring position 0
        positions = [0] if count else []
    elif kind == 1:  # §4: count entries at (start + k) mod R, oldest first
        positions = [(start + k) % r for k in range(count)]
    else:  # NONE: known only as a parent, no cache
        positions = []
    samples = []
    for pos in positions:
        stamp, parent, s_reserved, tx, ty, tz, qx, qy, qz, qw = _SAMPLE.unpack_from(
            data, ring + pos * SAMPLE_SIZE
        )
        if parent > head["frame_count"]:
            raise FormatError(f"{where}: sample parent {parent} > frame_count")
        samples.append(
            {
                "ring_position": pos,
                "stamp_ns": stamp,
                "parent": parent,
                "translation": [tx, ty, tz],
                "rotation": [qx, qy, qz, qw],
                "reserved": s_reserved,
            }
        )
    stamps = [s["stamp_ns"] for s in samples]
    if any(a > b for a, b in itertools.pairwise(stamps)):  # §4: non-decreasing
        raise FormatError(f"{where}: stamps decrease: {stamps}")
    return {
        "id": index + 1,  # §1: frame id = index + 1
        "name": name,
        "name_padding_is_zero": not any(name_bytes[name_length:]),
        "seq": seq,
        "kind": KINDS[kind],
        "start": start,
        "count": count,
        "inserts": inserts,
        "last_insert_mono_ns": last_insert,
        "authority": auth,
        "other_authority": other,
        "authority_changes": auth_changes,
        "reserved": reserved,
        "samples": samples,
    }


def decode(data: bytes) -> dict[str, Any]:
    """Validate and decode a whole segment: ``{"header": ..., "frames": [...]}``.

    Frames are the published records, ids 1..frame_count (§8, "Publishing a frame"). Each
    sample's ``parent`` is a frame id (0: none); ``parent_name`` resolves it.
    """
    data = bytes(data)
    head = decode_header(data)
    frames = [_decode_frame(data, head, i) for i in range(head["frame_count"])]
    names = {f["id"]: f["name"] for f in frames}
    for frame in frames:
        for sample in frame["samples"]:
            sample["parent_name"] = names.get(sample["parent"], "NO_PARENT")
    return {"header": head, "frames": frames}
