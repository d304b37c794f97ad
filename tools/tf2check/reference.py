"""A deliberately simple pure-Python model of tf2's ``BufferCore``, used as a test oracle.

What it models: ``tf2::BufferCore`` of ROS 2 Jazzy (ros2/geometry2, branch ``jazzy``, tf2 0.36.x)
as seen through ``tf2_py``: ``setTransform``, ``clear``, ``lookupTransform`` (both the simple and
the "full" form with a fixed frame), ``canTransform``, ``allFramesAsString`` and
``allFramesAsYAML``. It follows the behaviour described in ``/work/shared/TF2-FACTS.md`` and, where
that file is silent, the behaviour read from tf2's source (``tf2/src/buffer_core.cpp``,
``tf2/src/cache.cpp``, ``tf2/src/static_cache.cpp``, ``tf2/src/time.cpp`` and the Bullet-derived
``tf2/LinearMath`` headers). It was written for this project; no tf2 code is copied, only the
error-message texts that shmtf must reproduce.

How it is built, on purpose slow and obvious:

* Each frame has an integer id, allocated child first, then parent, on every ``set_transform``
  that passes the argument checks (id 0 is ``NO_PARENT``). A frame known only as a parent has an id
  but no cache.
* A dynamic frame's cache is a Python list of samples kept sorted newest first (tf2 keeps it in the
  same order), with a sorted insert, a prune before the insert and the ``TF_OLD_DATA`` check.
  A static frame's cache holds one sample.
* Lookups walk from the source frame to the root, then from the target frame towards that root,
  accumulating quaternions and translations with the same formulas as tf2, in plain Python floats.
* Every rotation goes through a rotation matrix on its way in (``setTransform`` builds a
  ``tf2::Transform``) and on its way out (``lookupTransform`` fills a ``tf2::Transform`` and reads
  its quaternion back). ``setTransformImpl`` runs its NaN and normalisation checks on the
  quaternion read back from that matrix, and that is the quaternion stored: any finite non-zero
  quaternion is accepted (normalised), zero reads back as NaN and gets both tags, and one whose
  squared norm overflows reads back as the identity.
* ``TimeCache::insertData`` drops a sample only when it is an exact copy (``==`` on stamp,
  rotation, translation and parent) of one stored at its stamp; any other sample at an existing
  stamp goes in front of those that share its stamp (the list is newest first), and
  ``findClosest`` then picks among them exactly as tf2 does.

Times are integer nanoseconds; ``0`` means "latest common time" in lookups.
"""

from __future__ import annotations

import math
import operator
from dataclasses import dataclass

MAX_GRAPH_DEPTH = 1000
DEFAULT_CACHE_TIME_NS = 10_000_000_000
QUATERNION_NORMALIZATION_TOLERANCE = 10e-3

LOOP_HEADER = "The tf tree is invalid because it contains a loop."

NAN = float("nan")
INF = float("inf")

Vec = tuple[float, float, float]
Quat = tuple[float, float, float, float]  # x, y, z, w
Mat = tuple[Vec, Vec, Vec]  # rows


# --------------------------------------------------------------------------------------------
# Exceptions: the same names and hierarchy as tf2_py.


class TransformException(Exception):
    """Base of all tf2 lookup errors."""


class LookupException(TransformException):
    """Unknown frame, or a loop in the tree."""


class ConnectivityException(TransformException):
    """Frames in two unconnected trees."""


class ExtrapolationException(TransformException):
    """Requested time outside the stored data."""


class InvalidArgumentException(TransformException):
    """Empty frame id or frame id with a leading slash."""


class TimeoutException(TransformException):
    """Timed out waiting for a transform."""


# --------------------------------------------------------------------------------------------
# Float helpers that behave like C++ doubles where Python would raise.


def _div(a: float, b: float) -> float:
    """Return a / b with IEEE semantics (inf or nan on division by zero)."""
    if b == 0.0:
        if a == 0.0 or math.isnan(a):
            return NAN
        return math.copysign(INF, a) * math.copysign(1.0, b)
    return a / b


def _acos(x: float) -> float:
    """Return acos(x) with x clamped to [-1, 1], as tf2Acos (LinearMath/Scalar.h) does."""
    if math.isnan(x):
        return NAN
    return math.acos(min(1.0, max(-1.0, x)))


