"""The three implementations under test behind one interface, each answering in plain tuples.

* :class:`Tf2Side`: real tf2, through tf2_py's ``BufferCore`` (``set_transform``,
  ``lookup_transform_core``, ``lookup_transform_full_core``, ``can_transform_core``, ...).
* :class:`ShmtfSide`: a :class:`shmtf.writer.TransformStore` on a fresh segment and a
  :class:`shmtf.Buffer` reading it (no writer process, no ROS graph).
* :class:`LocalSide`: a :class:`shmtf.Buffer` with no segment, used as tf2_py's BufferCore
  (its own ``set_transform`` and ``clear``, local transforms, and the ``*_core`` methods);
* :class:`ReferenceSide`: the reference model's ``ReferenceBufferCore``
  (``shmtf.tools.tf2check.reference``).

Every query returns an *outcome*:

* ``("ok", (tx, ty, tz), (qx, qy, qz, qw), stamp_ns, frame_id, child_frame_id)``;
* ``("many", ((tx, ty, tz, qx, qy, qz, qw), ...))`` for a batch;
* ``("can", ok, message)``, ``("text", string)``, ``("time", ns)``;
* ``("err", exception class name, message)`` for a tf2 exception;
* ``("crash", exception class name, message)`` for anything else (a bug or a missing method);
* ``("n/a",)`` where a side does not model the query.
"""

from __future__ import annotations

import importlib
import importlib.util
import inspect
import sys
import uuid
from collections.abc import Callable
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np

__all__ = [
    "LocalSide",
    "OverlaySide",
    "ReferenceSide",
    "ShmtfSide",
    "Side",
    "Tf2Side",
    "load_reference",
]

Outcome = tuple[Any, ...]
Op = tuple[Any, ...]


class _Ns:
    """A time or duration as tf2_py's converters take it: anything with ``nanoseconds``."""

    __slots__ = ("nanoseconds",)

    def __init__(self, ns: int) -> None:
        self.nanoseconds = ns


class Side:
    """One implementation of tf2's BufferCore; subclasses fill in the calls."""

    name = "side"
    #: Exception classes that count as tf2 errors (the rest are crashes).
    tf2_errors: tuple[type[BaseException], ...] = ()

    def apply(self, op: Op) -> Outcome | None:
        """Apply one scenario operation; return its outcome (None for inserts and clears)."""
        kind = op[0]
        try:
            if kind == "set":
                self.set(*op[1:])
                return None
            if kind == "clear":
                self.clear()
                return None
            return self.query(op)
        except self.tf2_errors as e:
            return ("err", type(e).__name__, str(e))
        except Exception as e:  # a crash is an outcome too: it differs from tf2's answer
            return ("crash", type(e).__name__, str(e))

    def normalize(self, expected: Outcome | None, got: Outcome | None) -> Outcome | None:
        """``got`` as compared with tf2's ``expected`` (a side may leave out a deliberate note)."""
        return got

    def query(self, op: Op) -> Outcome:
        """The outcome of one query operation (see scenario.py for their shapes)."""
        calls: dict[str, Callable[..., Outcome]] = {
            "lookup": self.lookup,
            "full": self.lookup_full,
            "can": self.can,
            "canfull": self.can_full,
            "many": self.many,
            "text": lambda: ("text", self.text()),
            "common": self.common,
        }
        return calls[op[0]](*op[1:])

    def many(self, target: str, source: str, times: tuple[int, ...]) -> Outcome:
        """Default: one lookup per time; the first failure is the answer (as shmtf's batch)."""
        rows = []
        for t in times:
            try:
                out = self.lookup(target, source, t)
            except self.tf2_errors as e:
                return ("err", type(e).__name__, str(e))
            rows.append((*out[1], *out[2]))
        return ("many", tuple(rows))

    # Subclasses define these.
    def set(
        self, parent: str, child: str, stamp: int, xyz: Any, q: Any, static: bool, authority: str
    ) -> None:
        raise NotImplementedError

    def clear(self) -> None:
        raise NotImplementedError

    def lookup(self, target: str, source: str, time: int) -> Outcome:
        raise NotImplementedError

    def lookup_full(self, target: str, tt: int, source: str, st: int, fixed: str) -> Outcome:
        raise NotImplementedError

    def can(self, target: str, source: str, time: int) -> Outcome:
        raise NotImplementedError

    def can_full(self, target: str, tt: int, source: str, st: int, fixed: str) -> Outcome:
        raise NotImplementedError

    def text(self) -> str:
        raise NotImplementedError

    def common(self, target: str, source: str) -> Outcome:
        return ("n/a",)

    def close(self) -> None:
        """Release what the side holds."""


