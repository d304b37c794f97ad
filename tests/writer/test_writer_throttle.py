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
