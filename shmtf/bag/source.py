"""A recording's ``/tf`` and ``/tf_static``, message by message, as serialized CDR.

rosbags (``pip install shmtf[bag]``) opens rosbag2 bags (sqlite3 and mcap storage) and ROS 1
bags. A rosbag2 message is CDR already; a ROS 1 message is converted to CDR at the byte level by
rosbags' ``ros1_to_cdr`` (the ROS 1 header's ``seq`` is dropped), so every message reaches the C
parser of the writer's ingest path as bytes and no Python message is made per transform.
"""

from __future__ import annotations

import contextlib
import logging
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from shmtf.bag.errors import BagFormatError, BagNotFoundError, NoTransformTopicsError

if TYPE_CHECKING:
    from types import TracebackType

__all__ = ["DEFAULT_STATIC_TOPIC", "DEFAULT_TF_TOPIC", "TF_MESSAGE_TYPES", "BagSource", "TfRecord"]

log = logging.getLogger("shmtf.bag")

DEFAULT_TF_TOPIC = "/tf"
DEFAULT_STATIC_TOPIC = "/tf_static"
_TF_MESSAGE = "tf2_msgs/msg/TFMessage"
#: Message types read as a TFMessage: ROS 2's and ROS 1's (tf2's, and tf's ``tfMessage``, which
#: has the same fields).
TF_MESSAGE_TYPES = frozenset({_TF_MESSAGE, "tf/msg/tfMessage"})


@dataclass(frozen=True)
class TfRecord:
    """One recorded TFMessage: from the static topic or not, the bag's receive time, its CDR.

    ``cdr`` is None for a ROS 1 message that could not be converted; ``why`` then says why.
    """

    static: bool
    bag_time_ns: int
    cdr: bytes | memoryview | None
    why: str = ""