def _transform_stamped(cls: Any, parent: str, child: str, stamp: int, xyz: Any, q: Any) -> Any:
    """A geometry_msgs TransformStamped with these fields."""
    m = cls()
    m.header.frame_id = parent
    m.child_frame_id = child
    m.header.stamp.sec, m.header.stamp.nanosec = divmod(stamp, 1_000_000_000)
    tr, rot = m.transform.translation, m.transform.rotation
    tr.x, tr.y, tr.z = (float(v) for v in xyz)
    rot.x, rot.y, rot.z, rot.w = (float(v) for v in q)
    return m


def _from_msg(msg: Any) -> Outcome:
    """An ``ok`` outcome from a geometry_msgs TransformStamped."""
    tr, rot = msg.transform.translation, msg.transform.rotation
    stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
    return (
        "ok",
        (tr.x, tr.y, tr.z),
        (rot.x, rot.y, rot.z, rot.w),
        stamp,
        msg.header.frame_id,
        msg.child_frame_id,
    )


def _from_transform(t: Any) -> Outcome:
    """An ``ok`` outcome from a shmtf.Transform or a reference RefTransform."""
    tr = tuple(float(v) for v in t.translation)
    rot = tuple(float(v) for v in t.rotation)
    return ("ok", tr, rot, int(t.stamp_ns), t.frame_id, t.child_frame_id)


def _many(
    buf: Any,
    errors: tuple[type[BaseException], ...],
    target: str,
    source: str,
    times: tuple[int, ...],
) -> Outcome:
    """shmtf.Buffer.lookup_many's answer for a batch of stamps, as an Outcome."""
    try:
        tr, rot = buf.lookup_many(target, source, np.asarray(times, dtype=np.int64))
    except errors as e:
        return ("err", type(e).__name__, str(e))
    rows = zip(tr, rot, strict=True)
    return ("many", tuple(tuple(float(v) for v in (*a, *b)) for a, b in rows))


class _BufferCoreSide(Side):
    """A side answered through tf2_py's BufferCore interface (``self.core``): set_transform,
    the ``*_core`` lookups, the frame texts and get_latest_common_time. Real tf2 and a
    writer-less shmtf.Buffer are both asked this way, by the same code."""

    core: Any
    _ts: Any

    def set(
        self, parent: str, child: str, stamp: int, xyz: Any, q: Any, static: bool, authority: str
    ) -> None:
        m = _transform_stamped(self._ts, parent, child, stamp, xyz, q)
        if static:
            self.core.set_transform_static(m, authority)
        else:
            self.core.set_transform(m, authority)

    def clear(self) -> None:
        self.core.clear()

    def lookup(self, target: str, source: str, time: int) -> Outcome:
        return _from_msg(self.core.lookup_transform_core(target, source, _Ns(time)))

    def lookup_full(self, target: str, tt: int, source: str, st: int, fixed: str) -> Outcome:
        return _from_msg(
            self.core.lookup_transform_full_core(target, _Ns(tt), source, _Ns(st), fixed)
        )

    def can(self, target: str, source: str, time: int) -> Outcome:
        ok, msg = self.core.can_transform_core(target, source, _Ns(time))
        return ("can", bool(ok), str(msg))

    def can_full(self, target: str, tt: int, source: str, st: int, fixed: str) -> Outcome:
        ok, msg = self.core.can_transform_full_core(target, _Ns(tt), source, _Ns(st), fixed)
        return ("can", bool(ok), str(msg))

    def text(self) -> str:
        return f"{self.core.all_frames_as_string()}\n--- yaml ---\n{self.core.all_frames_as_yaml()}"

    def common(self, target: str, source: str) -> Outcome:
        return ("time", int(self.core.get_latest_common_time(target, source).nanoseconds))


class Tf2Side(_BufferCoreSide):
    """Real tf2 0.36.4 through tf2_py's BufferCore (the oracle)."""

    name = "tf2"

    def __init__(self, cache_time_ns: int) -> None:
        self._tf2 = importlib.import_module("tf2_py")
        msgs = importlib.import_module("geometry_msgs.msg")
        self._ts = msgs.TransformStamped
        self.tf2_errors = (self._tf2.TransformException,)
        self.core = self._tf2.BufferCore(_Ns(cache_time_ns))


