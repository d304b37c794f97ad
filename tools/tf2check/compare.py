"""Outcomes compared: tf2's is the truth; a side's differs from it in one named way or not at all.

Values agree to ``TOL`` (1e-9, absolute) component by component; stamps, exception classes,
messages, can_transform results and texts must be identical. A rotation equal to tf2's only
when negated is its own kind (``rotation sign``): the same rotation, another quaternion.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

__all__ = ["TOL", "difference"]

TOL = 1e-9

Outcome = tuple[Any, ...]


def _close(a: Sequence[float], b: Sequence[float]) -> bool:
    for x, y in zip(a, b, strict=True):
        if math.isnan(x) or math.isnan(y):
            if not (math.isnan(x) and math.isnan(y)):
                return False
        elif not abs(x - y) <= TOL:
            return False
    return True


def _rotation(expected: Sequence[float], actual: Sequence[float]) -> str | None:
    if _close(expected, actual):
        return None
    if _close(expected, [-v for v in actual]):
        return "rotation sign"
    return "rotation"


def difference(expected: Outcome | None, actual: Outcome | None) -> str | None:
    """The kind of difference between tf2's outcome and a side's, or None when they agree."""
    if expected == actual:
        return None
    if actual is None or expected is None:
        return "set/clear outcome"
    if actual[0] == "n/a":
        return None
    if actual[0] == "crash":
        return f"crash ({actual[1]})"
    if expected[0] != actual[0]:
        if expected[0] == "err":
            return f"answered where tf2 raised {expected[1]}"
        if actual[0] == "err":
            return f"raised {actual[1]} where tf2 answered"
        return "outcome type"
    kind = expected[0]
    if kind == "err":
        return "exception class" if expected[1] != actual[1] else "exception message"
    if kind == "can":
        return "can_transform result" if expected[1] != actual[1] else "can_transform message"
    if kind == "text":
        exp_string, _, exp_yaml = expected[1].partition("\n--- yaml ---\n")
        act_string, _, act_yaml = actual[1].partition("\n--- yaml ---\n")
        return "allFramesAsString" if exp_string != act_string else "allFramesAsYAML"
    if kind == "time":
        return "latest common time"
    if kind == "many":
        if len(expected[1]) != len(actual[1]):
            return "batch length"
        for e, a in zip(expected[1], actual[1], strict=True):
            if not _close(e[:3], a[:3]):
                return "batch translation"
            rot = _rotation(e[3:], a[3:])
            if rot is not None:
                return f"batch {rot}"
        return None
    # ok
    _, e_tr, e_rot, e_stamp, e_frame, e_child = expected
    _, a_tr, a_rot, a_stamp, a_frame, a_child = actual
    if e_stamp != a_stamp:
        return "stamp"
    if not _close(e_tr, a_tr):
        return "translation"
    rot = _rotation(e_rot, a_rot)
    if rot is not None:
        return rot
    if (e_frame, e_child) != (a_frame, a_child):
        return "frame ids"
    return None
