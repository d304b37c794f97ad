"""Golden segments: docs/format.md, the C writer and the C reader must agree byte for byte.

``tests/golden/*.bin`` are segments written by ``tests/golden/make_golden.py`` with their volatile
fields fixed; each ``.json`` holds the values any reader must decode from its ``.bin``. Three
readers are held to them: the generator itself (regenerating must not change a byte), a decoder
written from docs/format.md alone (``tests/format_decoder.py``, no shmtf import), and the C core.
"""

from __future__ import annotations

import json
import math
import mmap
import sys

import numpy as np
import pytest
import support.format_decoder as fd
from numpy.testing import assert_allclose
from support.children import run_child
from support.paths import GOLDEN

import shmtf
from shmtf import _core

CASES = ("empty", "tree", "wrapped", "same_stamp")
ATOL = 1e-12


def load(case: str) -> tuple[bytes, dict]:
    return (GOLDEN / f"{case}.bin").read_bytes(), json.loads(
        (GOLDEN / f"{case}.json").read_text("utf-8")
    )


def aligned_copy(data: bytes) -> mmap.mmap:
    """The bytes in a page-aligned buffer: the C core refuses buffers not 64-byte aligned."""
    mem = mmap.mmap(-1, len(data))
    mem[:] = data
    return mem


@pytest.fixture
def core():
    return _core


def test_golden_files_are_regenerated_byte_for_byte(tmp_path):
    run_child([sys.executable, GOLDEN / "make_golden.py", tmp_path], timeout=300, check=True)
    made = sorted(p.name for p in tmp_path.iterdir())
    kept = sorted(p.name for p in GOLDEN.iterdir() if p.suffix in (".bin", ".json"))
    assert made == kept == sorted(f"{c}{ext}" for c in CASES for ext in (".bin", ".json"))
    for name in made:
        assert (tmp_path / name).read_bytes() == (GOLDEN / name).read_bytes(), (
            f"{name} changed: the writer's output or the format moved; if on purpose, bump "
            "format_version when sections 3-8 changed, then rerun tests/golden/make_golden.py"
        )


@pytest.mark.parametrize("case", CASES)
def test_spec_decoder_decodes_golden_segment_to_its_json(case):
    data, doc = load(case)
    decoded = fd.decode(data)
    assert decoded["header"] == doc["header"]
    assert decoded["frames"] == doc["frames"]


@pytest.mark.parametrize("case", CASES)
def test_golden_segment_obeys_the_layout_rules_of_the_spec(case):
    data, doc = load(case)
    h = doc["header"]
    assert (
        len(data)
        == h["segment_size"]
        == fd.segment_size(h["max_frames"], h["name_capacity"], h["ring_capacity"])
    )
    assert h["reserved_is_zero"] and h["rejected"][0] == 0
    assert all(v == 0 for v in h["rejected"][12:]), "codes 12-15 are not assigned"
    for f in doc["frames"]:
        assert f["seq"] % 2 == 0 and f["reserved"] == 0 and f["name_padding_is_zero"]
        assert all(s["reserved"] == 0 for s in f["samples"])
        if f["kind"] == "static":
            assert [s["ring_position"] for s in f["samples"]] == [0]
    # frame records past frame_count are untouched (all zero)
    first_free = h["frames_offset"] + h["frame_count"] * h["frame_stride"]
    assert not any(data[first_free:])


@pytest.mark.parametrize("case", CASES)
def test_c_reader_header_matches_golden_json(core, case):
    data, doc = load(case)
    reader = core.Reader(aligned_copy(data))
    got = dict(reader.header())
    want = doc["header"]
    rejected = got.pop("rejected")
    assert rejected == {tag: want["rejected"][code] for code, tag in fd.REASON_TAGS.items()}
    for key, value in got.items():
        assert value == want[key], key
    assert reader.incarnation == want["incarnation"]
    assert reader.state() == want["state"]