def _sqrt(x: float) -> float:
    """Return sqrt(x), or nan for negative x as C's sqrt does."""
    if math.isnan(x) or x < 0.0:
        return NAN
    return math.sqrt(x)


def _sin(x: float) -> float:
    if math.isnan(x) or math.isinf(x):
        return NAN
    return math.sin(x)


# --------------------------------------------------------------------------------------------
# Quaternion and matrix math, written out term by term like tf2's LinearMath.


def quat_mul(a: Quat, b: Quat) -> Quat:
    """Hamilton product a * b."""
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return (
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by + ay * bw + az * bx - ax * bz,
        aw * bz + az * bw + ax * by - ay * bx,
        aw * bw - ax * bx - ay * by - az * bz,
    )


def quat_inverse(q: Quat) -> Quat:
    """Conjugate, which is tf2's Quaternion::inverse."""
    return (-q[0], -q[1], -q[2], q[3])


def quat_rotate(q: Quat, v: Vec) -> Vec:
    """Rotate v by q as tf2's quatRotate: vector part of (q * v) * q^-1."""
    qx, qy, qz, qw = q
    vx, vy, vz = v
    # q * (v, 0)
    t = (
        qw * vx + qy * vz - qz * vy,
        qw * vy + qz * vx - qx * vz,
        qw * vz + qx * vy - qy * vx,
        -qx * vx - qy * vy - qz * vz,
    )
    r = quat_mul(t, quat_inverse(q))
    return (r[0], r[1], r[2])


def quat_dot(a: Quat, b: Quat) -> float:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2] + a[3] * b[3]


def slerp(q1: Quat, q2: Quat, t: float) -> Quat:
    """Spherical interpolation along the shortest arc, as tf2's Quaternion::slerp."""
    s = _sqrt(quat_dot(q1, q1) * quat_dot(q2, q2))
    d12 = quat_dot(q1, q2)
    if d12 < 0:  # noqa: SIM108
        half_angle = _acos(_div(-d12, s))
    else:
        half_angle = _acos(_div(d12, s))
    # tf2 computes angleShortestPath (2 * acos) and halves it again; both steps are exact.
    theta = half_angle
    if theta == 0.0:
        return q1
    d = _div(1.0, _sin(theta))
    s0 = _sin((1.0 - t) * theta)
    s1 = _sin(t * theta)
    sign = -1.0 if d12 < 0 else 1.0
    return tuple((q1[i] * s0 + sign * q2[i] * s1) * d for i in range(4))  # type: ignore[return-value]


def quat_to_matrix(q: Quat) -> Mat:
    """Rotation matrix of q, as tf2's Matrix3x3::setRotation (which normalises)."""
    x, y, z, w = q
    d = x * x + y * y + z * z + w * w
    s = _div(2.0, d)
    xs, ys, zs = x * s, y * s, z * s
    wx, wy, wz = w * xs, w * ys, w * zs
    xx, xy, xz = x * xs, x * ys, x * zs
    yy, yz, zz = y * ys, y * zs, z * zs
    return (
        (1.0 - (yy + zz), xy - wz, xz + wy),
        (xy + wz, 1.0 - (xx + zz), yz - wx),
        (xz - wy, yz + wx, 1.0 - (xx + yy)),
    )


def matrix_to_quat(m: Mat) -> Quat:
    """Quaternion of a rotation matrix, as tf2's Matrix3x3::getRotation."""
    trace = m[0][0] + m[1][1] + m[2][2]
    temp = [0.0, 0.0, 0.0, 0.0]
    if trace > 0.0:
        s = _sqrt(trace + 1.0)
        temp[3] = s * 0.5
        s = _div(0.5, s)
        temp[0] = (m[2][1] - m[1][2]) * s
        temp[1] = (m[0][2] - m[2][0]) * s
        temp[2] = (m[1][0] - m[0][1]) * s
    else:
        if m[0][0] < m[1][1]:  # noqa: SIM108
            i = 2 if m[1][1] < m[2][2] else 1
        else:
            i = 2 if m[0][0] < m[2][2] else 0
        j = (i + 1) % 3
        k = (i + 2) % 3
        s = _sqrt(m[i][i] - m[j][j] - m[k][k] + 1.0)
        temp[i] = s * 0.5
        s = _div(0.5, s)
        temp[3] = (m[k][j] - m[j][k]) * s
        temp[j] = (m[j][i] + m[i][j]) * s
        temp[k] = (m[k][i] + m[i][k]) * s
    return (temp[0], temp[1], temp[2], temp[3])


