"""The rules behind the writer's health reports and its parameter check, without ROS.

The end-to-end behaviour (a real writer, a real /diagnostics subscriber, a fake systemd) is in
test_writer_diagnostics.py and test_writer_systemd.py; here the same rules are pinned on
hand-made inputs, so that a changed threshold shows which rule moved.
"""

from __future__ import annotations

from typing import Any

import pytest
from shmtf.writer.config import WriterConfig, parameters_help, unknown_parameters
from shmtf.writer.statuses import (
    RECENT_S,
    HealthInput,
    Level,
    LoopState,
    WriterHealth,
    rejected_total,
)

from shmtf.errors import WriterConfigError
from shmtf.segment import Capacities

S = 1_000_000_000
REASONS = ("TF_NAN_INPUT", "TF_FRAME_CAPACITY", "TF_NAME_TOO_LONG", "TF_DUPLICATE")


def test_unknown_parameters_name_the_nearest_real_one_and_known_ones_pass():
    assert unknown_parameters(["segment", "max_frames", "use_sim_time", "diagnostics_hz"]) is None
    text = unknown_parameters(["segmnt", "max_frame"])
    assert text is not None
    assert "'max_frame' (did you mean 'max_frames'?)" in text
    assert "'segmnt' (did you mean 'segment'?)" in text
    far = unknown_parameters(["qos_overrides./tf.depth"])
    assert far is not None and "did you mean" not in far and "segment, max_frames" in far


def test_diagnostics_hz_is_0_for_off_or_within_its_range():
    assert WriterConfig.from_values({}).diagnostics_hz == 1.0
    assert WriterConfig.from_values({"diagnostics_hz": 0}).diagnostics_hz == 0.0
    assert WriterConfig.from_values({"diagnostics_hz": 10}).diagnostics_hz == 10.0
    for bad in (0.01, 11.0, -1.0):
        with pytest.raises(WriterConfigError, match="diagnostics_hz"):
            WriterConfig.from_values({"diagnostics_hz": bad})
    assert "diagnostics_hz" in parameters_help()


def _header(**kw: Any) -> dict[str, Any]:
    rejected = {r: kw.pop(r, 0) for r in REASONS}
    head = {
        "frame_count": 0,
        "stored": 0,
        "messages": 0,
        "overwritten": 0,
        "clears": 0,
        "writer_time_ns": 5 * S,
        "rejected": rejected,
    }
    head.update(kw)
    return head


def _frame(name: str, count: int = 1, authority: str = "/a", other: str = "", changes: int = 0):
    return {
        "name": name,
        "kind": "dynamic",
        "count": count,
        "authority": authority,
        "other_authority": other,
        "authority_changes": changes,
    }


def _at(t_s: float, header: dict[str, Any], frames=(), loop=None, sim=False) -> HealthInput:
    return HealthInput(
        int(t_s * S), header, list(frames), loop or LoopState("C take loop", "events"), sim
    )


def _levels(health: WriterHealth, now: HealthInput) -> dict[str, Level]:
    return {s.part: s.level for s in health.update(now)}


def test_ingest_warns_only_for_a_period_with_error_refusals():
    h = WriterHealth(Capacities())
    assert _levels(h, _at(0, _header()))["ingest"] is Level.OK
    assert _levels(h, _at(1, _header(stored=10, TF_DUPLICATE=5)))["ingest"] is Level.OK
    status = h.update(_at(2, _header(stored=10, TF_DUPLICATE=5, TF_NAN_INPUT=2)))[0]
    assert status.level is Level.WARN and "TF_NAN_INPUT 2" in status.message
    assert _levels(h, _at(3, _header(stored=20, TF_DUPLICATE=5, TF_NAN_INPUT=2)))["ingest"] == 0
    assert rejected_total({"TF_DUPLICATE": 5, "TF_NAN_INPUT": 2, "TF_RING_FULL": 1}) == 2


def test_capacity_warns_at_80_percent_and_errors_for_good_once_room_ran_out():
    caps = Capacities(max_frames=10, ring_capacity=100, name_capacity=16)
    h = WriterHealth(caps)
    assert _levels(h, _at(0, _header(frame_count=7)))["capacity"] is Level.OK
    assert _levels(h, _at(1, _header(frame_count=8)))["capacity"] is Level.WARN
    ring = [_frame("odom", count=80)]
    assert _levels(h, _at(2, _header(frame_count=2), ring))["capacity"] is Level.WARN
    name = [_frame("x" * 13)]  # 13 of 16 bytes
    assert _levels(h, _at(3, _header(frame_count=2), name))["capacity"] is Level.WARN
    full = h.update(_at(4, _header(frame_count=10, TF_FRAME_CAPACITY=1)))[1]
    assert full.level is Level.ERROR and "raise max_frames" in full.message
    assert _levels(h, _at(9, _header(frame_count=10, TF_FRAME_CAPACITY=1)))["capacity"] == 2
    long = h.update(_at(10, _header(frame_count=1, TF_NAME_TOO_LONG=1)))[1]
    assert long.level is Level.ERROR and "raise name_capacity" in long.message


def test_publishers_warn_while_the_publisher_of_a_frame_keeps_changing():
    h = WriterHealth(Capacities())
    one = [_frame("odom")]
    assert _levels(h, _at(0, _header(), one))["publishers"] is Level.OK
    two = [_frame("odom", authority="/b", other="/a", changes=1)]
    warn = h.update(_at(1, _header(), two))[2]
    assert warn.level is Level.WARN and "/a and /b" in warn.message and "'odom'" in warn.message
    again = [_frame("odom", authority="/a", other="/b", changes=2)]
    assert _levels(h, _at(1 + RECENT_S, _header(), again))["publishers"] is Level.WARN
    assert _levels(h, _at(2 + 2 * RECENT_S, _header(), again))["publishers"] is Level.OK


def test_clock_warns_after_a_clear_and_while_sim_time_has_no_clock():
    h = WriterHealth(Capacities())
    assert _levels(h, _at(0, _header(clears=1)))["clock"] is Level.OK  # the baseline
    assert _levels(h, _at(1, _header(clears=2)))["clock"] is Level.WARN
    assert _levels(h, _at(2 + RECENT_S, _header(clears=2)))["clock"] is Level.OK
    waiting = h.update(_at(10, _header(clears=2, writer_time_ns=0), sim=True))[3]
    assert waiting.level is Level.WARN and "no /clock" in waiting.message


def test_loop_errors_while_stuck_and_warns_on_the_python_path():
    h = WriterHealth(Capacities())
    assert _levels(h, _at(0, _header()))["loop"] is Level.OK
    stuck = LoopState("C take loop", "events", "the C /tf take loop has not come round", 0.9)
    assert _levels(h, _at(1, _header(), loop=stuck))["loop"] is Level.ERROR
    python = LoopState("Python ingest thread", "python", unavailable="shmtf._rclloop missing")
    assert _levels(h, _at(2, _header(), loop=python))["loop"] is Level.WARN
