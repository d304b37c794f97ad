"""The one log line for a refused transform: tf2's text, one throttle, for writer and reader alike.

tf2's ``BufferCore::setTransformImpl`` logs every refusal with a message of its own per tag
(``TF_SELF_TRANSFORM``, ``TF_NO_CHILD_FRAME_ID``, ``TF_NO_FRAME_ID``, ``TF_NAN_INPUT``,
``TF_DENORMALIZED_QUATERNION`` as errors; ``TF_OLD_DATA`` as a warning), one line per tag
that applies. shmtf logs the same lines, with the same words and argument order, wherever it
refuses a transform: the writer's :class:`~shmtf.ingest.store.TransformStore` (and the C take
loop through it) and a Buffer's own store (``reader/local.py``). shmtf's own refusals
(``TF_FRAME_CAPACITY``, ``TF_NAME_TOO_LONG``, ``TF_INVALID_NAME``, ``TF_MALFORMED_MESSAGE``)
are said in the same form.

Some callers do not know every value tf2 prints: a refusal made in C while parsing CDR comes
with the frame names and the tags, without the stamp or the numbers. Then the part that would
print them is left out (``TF_OLD_DATA ... for frame c according to authority a``), rather
than printing something tf2 would not.

Each tag is rate-limited on its own (:data:`REPORT_PERIOD_S`, by
:class:`~shmtf.throttle.ReportThrottle`); the line that follows a quiet period says how
many were held back. The tags are the header's counters (``_core.REASONS``); every refusal is
counted there whether or not it is logged.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence

from shmtf import _core
from shmtf.throttle import ReportThrottle

__all__ = ["QUIET_REASONS", "REASONS", "REPORT_PERIOD_S", "RefusalReporter", "refusal_lines"]

#: Reason names as counted in the segment header; index 0 means "stored".
REASONS: tuple[str, ...] = tuple(str(r) for r in _core.REASONS)
#: At most one log line per reason this often (the others are counted in the next line).
REPORT_PERIOD_S = 5.0

_OLD_DATA = REASONS.index("TF_OLD_DATA")
_MALFORMED = REASONS.index("TF_MALFORMED_MESSAGE")
#: Counted, but normal enough to log at debug level only (and no sign of trouble).
QUIET_REASONS: frozenset[str] = frozenset({"TF_DUPLICATE", "TF_RING_FULL"})
_QUIET = frozenset(REASONS.index(r) for r in QUIET_REASONS)
_TF2_ERRORS_URL = "http://wiki.ros.org/tf/Errors%20explained"


def _strip(frame_id: str) -> str:
    """tf2's ``stripSlash``: one leading '/' goes."""
    return frame_id[1:] if frame_id.startswith("/") else frame_id


