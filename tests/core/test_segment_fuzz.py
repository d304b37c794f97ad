"""Damaged, truncated and foreign segments: readers raise a clean error or answer, never crash.

The random loop runs in a child process (tests/support/fuzz_segment_child.py) so that a segfault is
a test failure that names its seed and case instead of killing pytest. ``SHMTF_FUZZ_SECONDS`` sets
its length (default 12 s) and ``SHMTF_FUZZ_SEED`` fixes its seed (default: a fresh one, printed).
The deterministic cases below pin each damage class by itself, on copies in memory and on real
segments in /dev/shm opened through ``Buffer``.
"""

from __future__ import annotations

import contextlib
import mmap
import os
import random
import struct
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
import support.format_decoder as fd
from support import children
from support.fuzz import run_fuzz_child
from support.paths import GOLDEN, SUPPORT, TESTS
from support.store import unique_name

CHILD = SUPPORT / "fuzz_segment_child.py"
GOLDEN_TREE = (GOLDEN / "tree.bin").read_bytes()
TREE = fd.decode_header(GOLDEN_TREE)
RING = fd.samples_offset(TREE["name_capacity"])  # where a frame record's ring starts
# proves the loop ran; a loaded 2-core CI machine manages ~250 in 12 s (the sanitizer build of
# tools/dev/sanitize.sh ~10x fewer: it sets SHMTF_FUZZ_MIN_CASES)
MIN_CASES = int(os.environ.get("SHMTF_FUZZ_MIN_CASES", "100"))

import posix_ipc  # noqa: E402
from shmtf.writer import TransformStore  # noqa: E402

import shmtf  # noqa: E402
from shmtf import _core  # noqa: E402


def aligned(data: bytes) -> mmap.mmap | bytes:
    if not data:
        return b""
    mem = mmap.mmap(-1, len(data))
    mem[:] = data
    return mem


def frame_offset(index: int) -> int:
    return TREE["frames_offset"] + index * TREE["frame_stride"]


def run_child(code: str, timeout: float = 60) -> subprocess.CompletedProcess[str]:
    """Run a snippet in a fresh interpreter (a crash there is a return code, not a dead pytest)."""
    prelude = f"import sys; sys.path.insert(0, {str(TESTS)!r})\n"
    return children.run_child(
        [sys.executable, "-X", "faulthandler", "-c", prelude + textwrap.dedent(code)],
        timeout=timeout,
    )


# ------------------------------------------------------------------------------ the random loop


def test_readers_never_crash_on_randomly_damaged_segments(tmp_path):
    seed, summary = run_fuzz_child(CHILD, "fuzz", tmp_path)
    print({k: summary[k] for k in ("cases", "calls", "answers", "errors", "kinds")})
    assert summary["cases"] >= MIN_CASES, summary
    assert summary["answers"] > 0 and summary["errors"].get("SegmentCorruptError", 0) > 0
    assert summary["unexpected"] == [], f"seed {seed}: calls raised non-shmtf exceptions"
    assert summary["parity"] == [], f"seed {seed}: C reader and docs/format.md §10 disagree"
    assert set(summary["truncated"]) == {"SegmentCorruptError"}, summary["truncated"]
    for key, _count in summary["foreign"].items():
        kind, outcome = key.split(":")
        if kind in ("foreign0", "foreign1", "foreign2", "misaligned"):
            assert outcome == "SegmentCorruptError", key
        else:  # another version, or the right magic followed by noise
            assert outcome in ("SegmentVersionError", "SegmentCorruptError"), key


# ------------------------------------------------------------------------------ live damage


def test_reader_survives_frame_count_raised_past_capacity_under_it():
    """A live mapping whose frame_count jumps past max_frames, with parents pointing past it.

    The reader validated frame_count when it opened the segment; lookups must validate it again
    (docs/format.md §10: frame_count <= F), not follow parent ids out of the mapping.
    """
    proc = run_child(f"""
        import mmap, struct
        from shmtf import _core
        data = open({str(GOLDEN / "tree.bin")!r}, 'rb').read()
        mem = mmap.mmap(-1, len(data)); mem[:] = data
        reader = _core.Reader(mem)
        print(reader.lookup('world', 'base_link', 0).stamp_ns)
        struct.pack_into('<I', mem, 100, 2**20)          # frame_count
        base = {frame_offset(3)}                            # base_link's record
        for pos in range({TREE["ring_capacity"]}):
            struct.pack_into('<I', mem, base + {RING} + 72 * pos + 8, 2**20)   # sample parents
        seq = struct.unpack_from('<Q', mem, base)[0]
        struct.pack_into('<Q', mem, base, seq + 2)
        try:
            reader.lookup('world', 'base_link', 0)
        except Exception as exc:
            print(type(exc).__name__)
    """)
    assert proc.returncode == 0, (
        f"reader crashed (return code {proc.returncode}):\n{proc.stderr[-2000:]}"
    )
    assert proc.stdout.split()[-1] == "SegmentCorruptError"


