"""The writer's error reports: one per period, with a count of those held back."""

from __future__ import annotations

import time

from shmtf.ingest.throttle import ReportThrottle


def test_a_repeated_error_is_reported_once_per_period_with_the_count_held_back() -> None:
    throttle = ReportThrottle(0.2)
    assert throttle.admit() == ""  # the first one is said at once
    assert throttle.admit() is None  # the next ones within the period are held
    assert throttle.admit() is None
    time.sleep(0.25)
    assert throttle.admit() == " (2 more since the last report)"
    assert throttle.admit() is None
    time.sleep(0.25)
    assert throttle.admit() == " (1 more since the last report)"


def test_reports_held_back_are_logged_with_their_count_once_the_period_is_over() -> None:
    throttle = ReportThrottle(0.2)
    assert throttle.admit("A") == ""
    assert throttle.admit("A") is None
    throttle.hold("A", 5)  # lost before the throttle: their number is known
    throttle.hold("B", 3)  # a reason never reported in detail
    assert throttle.due() == [("B", 3)]  # B's period is over at once, A's is not
    time.sleep(0.25)
    assert throttle.due() == [("A", 6)]
    assert throttle.due() == []
    assert throttle.admit("A") is None  # A was just reported: its period starts again