def through_matrix(q: Quat) -> Quat:
    """Quaternion -> matrix -> quaternion, which every tf2 rotation goes through."""
    return matrix_to_quat(quat_to_matrix(q))


def mat_mul(a: Mat, b: Mat) -> Mat:
    return tuple(
        tuple(sum(a[r][k] * b[k][c] for k in range(3)) for c in range(3)) for r in range(3)
    )  # type: ignore[return-value]


def mat_vec(a: Mat, v: Vec) -> Vec:
    return tuple(a[r][0] * v[0] + a[r][1] * v[1] + a[r][2] * v[2] for r in range(3))  # type: ignore[return-value]


# --------------------------------------------------------------------------------------------
# Time formatting, as tf2::displayTimePoint and tf2::durationToSec.


def _int32(v: int) -> int:
    """``static_cast<int32_t>`` of an int64 on the compilers tf2 is built with (modular)."""
    return (v + 2**31) % 2**32 - 2**31


def duration_to_sec(ns: int) -> float:
    """Seconds as tf2::durationToSec: int32 seconds plus 1e-9 * int32 remaining nanoseconds.

    In integers throughout, as tf2 (a float ``fmod`` of an epoch-scale stamp would round the
    nanoseconds and could print a second early). C++ ``%`` and ``/`` truncate towards zero.
    """
    rem = abs(ns) % 1_000_000_000
    nsec = rem if ns >= 0 else -rem
    sec = _int32((ns - nsec) // 1_000_000_000)  # exact: ns - nsec is a multiple of 1e9
    return float(sec) + 1e-9 * float(nsec)


def display_time(ns: int) -> str:
    """A time point printed as tf2 prints it in messages: seconds with 6 decimals."""
    return f"{duration_to_sec(ns):.6f}"


# --------------------------------------------------------------------------------------------
# Caches.


@dataclass
class Sample:
    """One stored transform: child frame pose in its parent frame at a stamp."""

    stamp: int
    rotation: Quat
    translation: Vec
    parent: int
    child: int

    def same_as(self, other: Sample) -> bool:
        return (
            self.stamp == other.stamp
            and self.rotation == other.rotation
            and self.translation == other.translation
            and self.parent == other.parent
            and self.child == other.child
        )


class DynamicCache:
    """Time-ordered samples of one dynamic frame, newest first (like tf2's TimeCache)."""

    is_static = False

    def __init__(self, cache_time_ns: int) -> None:
        self.cache_time_ns = cache_time_ns
        self.samples: list[Sample] = []  # newest first

    def latest_stamp(self) -> int:
        return self.samples[0].stamp if self.samples else 0

    def oldest_stamp(self) -> int:
        return self.samples[-1].stamp if self.samples else 0

    def length(self) -> int:
        return len(self.samples)

    def latest_time_and_parent(self) -> tuple[int, int]:
        if not self.samples:
            return (0, 0)
        return (self.samples[0].stamp, self.samples[0].parent)

    def prune(self) -> None:
        newest = self.latest_stamp()
        while self.samples and self.samples[-1].stamp + self.cache_time_ns < newest:
            self.samples.pop()

    def insert(self, new: Sample) -> str:
        """TimeCache::insertData: return 'stored', 'TF_DUPLICATE' (an exact copy, dropped; tf2
        still returns true) or 'TF_OLD_DATA' (tf2 returns false)."""
        newest = self.latest_stamp()  # taken before the prune, as tf2 does
        self.prune()
        if self.samples and new.stamp < newest - self.cache_time_ns:
            return "TF_OLD_DATA"
        # The first element whose stamp is <= the new stamp (the list is newest first).
        pos = 0
        while pos < len(self.samples) and self.samples[pos].stamp > new.stamp:
            pos += 1
        # Among the samples at that stamp, an exact copy means nothing to insert.
        same = pos
        while same < len(self.samples) and self.samples[same].stamp == new.stamp:
            if self.samples[same].same_as(new):
                return "TF_DUPLICATE"
            same += 1
        self.samples.insert(pos, new)
        return "stored"

    def clear(self) -> None:
        self.samples = []

    def find_closest(self, time: int) -> tuple[list[Sample], str | None]:  # noqa: PLR0911 (tf2 findClosest's returns)
        """Return ([], error text or None), ([one]) or ([older, newer]) around ``time``."""
        if not self.samples:
            return [], None  # tf2 sets no message for an empty cache
        if time == 0:
            return [self.samples[0]], None
        if len(self.samples) == 1:
            only = self.samples[0]
            if only.stamp == time:
                return [only], None
            return [], (
                f"Lookup would require extrapolation at time {display_time(time)}, "
                f"but only time {display_time(only.stamp)} is in the buffer"
            )
        latest = self.samples[0].stamp
        earliest = self.samples[-1].stamp
        if time == latest:
            return [self.samples[0]], None
        if time == earliest:
            return [self.samples[-1]], None
        if time > latest:
            return [], (
                "Lookup would require extrapolation into the future.  Requested time "
                f"{display_time(time)} but the latest data is at time {display_time(latest)}"
            )
        if time < earliest:
            return [], (
                "Lookup would require extrapolation into the past.  Requested time "
                f"{display_time(time)} but the earliest data is at time {display_time(earliest)}"
            )
        i = 0
        while self.samples[i].stamp > time:
            i += 1
        return [self.samples[i], self.samples[i - 1]], None

    def get_data(self, time: int) -> tuple[Sample | None, str | None]:
        found, err = self.find_closest(time)
        if not found:
            return None, err
        if len(found) == 1:
            s = found[0]
            return Sample(s.stamp, s.rotation, s.translation, s.parent, s.child), None
        older, newer = found
        if older.parent != newer.parent:
            return Sample(
                older.stamp, older.rotation, older.translation, older.parent, older.child
            ), None
        if newer.stamp == older.stamp:
            return Sample(
                newer.stamp, newer.rotation, newer.translation, newer.parent, newer.child
            ), None
        ratio = float(time - older.stamp) / float(newer.stamp - older.stamp)
        keep = 1.0 - ratio
        translation = tuple(
            keep * older.translation[i] + ratio * newer.translation[i] for i in range(3)
        )
        rotation = slerp(older.rotation, newer.rotation, ratio)
        return Sample(older.stamp, rotation, translation, older.parent, older.child), None  # type: ignore[arg-type]

    def get_parent(self, time: int) -> tuple[int, str | None]:
        found, err = self.find_closest(time)
        if not found:
            return 0, err
        return found[0].parent, None


class StaticCache:
    """The single sample of a static frame; valid at every time (like tf2's StaticCache)."""

    is_static = True

    def __init__(self) -> None:
        self.sample: Sample | None = None

    def latest_stamp(self) -> int:
        return 0

    def oldest_stamp(self) -> int:
        return 0

    def length(self) -> int:
        return 1

    def latest_time_and_parent(self) -> tuple[int, int]:
        assert self.sample is not None
        return (0, self.sample.parent)

    def insert(self, new: Sample) -> str:
        self.sample = new
        return "stored"

    def clear(self) -> None:
        pass  # tf2 keeps static data on clear()

    def get_data(self, time: int) -> tuple[Sample | None, str | None]:
        s = self.sample
        assert s is not None
        return Sample(time, s.rotation, s.translation, s.parent, s.child), None

    def get_parent(self, time: int) -> tuple[int, str | None]:
        assert self.sample is not None
        return self.sample.parent, None


# --------------------------------------------------------------------------------------------
# The buffer.


Cache = DynamicCache | StaticCache
"""A frame's storage: tf2's TimeCache or StaticCache."""


@dataclass
class RefTransform:
    """Result of a lookup: maps points in ``child_frame_id`` (source) into ``frame_id`` (target)."""

    translation: Vec
    rotation: Quat  # x, y, z, w
    stamp_ns: int
    frame_id: str
    child_frame_id: str


class _Accum:
    """Accumulates the two half-chains of a lookup, as tf2's TransformAccum."""

    def __init__(self) -> None:
        self.sample: Sample | None = None
        self.source_q: Quat = (0.0, 0.0, 0.0, 1.0)
        self.source_v: Vec = (0.0, 0.0, 0.0)
        self.target_q: Quat = (0.0, 0.0, 0.0, 1.0)
        self.target_v: Vec = (0.0, 0.0, 0.0)
        self.result_q: Quat = (0.0, 0.0, 0.0, 1.0)
        self.result_v: Vec = (0.0, 0.0, 0.0)
        self.time = 0

    def gather(self, cache: Cache, time: int) -> tuple[int, str | None]:
        sample, err = cache.get_data(time)
        if sample is None:
            return 0, err
        self.sample = sample
        return sample.parent, None

    def accum(self, source: bool) -> None:
        st = self.sample
        assert st is not None
        if source:
            v = quat_rotate(st.rotation, self.source_v)
            self.source_v = (
                v[0] + st.translation[0],
                v[1] + st.translation[1],
                v[2] + st.translation[2],
            )
            self.source_q = quat_mul(st.rotation, self.source_q)
        else:
            v = quat_rotate(st.rotation, self.target_v)
            self.target_v = (
                v[0] + st.translation[0],
                v[1] + st.translation[1],
                v[2] + st.translation[2],
            )
            self.target_q = quat_mul(st.rotation, self.target_q)

    def finalize(self, ending: str, time: int) -> None:
        if ending == "target_parent_of_source":
            self.result_v = self.source_v
            self.result_q = self.source_q
        elif ending == "source_parent_of_target":
            inv_q = quat_inverse(self.target_q)
            neg = (-self.target_v[0], -self.target_v[1], -self.target_v[2])
            self.result_v = quat_rotate(inv_q, neg)
            self.result_q = inv_q
        elif ending == "full_path":
            inv_q = quat_inverse(self.target_q)
            neg = (-self.target_v[0], -self.target_v[1], -self.target_v[2])
            inv_v = quat_rotate(inv_q, neg)
            rv = quat_rotate(inv_q, self.source_v)
            self.result_v = (rv[0] + inv_v[0], rv[1] + inv_v[1], rv[2] + inv_v[2])
            self.result_q = quat_mul(inv_q, self.source_q)
        self.time = time


class _ParentAccum:
    """Only follows parents, as tf2's CanTransformAccum."""

    def gather(self, cache: Cache, time: int) -> tuple[int, str | None]:
        return cache.get_parent(time)

    def accum(self, source: bool) -> None:
        pass

    def finalize(self, ending: str, time: int) -> None:
        pass


class _WalkError(Exception):
    def __init__(self, kind: type[TransformException], message: str) -> None:
        super().__init__(message)
        self.kind = kind
        self.message = message


def _strip_slash(name: str) -> str:
    return name[1:] if name.startswith("/") else name


class ReferenceBufferCore:
    """Pure-Python tf2 BufferCore. See the module docstring for what it models."""

    def __init__(self, cache_time_ns: int = DEFAULT_CACHE_TIME_NS) -> None:
        self.cache_time_ns = cache_time_ns
        self.names: list[str] = ["NO_PARENT"]
        self.ids: dict[str, int] = {"NO_PARENT": 0}
        self.caches: list[DynamicCache | StaticCache | None] = [None]
        self.authority: dict[int, str] = {}
        self.counters: dict[str, int] = {}

    # -- frame ids ------------------------------------------------------------------------

    def _lookup_or_insert(self, name: str) -> int:
        if name not in self.ids:
            self.ids[name] = len(self.names)
            self.names.append(name)
            self.caches.append(None)
        return self.ids[name]

    def _cache(self, frame: int) -> Cache | None:
        return self.caches[frame] if 0 <= frame < len(self.caches) else None

    def _count(self, tag: str) -> None:
        self.counters[tag] = self.counters.get(tag, 0) + 1

    # -- writing --------------------------------------------------------------------------

    def set_transform(
        self,
        parent: str,
        child: str,
        stamp_ns: int,
        translation: Vec,
        rotation: Quat,
        static: bool = False,
        authority: str = "",
    ) -> bool:
        """Store a transform of ``child`` in ``parent``; return tf2's setTransform result.

        The tags of the checks that failed (all of them, as tf2 logs each) are counted in
        ``self.counters``; so are 'stored', 'TF_DUPLICATE' and 'TF_OLD_DATA'. ``last_tags`` holds
        the tags of this call.
        """
        stamp_ns = operator.index(stamp_ns)  # refuses floats with TypeError
        parent = _strip_slash(parent)
        child = _strip_slash(child)
        translation = tuple(float(v) for v in translation)  # type: ignore[assignment]
        raw_q = tuple(float(v) for v in rotation)
        # tf2::Transform keeps the rotation as a matrix; the checks and the store see its read-back.
        checked_q = stored_q = through_matrix(raw_q)  # type: ignore[arg-type]

        tags = []
        if child == parent:
            tags.append("TF_SELF_TRANSFORM")
        if child == "":
            tags.append("TF_NO_CHILD_FRAME_ID")
        if parent == "":
            tags.append("TF_NO_FRAME_ID")
        if any(math.isnan(v) for v in translation) or any(math.isnan(v) for v in checked_q):
            tags.append("TF_NAN_INPUT")
        norm2 = (
            checked_q[3] * checked_q[3]
            + checked_q[0] * checked_q[0]
            + checked_q[1] * checked_q[1]
            + checked_q[2] * checked_q[2]
        )
        if not abs(norm2 - 1.0) < QUATERNION_NORMALIZATION_TOLERANCE:
            tags.append("TF_DENORMALIZED_QUATERNION")
        if tags:
            for tag in tags:
                self._count(tag)
            self.last_tags = tags
            return False

        child_id = self._lookup_or_insert(child)
        cache = self.caches[child_id]
        if cache is None or cache.is_static != static:
            cache = StaticCache() if static else DynamicCache(self.cache_time_ns)
            self.caches[child_id] = cache
        parent_id = self._lookup_or_insert(parent)
        result = cache.insert(Sample(stamp_ns, stored_q, translation, parent_id, child_id))  # type: ignore[arg-type]
        self._count(result)
        self.last_tags = [result]
        if result == "TF_OLD_DATA":
            return False
        self.authority[child_id] = authority
        return True

    def clear(self) -> None:
        """Drop the history of every dynamic frame; static frames and frame ids stay."""
        for cache in self.caches[1:]:
            if cache is not None:
                cache.clear()

    # -- frame id validation ----------------------------------------------------------------

    def _validate(self, argument: str, name: str) -> int:
        """Validate a frame id for lookupTransform, raising tf2's exceptions."""
        if name == "":
            raise InvalidArgumentException(
                f'Invalid argument "{name}" passed to {argument} - in tf2 frame_ids cannot be empty'
            )
        if name.startswith("/"):
            raise InvalidArgumentException(
                f'Invalid argument "{name}" passed to {argument} - in tf2 frame_ids cannot start '
                "with a '/'"
            )
        frame = self.ids.get(name, 0)
        if frame == 0:
            raise LookupException(f'"{name}" passed to {argument} does not exist. ')
        return frame

    def _validate_quiet(self, argument: str, name: str) -> tuple[int, str]:
        """Validate a frame id for canTransform: (id, '') or (0, message)."""
        if name == "":
            rationale = "in tf2 frame_ids cannot be empty"
        elif name.startswith("/"):
            rationale = "in tf2 frame_ids cannot start with a '/'"
        else:
            frame = self.ids.get(name, 0)
            if frame != 0:
                return frame, ""
            rationale = "frame does not exist"
        return 0, f'Invalid frame ID "{name}" passed to {argument} - {rationale}'

    # -- text outputs ---------------------------------------------------------------------

    def all_frames_as_string(self) -> str:
        lines = []
        for frame in range(1, len(self.caches)):
            cache = self.caches[frame]
            if cache is None:
                continue
            sample, _ = cache.get_data(0)
            parent = sample.parent if sample is not None else 0
            lines.append(f"Frame {self.names[frame]} exists with parent {self.names[parent]}.\n")
        return "".join(lines)

    def all_frames_as_yaml(self) -> str:
        if len(self.caches) == 1:
            return "[]"
        out = []
        for frame in range(1, len(self.caches)):
            cache = self.caches[frame]
            if cache is None:
                continue
            sample, _ = cache.get_data(0)
            if sample is None:
                continue
            authority = self.authority.get(frame, "no recorded authority")
            span = cache.latest_stamp() - cache.oldest_stamp()
            rate = (cache.length() * 1e9) / (span if span > 100_000 else 100_000)
            out.append(f"{self.names[frame]}: \n")
            out.append(f"  parent: '{self.names[sample.parent]}'\n")
            out.append(f"  broadcaster: '{authority}'\n")
            out.append(f"  rate: {rate:.3f}\n")
            out.append(f"  most_recent_transform: {display_time(cache.latest_stamp())}\n")
            out.append(f"  oldest_transform: {display_time(cache.oldest_stamp())}\n")
            out.append(f"  buffer_length: {duration_to_sec(span):.3f}\n")
        return "".join(out)

    def _loop_message(self) -> str:
        return LOOP_HEADER + "\n" + self.all_frames_as_string() + "\n"

    def _connectivity_message(self, source: int, target: int) -> str:
        return (
            f"Could not find a connection between '{self.names[target]}' and "
            f"'{self.names[source]}' because they are not part of the same tree."
            "Tf has two or more unconnected trees."
        )

    # -- the two walks ----------------------------------------------------------------------

    def latest_common_time(self, target: int, source: int) -> int:
        """tf2's getLatestCommonTime; raises _WalkError on a loop or no connection."""
        if source == target:
            cache = self._cache(source)
            return cache.latest_stamp() if cache is not None else 0

        chain: list[tuple[int, int]] = []  # (latest stamp, parent) of each frame from source
        frame = source
        depth = 0
        common = None  # None stands for TimePoint::max()
        while frame != 0:
            cache = self._cache(frame)
            if cache is None:
                break
            latest, parent = cache.latest_time_and_parent()
            if parent == 0:
                break
            if latest != 0:
                common = latest if common is None else min(common, latest)
            chain.append((latest, parent))
            frame = parent
            if frame == target:
                return 0 if common is None else common
            depth += 1
            if depth > MAX_GRAPH_DEPTH:
                raise _WalkError(LookupException, self._loop_message())

        frame = target
        depth = 0
        common = None
        common_parent = 0
        while True:
            cache = self._cache(frame)
            if cache is None:
                break
            latest, parent = cache.latest_time_and_parent()
            if parent == 0:
                break
            if latest != 0:
                common = latest if common is None else min(common, latest)
            if any(p == parent for _, p in chain):
                common_parent = parent
                break
            frame = parent
            if frame == source:
                return 0 if common is None else common
            depth += 1
            if depth > MAX_GRAPH_DEPTH:
                raise _WalkError(LookupException, self._loop_message())

        if common_parent == 0:
            raise _WalkError(ConnectivityException, self._connectivity_message(source, target))

        for latest, parent in chain:
            if latest != 0:
                common = latest if common is None else min(common, latest)
            if parent == common_parent:
                break
        return 0 if common is None else common

    def _walk(self, f: _Accum | _ParentAccum, time: int, target: int, source: int) -> None:
        """tf2's walkToTopParent; raises _WalkError, else calls f.finalize."""
        if source == target:
            f.finalize("identity", time)
            return
        if time == 0:
            time = self.latest_common_time(target, source)

        frame = source
        top_parent = frame
        depth = 0
        source_error = ""
        extrapolation_might_have_occurred = False
        while frame != 0:
            cache = self._cache(frame)
            if cache is None:
                top_parent = frame
                break
            parent, err = f.gather(cache, time)
            if parent == 0:
                top_parent = frame
                extrapolation_might_have_occurred = True
                source_error = err or ""
                break
            if frame == target:
                f.finalize("target_parent_of_source", time)
                return
            f.accum(True)
            top_parent = frame
            frame = parent
            depth += 1
            if depth > MAX_GRAPH_DEPTH:
                raise _WalkError(LookupException, self._loop_message())

        suffix = (
            f", when looking up transform from frame [{self.names[source]}] "
            f"to frame [{self.names[target]}]"
        )
        frame = target
        depth = 0
        while frame != top_parent:
            cache = self._cache(frame)
            if cache is None:
                break
            parent, err = f.gather(cache, time)
            if parent == 0:
                raise _WalkError(ExtrapolationException, (err or "") + suffix)
            if frame == source:
                f.finalize("source_parent_of_target", time)
                return
            f.accum(False)
            frame = parent
            depth += 1
            if depth > MAX_GRAPH_DEPTH:
                raise _WalkError(LookupException, self._loop_message())

        if frame != top_parent:
            if extrapolation_might_have_occurred:
                raise _WalkError(ExtrapolationException, source_error + suffix)
            raise _WalkError(ConnectivityException, self._connectivity_message(source, target))
        f.finalize("full_path", time)

    # -- lookups --------------------------------------------------------------------------

    def _lookup_impl(self, target: str, source: str, time: int) -> tuple[Vec, Quat, int]:
        """(translation, quaternion before the matrix round trip, stamp) of a lookup."""
        if target == source:
            if time == 0:
                cache = self._cache(self.ids.get(target, 0))
                stamp = cache.latest_stamp() if cache is not None else time
            else:
                stamp = time
            return (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0), stamp
        target_id = self._validate("lookupTransform argument target_frame", target)
        source_id = self._validate("lookupTransform argument source_frame", source)
        accum = _Accum()
        try:
            self._walk(accum, time, target_id, source_id)
        except _WalkError as e:
            raise e.kind(e.message) from None
        return accum.result_v, accum.result_q, accum.time

    def lookup(self, target: str, source: str, time: int) -> RefTransform:
        """tf2 lookupTransform(target, source, time): maps source-frame points into target."""
        time = operator.index(time)  # refuses floats with TypeError
        v, q, stamp = self._lookup_impl(target, source, time)
        return RefTransform(v, through_matrix(q), stamp, target, source)

    def lookup_full(
        self, target: str, target_time: int, source: str, source_time: int, fixed: str
    ) -> RefTransform:
        """tf2 lookupTransform(target, target_time, source, source_time, fixed_frame)."""
        target_time = operator.index(target_time)
        source_time = operator.index(source_time)
        self._validate("lookupTransform argument target_frame", target)
        self._validate("lookupTransform argument source_frame", source)
        self._validate("lookupTransform argument fixed_frame", fixed)
        v1, q1, _ = self._lookup_impl(fixed, source, source_time)
        v2, q2, stamp = self._lookup_impl(target, fixed, target_time)
        m1 = quat_to_matrix(q1)
        m2 = quat_to_matrix(q2)
        basis = mat_mul(m2, m1)
        o = mat_vec(m2, v1)
        origin = (o[0] + v2[0], o[1] + v2[1], o[2] + v2[2])
        return RefTransform(origin, matrix_to_quat(basis), stamp, target, source)

    def can_transform(self, target: str, source: str, time: int) -> tuple[bool, str]:
        """tf2 canTransform with an error string, as tf2_py's can_transform_core."""
        if target == source:
            return True, ""
        target_id, err = self._validate_quiet("canTransform argument target_frame", target)
        if target_id == 0:
            return False, err
        source_id, err = self._validate_quiet("canTransform argument source_frame", source)
        if source_id == 0:
            return False, err
        return self._can_transform_internal(target_id, source_id, time)

    def can_transform_full(
        self, target: str, target_time: int, source: str, source_time: int, fixed: str
    ) -> tuple[bool, str]:
        ids = []
        for argument, name in (
            ("canTransform argument target_frame", target),
            ("canTransform argument source_frame", source),
            ("canTransform argument fixed_frame", fixed),
        ):
            frame, err = self._validate_quiet(argument, name)
            if frame == 0:
                return False, err
            ids.append(frame)
        target_id, source_id, fixed_id = ids
        ok, err = self._can_transform_internal(target_id, fixed_id, target_time)
        if not ok:
            return ok, err
        return self._can_transform_internal(fixed_id, source_id, source_time)

    def _can_transform_internal(self, target: int, source: int, time: int) -> tuple[bool, str]:
        if target == source:
            return True, ""
        try:
            self._walk(_ParentAccum(), time, target, source)
        except _WalkError as e:
            return False, e.message
        return True, ""