@pytest.mark.parametrize("case", CASES)
def test_c_reader_frames_and_samples_match_golden_json(core, case):
    data, doc = load(case)
    reader = core.Reader(aligned_copy(data))
    frames = doc["frames"]
    assert reader.frame_names() == [f["name"] for f in frames]
    infos = reader.frames()
    assert len(infos) == len(frames)
    for info, f in zip(infos, frames, strict=True):
        samples = f["samples"]
        assert info["name"] == f["name"]
        assert info["kind"] == f["kind"]
        assert info["count"] == len(samples)
        assert info["authority"] == f["authority"]
        assert info["other_authority"] == f["other_authority"]
        assert info["authority_changes"] == f["authority_changes"]
        assert info["inserts"] == f["inserts"]
        assert info["last_insert_mono_ns"] == f["last_insert_mono_ns"]
        assert info["parent"] == (samples[-1]["parent_name"] if samples else None)
        if f["kind"] == "dynamic" and samples:
            assert (info["oldest_ns"], info["newest_ns"]) == (
                samples[0]["stamp_ns"],
                samples[-1]["stamp_ns"],
            )
        got = reader.samples(f["name"])
        want = [
            (s["stamp_ns"], s["parent_name"], tuple(s["translation"]), tuple(s["rotation"]))
            for s in samples
        ]
        assert got == want  # exact: doubles survive JSON's shortest repr


def same_rotation(actual, expected, atol):
    actual, expected = np.asarray(actual, float), np.asarray(expected, float)
    if np.dot(actual, expected) < 0:
        actual = -actual
    assert_allclose(actual, expected, atol=atol, rtol=0)


@pytest.mark.parametrize("case", CASES)
def test_c_reader_lookups_match_golden_json(core, case):
    data, doc = load(case)
    reader = core.Reader(aligned_copy(data))
    assert doc["lookups"], "every golden file asks at least one lookup"
    for q in doc["lookups"]:
        where = f"{case}: lookup({q['target']!r}, {q['source']!r}, {q['time_ns']})"
        if "error" in q:
            with pytest.raises(getattr(shmtf, q["error"])):
                reader.lookup(q["target"], q["source"], q["time_ns"])
            continue
        t = reader.lookup(q["target"], q["source"], q["time_ns"])
        assert_allclose(t.translation, q["translation"], atol=1e-9, rtol=0, err_msg=where)
        same_rotation(t.rotation, q["rotation"], atol=1e-9)
        assert t.stamp_ns == q["stamp_ns"], where
        assert math.isclose(float(np.linalg.norm(t.rotation)), 1.0, abs_tol=ATOL)


@pytest.mark.parametrize("case", CASES)
def test_c_reader_batch_lookup_matches_golden_json(core, case):
    data, doc = load(case)
    reader = core.Reader(aligned_copy(data))
    for q in doc["lookups"]:
        if "error" in q or q["time_ns"] == 0:
            continue
        out_t, out_q = np.empty((2, 3)), np.empty((2, 4))
        reader.lookup_many(
            q["target"], q["source"], np.array([q["time_ns"]] * 2, dtype=np.int64), out_t, out_q
        )
        assert_allclose(out_t, [q["translation"]] * 2, atol=1e-9, rtol=0)
        for row in out_q:
            same_rotation(row, q["rotation"], atol=1e-9)


@pytest.mark.parametrize("other", [1, 3])
def test_reader_refuses_a_segment_of_another_format_version_naming_both(core, other):
    """A v1 reader refuses this (v2) layout by its version word; so does a v2 reader a v1 one."""
    data = bytearray(load("tree")[0])
    data[8:12] = other.to_bytes(4, "little")  # §3: format_version
    with pytest.raises(shmtf.SegmentVersionError, match=f"version {other}.*version 2"):
        core.Reader(aligned_copy(bytes(data)))
    with pytest.raises(fd.VersionError):
        fd.decode(bytes(data))


def test_spec_decoder_refuses_stamps_that_decrease():
    """§4: within a dynamic ring stamps never decrease (equal stamps are allowed)."""
    data, doc = load("same_stamp")
    frame = next(f for f in doc["frames"] if f["name"] == "base")
    h = doc["header"]
    first = frame["samples"][0]["ring_position"]
    ring = (
        h["frames_offset"]
        + (frame["id"] - 1) * h["frame_stride"]
        + fd.samples_offset(h["name_capacity"])
    )
    bad = bytearray(data)
    stamp_at = ring + first * fd.SAMPLE_SIZE
    bad[stamp_at : stamp_at + 8] = (frame["samples"][-1]["stamp_ns"] + 1).to_bytes(8, "little")
    with pytest.raises(fd.FormatError, match="stamps decrease"):
        fd.decode(bytes(bad))