def test_frames_reports_an_authority_that_is_not_utf8_as_corrupt():
    mem = aligned(GOLDEN_TREE)
    reader = _core.Reader(mem)
    mem[frame_offset(2) + 48 : frame_offset(2) + 50] = b"\xff\xfe"  # odom's authority
    base = frame_offset(2)
    struct.pack_into("<Q", mem, base, struct.unpack_from("<Q", mem, base)[0] + 2)
    with pytest.raises(shmtf.SegmentCorruptError):
        reader.frames()


def test_frame_with_seq_stuck_odd_is_reported_contended_everywhere():
    mem = aligned(GOLDEN_TREE)
    base = frame_offset(2)  # odom
    struct.pack_into("<Q", mem, base, struct.unpack_from("<Q", mem, base)[0] | 1)
    reader = _core.Reader(mem)
    for call in (
        lambda: reader.lookup("world", "odom", 0),
        lambda: reader.samples("odom"),
        reader.frames,
        lambda: reader.lookup("map", "base_link", 1_500_000_000),
    ):
        with pytest.raises(shmtf.SegmentContendedError, match="odom"):
            call()


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("kind", 3),
        ("kind", 2**32 - 1),
        ("start", 8),
        ("count", 9),
        ("parent", 10),
        ("parent", 2**32 - 1),
    ],
)
def test_out_of_range_frame_record_values_raise_corrupt_on_lookup(field, value):
    """docs/format.md §10: kind <= 2, start < R, count <= R, parent <= frame_count."""
    mem = aligned(GOLDEN_TREE)
    base = frame_offset(3)  # base_link: dynamic, 6 samples at positions 0..5
    ring = base + fd.samples_offset(TREE["name_capacity"])
    if field == "kind":
        struct.pack_into("<I", mem, base + 8, value)
    elif field == "start":
        struct.pack_into("<I", mem, base + 12, value)
    elif field == "count":
        struct.pack_into("<I", mem, base + 16, value)
    else:
        for pos in range(6):
            struct.pack_into("<I", mem, ring + 72 * pos + 8, value)
    reader = _core.Reader(mem)
    with pytest.raises(shmtf.SegmentCorruptError, match="base_link"):
        reader.lookup("odom", "base_link", 1_300_000_000)


# ------------------------------------------------------------------------------ truncated, foreign


def truncation_lengths() -> list[int]:
    size, stride = TREE["segment_size"], TREE["frame_stride"]
    ring = fd.samples_offset(TREE["name_capacity"])
    return sorted(
        {
            0,
            1,
            7,
            8,
            12,
            100,
            263,
            264,
            4095,  # inside the header
            4096,  # the header alone
            4096 + 1,
            4096 + 111,
            4096 + 112,
            4096 + ring,  # inside frame record 0
            4096 + ring + 36,
            4096 + ring + 72 * 3 + 5,  # inside a ring slot
            4096 + stride,
            4096 + 3 * stride + 200,  # between and inside later records
            4096 + TREE["max_frames"] * stride,  # every record, without the page padding
            size - 1,
        }
    )


@pytest.mark.parametrize("length", truncation_lengths())
def test_truncated_segment_is_refused_as_corrupt(length):
    with pytest.raises(shmtf.SegmentCorruptError) as info:
        _core.Reader(aligned(GOLDEN_TREE[:length]))
    assert not isinstance(info.value, shmtf.SegmentVersionError)
    with pytest.raises(fd.FormatError):
        fd.decode_header(GOLDEN_TREE[:length])


@pytest.mark.parametrize(
    "blob",
    [
        pytest.param(bytes(TREE["segment_size"]), id="zeros"),
        pytest.param(random.Random(1).randbytes(TREE["segment_size"]), id="random"),
        pytest.param(b"SHMTFSEH" + GOLDEN_TREE[8:], id="other-magic"),
        pytest.param(b"\x7fELF\x02\x01\x01\x00" + GOLDEN_TREE[8:], id="elf"),
    ],
)
def test_foreign_data_is_refused_as_not_an_shmtf_segment(blob):
    with pytest.raises(shmtf.SegmentCorruptError, match="magic"):
        _core.Reader(aligned(blob))


@pytest.mark.parametrize("version", [0, _core.FORMAT_VERSION - 1, 255, 2**32 - 1])
def test_other_format_version_is_reported_naming_both_versions(version):
    """docs/format.md §10: a different version is reported as such, naming both."""
    blob = GOLDEN_TREE[:8] + struct.pack("<I", version) + GOLDEN_TREE[12:]
    with pytest.raises(shmtf.SegmentVersionError) as info:
        _core.Reader(aligned(blob))
    message = str(info.value)
    assert f"version {version};" in message and f"reads version {_core.FORMAT_VERSION}" in message