class ShmtfSide(Side):
    """shmtf: a TransformStore writing a fresh segment, a Buffer reading it."""

    name = "shmtf"

    def __init__(
        self,
        cache_time_ns: int,
        ring_capacity: int = 1024,
        rotation_filter: Callable[[Any], Any] | None = None,
    ) -> None:
        from shmtf.writer import TransformStore

        import shmtf

        self.tf2_errors = (shmtf.TransformException,)
        self._filter = rotation_filter
        self._name = f"shmtf_tf2check_{uuid.uuid4().hex[:12]}"
        self.store = TransformStore.create(
            name=self._name,
            max_frames=64,
            ring_capacity=ring_capacity,
            cache_time_ns=cache_time_ns,
            heartbeat_hz=0,
        )
        try:
            self.buf = shmtf.Buffer(name=self._name, timeout=1.0)
        except BaseException:
            self.store.close()
            self.store.unlink()
            raise

    def set(
        self, parent: str, child: str, stamp: int, xyz: Any, q: Any, static: bool, authority: str
    ) -> None:
        if self._filter is not None:
            q = self._filter(q)
        self.store.set_transform(parent, child, stamp, xyz, q, static=static, authority=authority)

    def clear(self) -> None:
        self.store.clear()

    def lookup(self, target: str, source: str, time: int) -> Outcome:
        return _from_transform(self.buf.lookup(target, source, time))

    def lookup_full(self, target: str, tt: int, source: str, st: int, fixed: str) -> Outcome:
        return _from_transform(self.buf.lookup_full(target, tt, source, st, fixed))

    def can(self, target: str, source: str, time: int) -> Outcome:
        answer: Any = self.buf.can_transform(target, source, time, return_debug_tuple=True)
        return ("can", bool(answer[0]), str(answer[1]))

    def can_full(self, target: str, tt: int, source: str, st: int, fixed: str) -> Outcome:
        answer: Any = self.buf.can_transform_full(
            target, tt, source, st, fixed, return_debug_tuple=True
        )
        return ("can", bool(answer[0]), str(answer[1]))

    def many(self, target: str, source: str, times: tuple[int, ...]) -> Outcome:
        return _many(self.buf, self.tf2_errors, target, source, times)

    def text(self) -> str:
        return f"{self.buf.all_frames_as_string()}\n--- yaml ---\n{self.buf.all_frames_as_yaml()}"

    def common(self, target: str, source: str) -> Outcome:
        fn = getattr(self.buf, "get_latest_common_time", None)
        if fn is None:
            return ("crash", "AttributeError", "shmtf.Buffer has no get_latest_common_time")
        t = fn(target, source)
        ns = getattr(t, "nanoseconds", t)
        return ("time", int(ns))

    def close(self) -> None:
        try:
            self.buf.close()
        finally:
            self.store.close()
            self.store.unlink()


#: What a Buffer with no writer adds to tf2's message about a frame it has not seen (on
#: purpose: issue 9, "the message says that the writer is not running"); the local side drops it.
WRITER_NOTE = "(the shmtf writer is not running"


class LocalSide(_BufferCoreSide):
    """shmtf.Buffer as tf2_py's BufferCore: its own transforms, no segment, tf2_py's names.

    tf2's messages about unknown frames come with shmtf's note that the writer is not running
    (``WRITER_NOTE`` onwards): a message that is tf2's once the note is taken off agrees.
    """

    name = "local"

    def normalize(self, expected: Outcome | None, got: Outcome | None) -> Outcome | None:
        if got is None or expected is None or got[0] not in ("err", "can"):
            return got
        if got[0] != expected[0] or got[1] != expected[1] or not isinstance(got[2], str):
            return got
        cut = got[2].find(WRITER_NOTE)
        if cut >= 0 and got[2][:cut].rstrip() == str(expected[2]).rstrip():
            return expected
        return got

    def __init__(self, cache_time_ns: int) -> None:
        import shmtf

        msgs = importlib.import_module("geometry_msgs.msg")
        self._ts = msgs.TransformStamped
        self.tf2_errors = (shmtf.TransformException,)
        # A segment name no writer has: the Buffer answers from what is set on it.
        name = f"shmtf_tf2check_none_{uuid.uuid4().hex[:12]}"
        self.core = shmtf.Buffer(_Ns(cache_time_ns), name=name)  # methods land later

    @staticmethod
    def available() -> str | None:
        """None when shmtf.Buffer has tf2_py's BufferCore methods, else what is missing."""
        import shmtf

        needed = (
            "set_transform",
            "set_transform_static",
            "clear",
            "lookup_transform_core",
            "lookup_transform_full_core",
            "can_transform_core",
            "can_transform_full_core",
            "get_latest_common_time",
        )
        missing = [n for n in needed if not hasattr(shmtf.Buffer, n)]
        return f"shmtf.Buffer has no {', '.join(missing)}" if missing else None

    def many(self, target: str, source: str, times: tuple[int, ...]) -> Outcome:
        return _many(self.core, self.tf2_errors, target, source, times)

    def close(self) -> None:
        self.core.close()