@dataclass
class BagSource:
    """An open recording, read for its transform topics.

    Use :meth:`open` (a context manager). :meth:`records` and :meth:`feed` may be called more
    than once. A bag that ends early (truncated, damaged at the tail) yields what
    precedes the damage; :attr:`read_error` then says what went wrong.
    """

    path: Path
    tf_topic: str
    static_topic: str
    reader: Any
    connections: list[Any]
    is_ros1: bool
    typestore: Any
    counts: dict[str, int] = field(default_factory=dict)
    skipped: list[str] = field(default_factory=list)
    read_error: str | None = None

    @classmethod
    @contextlib.contextmanager
    def open(
        cls,
        path: str | Path,
        *,
        tf_topic: str = DEFAULT_TF_TOPIC,
        static_topic: str = DEFAULT_STATIC_TOPIC,
    ) -> Iterator[BagSource]:
        """Open ``path`` (a rosbag2 directory, an ``.mcap`` or ``.db3`` file, a ROS 1 ``.bag``).

        Raises:
            BagNotFoundError: nothing at ``path``.
            BagFormatError: rosbags cannot open it.
            NoTransformTopicsError: it has neither ``tf_topic`` nor ``static_topic``.
            ImportError: rosbags is not installed (``pip install shmtf[bag]``).
        """
        try:
            from rosbags.highlevel import AnyReader
            from rosbags.typesys import Stores, get_typestore
        except ImportError as exc:
            raise ImportError(
                f"reading a bag needs rosbags: pip install 'shmtf[bag]' ({exc})"
            ) from exc
        p = Path(path)
        if not p.exists():
            raise BagNotFoundError(f"no bag at {str(p)!r}")
        reader_path = _reader_path(p)
        typestore = get_typestore(Stores.ROS2_JAZZY)
        try:
            reader = AnyReader([reader_path], default_typestore=typestore)
            reader.open()
        except Exception as exc:  # rosbags raises several kinds for a file it cannot read
            raise BagFormatError(f"cannot read bag {str(p)!r}: {_why(exc)}") from exc
        try:
            yield cls._select(p, reader, typestore, tf_topic, static_topic)
        finally:
            with contextlib.suppress(Exception):
                reader.close()

    @classmethod
    def _select(
        cls, p: Path, reader: Any, typestore: Any, tf_topic: str, static_topic: str
    ) -> BagSource:
        wanted = {tf_topic, static_topic}
        found = sorted({c.topic for c in reader.connections})
        conns, skipped = [], []
        for c in reader.connections:
            if c.topic not in wanted:
                continue
            if c.msgtype not in TF_MESSAGE_TYPES:
                skipped.append(f"topic {c.topic} has type {c.msgtype}, not {_TF_MESSAGE}: skipped")
                log.error("bag %s: %s", p, skipped[-1])
                continue
            conns.append(c)
        if not conns:
            raise NoTransformTopicsError(
                f"bag {str(p)!r} has no {tf_topic} or {static_topic} of type {_TF_MESSAGE} "
                f"(its topics: {', '.join(found) or 'none'}); name others with tf_topic= and "
                "static_topic= (--tf-topic, --static-topic)"
            )
        counts: dict[str, int] = {}
        for c in conns:
            counts[c.topic] = counts.get(c.topic, 0) + int(c.msgcount)
        return cls(
            p, tf_topic, static_topic, reader, conns, not reader.is2, typestore, counts, skipped
        )

    def records(self, *, statics_first: bool = False) -> Iterator[TfRecord]:
        """The transform messages in bag order; with ``statics_first``, the static topic's first.

        Reading stops at damage in the bag: :attr:`read_error` then holds the cause, and what
        came before it has been yielded.
        """
        if statics_first:
            statics = [c for c in self.connections if c.topic == self.static_topic]
            others = [c for c in self.connections if c.topic != self.static_topic]
            passes = [statics, others]
        else:
            passes = [self.connections]
        self.read_error = None
        for conns in passes:
            if conns:
                yield from self._read(conns)

    def feed(self, loader: Any) -> None:
        """Every transform message, in bag order, into ``loader`` (a ``shmtf._bagscan.Loader``).

        A rosbag2 bag's messages go from rosbags' generator to the loader's C loop with no
        Python step per message; a ROS 1 bag's are converted to CDR here first. Reading stops at
        damage in the bag, as :meth:`records` does (:attr:`read_error` says why).
        """
        if self.is_ros1:
            for rec in self.records():
                if rec.cdr is None:
                    loader.refuse(rec.static, rec.bag_time_ns, rec.why)
                else:
                    loader.add(rec.cdr, rec.static, rec.bag_time_ns)
            return
        self.read_error = None
        statics = tuple(c for c in self.connections if c.topic == self.static_topic)
        try:
            loader.feed(self.reader.messages(connections=self.connections), statics)
        except MemoryError:
            raise
        except Exception as exc:  # a truncated or damaged bag: keep what was read
            n = loader.result()["messages"]
            self.read_error = f"bag ends early after {n} transform messages: {_why(exc)}"

    def _read(self, conns: list[Any]) -> Iterator[TfRecord]:
        static_topic = self.static_topic
        gen = self.reader.messages(connections=conns)
        n = 0
        while True:
            try:
                conn, stamp, raw = next(gen)
            except StopIteration:
                return
            except Exception as exc:  # a truncated or damaged bag: keep what was read
                self.read_error = f"bag ends early after {n} transform messages: {_why(exc)}"
                return
            n += 1
            static = conn.topic == static_topic
            if not self.is_ros1:
                yield TfRecord(static, int(stamp), raw)
                continue
            try:
                cdr = self.typestore.ros1_to_cdr(raw, _TF_MESSAGE)
            except Exception as exc:  # rosbags' SerdeError and what its byte-level reader raises
                yield TfRecord(static, int(stamp), None, f"not a ROS 1 TFMessage: {_why(exc)}")
                continue
            yield TfRecord(static, int(stamp), cdr)

    def __enter__(self) -> BagSource:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        with contextlib.suppress(Exception):
            self.reader.close()


def _reader_path(p: Path) -> Path:
    """What AnyReader opens: a ROS 1 ``.bag`` file, or a rosbag2 directory.

    A lone ``.mcap`` or ``.db3`` file (a rosbag2 storage file without its ``metadata.yaml``) is
    opened through its directory when that directory holds the metadata.
    """
    if p.is_file() and p.suffix in {".mcap", ".db3"} and (p.parent / "metadata.yaml").exists():
        return p.parent
    return p


def _why(exc: BaseException) -> str:
    text = str(exc) or type(exc).__name__
    return text if len(text) <= 300 else text[:297] + "..."