def test_misaligned_buffer_is_refused_cleanly():
    mem = mmap.mmap(-1, len(GOLDEN_TREE) + 8)
    mem[8:] = GOLDEN_TREE
    view = memoryview(mem)[8:]
    with pytest.raises(shmtf.SegmentCorruptError, match="aligned"):
        _core.Reader(view)
    view.release()


# ------------------------------------------------------------------------------ /dev/shm


@pytest.fixture
def closed_segment():
    """A real segment in /dev/shm written and closed by a store: (name, path)."""
    name = unique_name()
    store = TransformStore.create(
        name, max_frames=8, ring_capacity=8, name_capacity=16, heartbeat_hz=0
    )
    try:
        store.set_transform("map", "odom", 0, (1.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0), static=True)
        for k in range(1, 4):
            store.set_transform("odom", "base", k * 10**9, (k, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0))
        store.close()
        yield name, Path("/dev/shm") / name
    finally:
        store.close()
        store.unlink()


def replace_object(name: str, data: bytes) -> None:
    """Put ``data`` into a fresh shared-memory object of that name."""
    with contextlib.suppress(posix_ipc.ExistentialError):
        posix_ipc.unlink_shared_memory("/" + name)
    shm = posix_ipc.SharedMemory("/" + name, posix_ipc.O_CREX, size=max(len(data), 1))
    try:
        if data:
            os.pwrite(shm.fd, data, 0)
        os.ftruncate(shm.fd, len(data))
    finally:
        shm.close_fd()


def test_buffer_refuses_a_truncated_segment_in_dev_shm(closed_segment):
    name, path = closed_segment
    size = path.stat().st_size
    for length in (4096 + 100, size - 4096):
        os.truncate(path, length)
        with pytest.raises(shmtf.SegmentCorruptError, match="truncated"):
            shmtf.Buffer(name=name, timeout=0.2)


def poke_u32(path, offset: int, value: int) -> None:
    """Overwrite one little-endian u32 of a segment file in /dev/shm."""
    with open(path, "r+b") as f:
        f.seek(offset)
        f.write(struct.pack("<I", value))


def test_buffer_refuses_a_segment_smaller_than_its_header_in_dev_shm(closed_segment):
    name, path = closed_segment
    os.truncate(path, 100)
    t0 = time.monotonic()
    with pytest.raises(shmtf.SegmentError):
        shmtf.Buffer(name=name, timeout=0.3)
    assert time.monotonic() - t0 < 3


def test_buffer_refuses_another_format_version_in_dev_shm(closed_segment):
    name, path = closed_segment
    poke_u32(path, 8, 7)  # format version
    with pytest.raises(shmtf.SegmentVersionError, match="7"):
        shmtf.Buffer(name=name, timeout=0.2)


def test_buffer_refuses_foreign_data_in_dev_shm_within_its_timeout(closed_segment):
    name, path = closed_segment
    replace_object(name, random.Random(2).randbytes(path.stat().st_size))
    t0 = time.monotonic()
    with pytest.raises(shmtf.SegmentError):
        shmtf.Buffer(name=name, timeout=0.3)
    assert time.monotonic() - t0 < 3


def test_buffer_refuses_frame_count_past_capacity_in_dev_shm(closed_segment):
    name, path = closed_segment
    poke_u32(path, 100, 9)  # frame count
    with pytest.raises(shmtf.SegmentCorruptError, match="frame count"):
        shmtf.Buffer(name=name, timeout=0.2)


def test_buffer_lookup_raises_corrupt_for_a_damaged_frame_record_in_dev_shm(closed_segment):
    name, path = closed_segment
    with shmtf.Buffer(name=name, timeout=0.2) as buf:
        assert buf.lookup("map", "base", 2 * 10**9).translation[0] == 3.0
        index = buf.frames().index("base")
        with open(path, "r+b") as f:  # kind := 9, under a properly bumped seq
            base = 4096 + index * struct.unpack_from("<I", f.read(40), 36)[0]
            f.seek(base)
            seq = struct.unpack("<Q", f.read(8))[0]
            f.seek(base + 8)
            f.write(struct.pack("<I", 9))
            f.seek(base)
            f.write(struct.pack("<Q", seq + 2))
        with pytest.raises(shmtf.SegmentCorruptError, match="base"):
            buf.lookup("map", "base", 2 * 10**9)
        with pytest.raises(shmtf.SegmentCorruptError):
            buf.all_frames_as_yaml()