class OverlaySide(ShmtfSide):
    """One Buffer over a segment and its own transforms: each child frame lives in one of them.

    A child frame's samples go to the segment (the TransformStore) or to the Buffer's own
    ``set_transform``, by a fixed choice per name, so chains mix local and shared frames.
    ``clear`` clears both, as tf2's one buffer would be cleared.
    """

    name = "overlay"

    def __init__(self, cache_time_ns: int, ring_capacity: int = 1024) -> None:
        super().__init__(cache_time_ns, ring_capacity)
        self.buf.close()
        import shmtf  # a Buffer of the same cache time as the segment, for its local half

        self.buf = shmtf.Buffer(_Ns(cache_time_ns), name=self._name)
        self._ts = importlib.import_module("geometry_msgs.msg").TransformStamped
        self._local: dict[str, bool] = {}

    def set(
        self, parent: str, child: str, stamp: int, xyz: Any, q: Any, static: bool, authority: str
    ) -> None:
        key = child.lstrip("/")
        local = self._local.setdefault(key, len(self._local) % 2 == 1)
        if not local:
            super().set(parent, child, stamp, xyz, q, static, authority)
            return
        m = _transform_stamped(self._ts, parent, child, stamp, xyz, q)
        buf: Any = self.buf
        if static:
            buf.set_transform_static(m, authority)
        else:
            buf.set_transform(m, authority)

    def clear(self) -> None:
        super().clear()
        buf: Any = self.buf
        buf.clear()


def load_reference(path: Path) -> ModuleType:
    """Import a reference model from the file at ``path`` (a copy of ``reference.py``)."""
    spec = importlib.util.spec_from_file_location("reference_tf2", path)
    if spec is None or spec.loader is None:
        raise SystemExit(f"tf2check: cannot import the reference model from {path}")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up there
    spec.loader.exec_module(module)
    return module


class ReferenceSide(Side):
    """The project's pure-Python model of tf2, in tf2-source mode where it has modes."""

    name = "reference"

    def __init__(self, module: ModuleType, cache_time_ns: int) -> None:
        cls = module.ReferenceBufferCore
        params = inspect.signature(cls).parameters
        kwargs: dict[str, Any] = {}
        # Until the model retires its TF2-FACTS.md mode, ask for its tf2-source one.
        if "duplicate_policy" in params:
            kwargs["duplicate_policy"] = "exact"
        if "quaternion_check" in params:
            kwargs["quaternion_check"] = "after_matrix"
        self.model = cls(cache_time_ns, **kwargs)
        self.tf2_errors = (module.TransformException,)

    def set(
        self, parent: str, child: str, stamp: int, xyz: Any, q: Any, static: bool, authority: str
    ) -> None:
        self.model.set_transform(parent, child, stamp, xyz, q, static, authority)

    def clear(self) -> None:
        self.model.clear()

    def lookup(self, target: str, source: str, time: int) -> Outcome:
        return _from_transform(self.model.lookup(target, source, time))

    def lookup_full(self, target: str, tt: int, source: str, st: int, fixed: str) -> Outcome:
        return _from_transform(self.model.lookup_full(target, tt, source, st, fixed))

    def can(self, target: str, source: str, time: int) -> Outcome:
        ok, msg = self.model.can_transform(target, source, time)
        return ("can", bool(ok), str(msg))

    def can_full(self, target: str, tt: int, source: str, st: int, fixed: str) -> Outcome:
        ok, msg = self.model.can_transform_full(target, tt, source, st, fixed)
        return ("can", bool(ok), str(msg))

    def text(self) -> str:
        return (
            f"{self.model.all_frames_as_string()}\n--- yaml ---\n{self.model.all_frames_as_yaml()}"
        )