def refusal_lines(
    reason: int,
    every: int,
    *,
    parent: str,
    child: str,
    authority: str,
    stamp_ns: int | None = None,
    translation: Sequence[float] | None = None,
    rotation: Sequence[float] | None = None,
) -> list[tuple[int, str]]:
    """``(tag, text)`` for each tag of a refusal, in tf2's order, with tf2's text.

    Args:
        reason: the first tag (what ``Writer.set_transform`` returns and the header counts).
        every: a bit per tag that applies (``1 << tag``); 0 means ``reason`` alone.
        parent, child: the transform's ``header.frame_id`` and ``child_frame_id``, as sent.
        authority: the publisher (tf2's authority).
        stamp_ns, translation, rotation: what is known of the transform (None: left out).
    """
    tags = [r for r in range(1, len(REASONS)) if every & (1 << r)] or [reason]
    c, a = _strip(child), authority
    lines = []
    for tag in tags:
        name = REASONS[tag]
        head = f'{name}: Ignoring transform for child_frame_id "{c}" from authority "{a}"'
        if name == "TF_SELF_TRANSFORM":
            text = (
                f'{name}: Ignoring transform from authority "{a}" with frame_id and  '
                f'child_frame_id "{c}" because they are the same'
            )
        elif name == "TF_NO_CHILD_FRAME_ID":
            text = (
                f'{name}: Ignoring transform from authority "{a}" because child_frame_id not set '
            )
        elif name == "TF_NO_FRAME_ID":
            text = (
                f'{name}: Ignoring transform with child_frame_id "{c}"  from authority "{a}" '
                "because frame_id not set"
            )
        elif name == "TF_NAN_INPUT":
            values = ""
            if translation is not None and rotation is not None:
                tx, ty, tz = (float(v) for v in translation)
                qx, qy, qz, qw = _core.rotation_read_back(*(float(v) for v in rotation))
                values = f" ({tx:f} {ty:f} {tz:f}) ({qx:f} {qy:f} {qz:f} {qw:f})"
            text = f"{head} because of a nan value in the transform{values}"
        elif name == "TF_DENORMALIZED_QUATERNION":
            values = ""
            if rotation is not None:
                qx, qy, qz, qw = _core.rotation_read_back(*(float(v) for v in rotation))
                values = f" ({qx:f} {qy:f} {qz:f} {qw:f})"
            text = f"{head} because of an invalid quaternion in the transform{values}"
        elif tag == _OLD_DATA:
            when = f" at time {_core.time_text(stamp_ns)}" if stamp_ns is not None else ""
            text = (
                f"{name} ignoring data from the past for frame {c}{when} according to authority "
                f"{a}\nPossible reasons are listed at {_TF2_ERRORS_URL}"
            )
        elif name == "TF_FRAME_CAPACITY":
            text = f"{head} because the segment holds no more frames"
        elif name == "TF_NAME_TOO_LONG":
            text = f"{head} because a frame id is longer than the segment's name capacity"
        elif name == "TF_INVALID_NAME":
            text = f"{head} because a frame id is not UTF-8"
        else:
            text = f"{head} ({name})"
        lines.append((tag, text))
    return lines


def _level(tag: int) -> int:
    """tf2's level for a refusal: a warning for old data, an error otherwise; debug for the
    counted-only reasons."""
    if tag in _QUIET:
        return logging.DEBUG
    return logging.WARNING if tag == _OLD_DATA else logging.ERROR


class RefusalReporter:
    """Logs refused transforms on ``logger``: tf2's lines, each tag rate-limited on its own.

    Args:
        logger: where the lines go (the writer's, or the Buffer's).
        period_s: at most one line per tag this often.
    """

    def __init__(self, logger: logging.Logger, period_s: float = REPORT_PERIOD_S) -> None:
        self.logger = logger
        self._throttle = ReportThrottle(period_s)

    def refused(
        self,
        reason: int,
        every: int,
        *,
        parent: str,
        child: str,
        authority: str,
        stamp_ns: int | None = None,
        translation: Sequence[float] | None = None,
        rotation: Sequence[float] | None = None,
    ) -> None:
        """Log a refused transform (see :func:`refusal_lines` for the arguments)."""
        if reason == _MALFORMED:
            self.malformed("")
            return
        for tag, text in refusal_lines(
            reason,
            every,
            parent=parent,
            child=child,
            authority=authority,
            stamp_ns=stamp_ns,
            translation=translation,
            rotation=rotation,
        ):
            self._log(_level(tag), tag, text)

    def unlisted(self, reason: int, count: int) -> None:
        """Count ``count`` refusals of ``reason`` that could not be listed one by one (the C take
        loop's report ring was full): the next line of that reason, or :meth:`periodic`, gives
        their number."""
        if 0 < reason < len(REASONS):
            self._throttle.hold(reason, count)

    def periodic(self) -> None:
        """Log every reason with refusals held back once its period is over, with their count, so
        that each reason that occurred reaches the log at least once per period."""
        for tag, held in self._throttle.due():
            assert isinstance(tag, int)
            self.logger.log(
                _level(tag),
                "%s: %d more refused transforms since the last report",
                REASONS[tag],
                held,
            )

    def malformed(self, why: str) -> None:
        """Log a message dropped whole because it could not be parsed (``TF_MALFORMED_MESSAGE``)."""
        text = f"TF_MALFORMED_MESSAGE: dropped: {why or 'unparsable'}"
        self._log(logging.ERROR, _MALFORMED, text)

    def _log(self, level: int, tag: int, text: str) -> None:
        if not self.logger.isEnabledFor(level):
            return
        held = self._throttle.admit(tag)
        if held is not None:
            self.logger.log(level, "%s%s", text, held)
