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


def _err(expected: Outcome, actual: Outcome) -> str | None:
    return "exception class" if expected[1] != actual[1] else "exception message"


def _can(expected: Outcome, actual: Outcome) -> str | None:
    return "can_transform result" if expected[1] != actual[1] else "can_transform message"


def _text(expected: Outcome, actual: Outcome) -> str | None:
    exp_string = expected[1].partition("\n--- yaml ---\n")[0]
    act_string = actual[1].partition("\n--- yaml ---\n")[0]
    return "allFramesAsString" if exp_string != act_string else "allFramesAsYAML"


def _time(expected: Outcome, actual: Outcome) -> str | None:
    return "latest common time"


def _many(expected: Outcome, actual: Outcome) -> str | None:
    if len(expected[1]) != len(actual[1]):
        return "batch length"
    for e, a in zip(expected[1], actual[1], strict=True):
        kind = "translation" if not _close(e[:3], a[:3]) else _rotation(e[3:], a[3:])
        if kind is not None:
            return f"batch {kind}"
    return None


def _ok(expected: Outcome, actual: Outcome) -> str | None:
    _, e_tr, e_rot, e_stamp, e_frame, e_child = expected
    _, a_tr, a_rot, a_stamp, a_frame, a_child = actual
    if e_stamp != a_stamp:
        return "stamp"
    if not _close(e_tr, a_tr):
        return "translation"
    kind = _rotation(e_rot, a_rot)
    if kind is None and (e_frame, e_child) != (a_frame, a_child):
        kind = "frame ids"
    return kind


_BY_TYPE = {"err": _err, "can": _can, "text": _text, "time": _time, "many": _many, "ok": _ok}


def _mismatch(expected: Outcome | None, actual: Outcome | None) -> str | None:
    """The difference when the two outcomes are not of one type; None when they are."""
    if actual is None or expected is None:
        return "set/clear outcome"
    if actual[0] == "crash":
        return f"crash ({actual[1]})"
    if expected[0] == actual[0]:
        return None
    if expected[0] == "err":
        return f"answered where tf2 raised {expected[1]}"
    return f"raised {actual[1]} where tf2 answered" if actual[0] == "err" else "outcome type"


def difference(expected: Outcome | None, actual: Outcome | None) -> str | None:
    """The kind of difference between tf2's outcome and a side's, or None when they agree."""
    if expected == actual or (actual is not None and actual[0] == "n/a"):
        return None
    kind = _mismatch(expected, actual)
    if kind is not None or expected is None or actual is None:
        return kind
    return _BY_TYPE[expected[0]](expected, actual)
