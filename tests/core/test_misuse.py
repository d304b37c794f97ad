"""The C core survives misuse (issue 12): each case runs in a child process and fails on a crash.

* stamps a ``builtin_interfaces/Time`` cannot carry: refused by the store (``ValueError``, or a
  counted ``TF_MALFORMED_MESSAGE`` on the CDR path (a nanosec field
  past 10^9 carrying the seconds past 2^31 - 1)), and at lookup time with tf2's kind of error;
  the window arithmetic at the ends of the range that remains;
* capacities and cache times past what the format and a ``Duration`` carry;
* ``_core.Reader`` / ``_core.Writer`` whose ``__init__`` failed or ran twice;
* frame names that are ``str`` subclasses running Python code inside the core's name lookup;
* authorities that are not ``str`` or not UTF-8;
* a writer attached to a damaged segment.
"""

from __future__ import annotations

import pytest
from support.misuse import child_output

import shmtf._core  # noqa: F401  (a broken build fails here, never skips)

S = 1_000_000_000
STAMP_MIN = -(2**31) * S  # builtin_interfaces/Time: int32 sec, nanosec < 10^9
STAMP_MAX = (2**31 - 1) * S + S - 1
INT64_MAX, INT64_MIN = 2**63 - 1, -(2**63)


# ------------------------------------------------------------------------------ stamps: the store

OUT_OF_RANGE = [INT64_MAX, INT64_MIN, STAMP_MAX + 1, STAMP_MIN - 1, 2**62 + 1, -(2**62) - 1, 2**64]


@pytest.mark.parametrize("stamp", OUT_OF_RANGE)
def test_store_refuses_a_stamp_a_ros_time_cannot_carry_with_value_error(stamp):
    out = child_output(f"""
        from support.store import unique_name
        from shmtf.writer import TransformStore
        store = TransformStore.create(unique_name(), max_frames=8, ring_capacity=8,
                                      name_capacity=16, heartbeat_hz=0)
        try:
            store.set_transform("map", "odom", 5, (0, 0, 0), (0, 0, 0, 1))
            for static in (False, True):
                try:
                    store.set_transform("map", "odom", {stamp}, (1, 0, 0), (0, 0, 0, 1),
                                        static=static)
                    print("accepted")
                except ValueError as exc:
                    print("ValueError", "builtin_interfaces/Time" in str(exc))
            print("samples", [s[0] for s in _core.Reader(store._mapping.map).samples("odom")])
        finally:
            store.close()
            store.unlink()
    """)
    assert out == ["ValueError True", "ValueError True", "samples [5]"]


def test_store_prunes_and_refuses_old_data_exactly_at_both_ends_of_the_range():
    """store.c's window tests at the extremes: no overflow, tf2's rules (cache 10 s)."""
    out = child_output(f"""
        from support.store import unique_name
        from shmtf.writer import TransformStore
        store = TransformStore.create(unique_name(), max_frames=8, ring_capacity=8,
                                      name_capacity=16, heartbeat_hz=0)
        reader = _core.Reader(store._mapping.map)
        def put(stamp):
            return store.set_transform("map", "odom", stamp, (1, 0, 0), (0, 0, 0, 1))
        try:
            print(put({STAMP_MAX}), put({STAMP_MIN}), put({STAMP_MAX - 10 * S}),
                  put({STAMP_MAX - 10 * S - 1}))
            print([s[0] for s in reader.samples("odom")])
            store.clear()
            print(put({STAMP_MIN}), put(5), put(6), [s[0] for s in reader.samples("odom")])
            store.clear()
            print(put({STAMP_MIN}), put({STAMP_MIN + 10 * S}),
                  [s[0] for s in reader.samples("odom")])
        finally:
            store.close()
            store.unlink()
    """)
    assert out == [
        "True False True False",
        str([STAMP_MAX - 10 * S, STAMP_MAX]),
        "True True True [5, 6]",  # 6's insert prunes STAMP_MIN (pruning comes first, as in tf2)
        str(f"True True {[STAMP_MIN, STAMP_MIN + 10 * S]}"),
    ]


def test_writer_core_refuses_out_of_range_stamps_and_counts_them_from_cdr():
    """_core.Writer.set_transform raises ValueError; a CDR stamp past the range is counted."""
    out = child_output(f"""
        mem = mmap.mmap(-1, _core.segment_size(8, 16, 8))
        _core.format(mem, max_frames=8, ring_capacity=8, name_capacity=16,
                     cache_time_ns=10 * 10**9, incarnation=1, pid=1, created_ns=0)
        w = _core.Writer(mem)
        for stamp in ({INT64_MAX}, {STAMP_MIN - 1}, 2**70):
            try:
                w.set_transform("a", "b", stamp, 0., 0., 0., 0., 0., 0., 1., False, "")
                print("accepted")
            except ValueError as exc:
                print("ValueError")
        # a TFMessage whose nanosec field (uint32) carries the seconds past 2^31 - 1
        msg = tfmessage((2**31 - 1, 2**32 - 1, "a", "b"), (2**31 - 1, 999_999_999, "a", "b"))
        rejects = []
        print("stored", w.ingest_cdr(msg, False, "", rejects), [r[0] for r in rejects])
        print(_core.REASONS[rejects[0][0]], w.header()["rejected"]["TF_MALFORMED_MESSAGE"])
        print([s[0] for s in _core.Reader(mem).samples("b")])
    """)
    assert out[:3] == ["ValueError"] * 3
    assert out[3].startswith("stored 1 ")
    assert out[4] == "TF_MALFORMED_MESSAGE 1"
    assert out[5] == f"[{STAMP_MAX}]"


# ------------------------------------------------------------------------------ stamps: lookups


@pytest.mark.parametrize("time", [INT64_MAX, INT64_MIN, STAMP_MAX + 1, STAMP_MIN - 1, 2**64])
def test_lookup_at_a_time_a_ros_time_cannot_carry_raises_invalid_argument(time):
    """tf2's kind of error: InvalidArgumentException (a TransformException); canTransform: False."""
    out = child_output(f"""
        import numpy as np
        from shmtf.errors import InvalidArgumentException
        mem = golden()
        r = _core.Reader(mem)
        calls = {{
            "lookup": lambda: r.lookup("map", "world", {time}),       # a static edge
            "identity": lambda: r.lookup("odom", "odom", {time}),
            "full": lambda: r.lookup_full("map", {time}, "odom", 2 * 10**9, "world"),
            "full_source": lambda: r.lookup_full("map", 0, "odom", {time}, "world"),
        }}
        if {time} < 2**63:
            stamps = np.array([2 * 10**9] * 9 + [{time}], dtype=np.int64)
            calls["many"] = lambda: r.lookup_many("world", "odom", stamps, np.empty((10, 3)),
                                                  np.empty((10, 4)))
            calls["many_static"] = lambda: r.lookup_many("map", "world", stamps,
                                                         np.empty((10, 3)), np.empty((10, 4)))
            calls["points"] = lambda: r.transform_points("world", "odom", stamps[-1:],
                                                         np.ones((4, 3)), np.empty((4, 3)))
        for name, call in calls.items():
            try:
                call()
                print(name, "answered")
            except InvalidArgumentException as exc:
                print(name, "InvalidArgumentException", "{time}" in str(exc))
        ok, msg = r.can_transform("map", "world", {time})
        print("can", ok, "{time}" in msg)
        ok, msg = r.can_transform_full("map", {time}, "odom", 2 * 10**9, "world")
        print("can_full", ok, "{time}" in msg)
    """)
    for line in out[:-2]:
        assert line.split(" ", 1)[1] == "InvalidArgumentException True", out
    assert out[-2:] == ["can False True", "can_full False True"]


def test_buffer_lookup_at_an_out_of_range_time_raises_invalid_argument(shm):
    store, buf = shm
    store.set_transform("map", "odom", 0, (1, 0, 0), (0, 0, 0, 1), static=True)
    import shmtf

    for time in (INT64_MAX, STAMP_MAX + 1, 2**64):
        with pytest.raises(shmtf.InvalidArgumentException, match="builtin_interfaces/Time"):
            buf.lookup("map", "odom", time)
        with pytest.raises(shmtf.InvalidArgumentException):
            buf.lookup_transform("map", "odom", time)
    assert buf.lookup("map", "odom", STAMP_MAX).stamp_ns == STAMP_MAX
    msg = buf.lookup_transform("map", "odom", STAMP_MIN)
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (-(2**31), 0)


def test_to_message_refuses_a_stamp_a_ros_time_cannot_carry():
    out = child_output(f"""
        from shmtf.messages import to_transform_stamped
        t = _core.Transform((0, 0, 0), (0, 0, 0, 1), {STAMP_MAX + 1}, "a", "b")
        try:
            msg = to_transform_stamped(t)
            print("converted", msg.header.stamp.sec)
        except ValueError:
            print("ValueError")
        except ImportError:
            print("no message classes")
    """)
    assert out[-1] in ("ValueError", "no message classes")
    if out[-1] == "no message classes":
        pytest.skip("geometry_msgs is not importable here")


def test_interpolation_between_stamps_past_the_range_is_corrupt_not_a_wrong_answer():
    """Samples at -2^62 - 1 and 2^62 + 1 (a damaged segment), looked up at 1: their difference
    overflows int64; the reader calls the frame corrupt instead of interpolating garbage."""
    out = child_output(f"""
        mem = golden()
        r = _core.Reader(mem)
        # arm (frame 5): three samples; make them -2^62 - 1, 2^62 + 1, 2^62 + 2
        for pos, stamp in enumerate(({-(2**62) - 1}, {2**62 + 1}, {2**62 + 2})):
            struct.pack_into("<q", mem, slot_offset(5, pos), stamp)
        bump_seq(mem, 5)
        for call in (lambda: r.lookup("laser", "arm", 1), lambda: r.lookup("laser", "arm", 1),
                     lambda: r.lookup("laser", "arm", 0)):
            try:
                t = call()
                print("answered", t.stamp_ns, list(t.translation))
            except shmtf.SegmentCorruptError as exc:
                print("SegmentCorruptError", "arm" in str(exc))
    """)
    assert out == ["SegmentCorruptError True"] * 3


def test_batch_on_a_segment_whose_newest_stamp_is_int64_max_stays_in_bounds():
    """batch.c's bracket search stops at an INT64_MAX sentinel: a stored INT64_MAX (damage) must
    not let it run past the copy."""
    out = child_output(f"""
        import numpy as np
        mem = golden()
        r = _core.Reader(mem)
        # base_link (frame 3): six samples 1.0 .. 2.0 s; the newest becomes INT64_MAX
        struct.pack_into("<q", mem, slot_offset(3, 5), {INT64_MAX})
        bump_seq(mem, 3)
        stamps = np.linspace(10**9, 1.9e9, 64).astype(np.int64)
        t, q = np.empty((64, 3)), np.empty((64, 4))
        for s in (stamps, np.array([{STAMP_MAX}] * 16, dtype=np.int64)):
            try:
                r.lookup_many("odom", "base_link", s, np.empty((len(s), 3)),
                              np.empty((len(s), 4)))
                print("answered")
            except (shmtf.SegmentCorruptError, shmtf.TransformException) as exc:
                print(type(exc).__name__)
    """)
    assert out[0] in ("answered", "SegmentCorruptError")
    assert out[1] in ("SegmentCorruptError", "ExtrapolationException")


# ------------------------------------------------------------------------------ capacities


@pytest.mark.parametrize(
    "caps",
    [
        {"max_frames": 2**32 + 8},
        {"max_frames": 0},
        {"max_frames": -1},
        {"ring_capacity": 2**32 + 8},
        {"ring_capacity": 2**21},
        {"name_capacity": 2**32 + 16},
        {"name_capacity": 12},
        {"cache_time_ns": 2**63 - 1},
        {"cache_time_ns": STAMP_MAX + 1},
        {"cache_time_ns": 0},
        {"cache_time_ns": 2**64},
    ],
    ids=lambda c: "-".join(f"{k}={v}" for k, v in c.items()),
)
def test_capacities_past_the_format_or_a_ros_duration_are_refused(caps):
    out = child_output(f"""
        from support.store import unique_name
        from shmtf.writer import TransformStore
        from shmtf.segment import Capacities
        params = dict(max_frames=8, ring_capacity=8, name_capacity=16, cache_time_ns=10**10)
        params.update({caps!r})
        try:
            Capacities(**params)
            print("Capacities accepted")
        except ValueError:
            print("ValueError")
        try:
            store = TransformStore.create(unique_name(), heartbeat_hz=0, **params)
            print("created", store.capacities)
            store.close(); store.unlink()
        except ValueError:
            print("ValueError")
        mem = mmap.mmap(-1, 1 << 20)
        try:
            _core.format(mem, incarnation=1, pid=1, created_ns=0, **params)
            print("formatted", _core.Reader(mem).header()["max_frames"])
        except (ValueError, OverflowError):
            print("ValueError")
    """)
    assert out == ["ValueError"] * 3


def test_the_largest_cache_time_a_duration_carries_is_accepted_and_prunes_exactly():
    out = child_output(f"""
        from support.store import unique_name
        from shmtf.writer import TransformStore
        store = TransformStore.create(unique_name(), max_frames=8, ring_capacity=8,
                                      name_capacity=16, cache_time_ns={STAMP_MAX},
                                      heartbeat_hz=0)
        r = _core.Reader(store._mapping.map)
        try:
            put = lambda t: store.set_transform("map", "odom", t, (1, 0, 0), (0, 0, 0, 1))
            print(put({STAMP_MIN}), put(0), put({STAMP_MAX}), put(-1))
            print([s[0] for s in r.samples("odom")])
        finally:
            store.close(); store.unlink()
    """)
    # newest STAMP_MAX, cache STAMP_MAX: STAMP_MIN + cache = -1 < STAMP_MAX, so it was pruned;
    # 0 + cache is not older than the newest, so 0 stays; -1 + cache < newest: old data.
    assert out == ["True True True False", str([0, STAMP_MAX])]


# ------------------------------------------------------------------------------ half-made objects


def test_reader_whose_init_failed_raises_instead_of_crashing():
    out = child_output("""
        r = _core.Reader.__new__(_core.Reader)
        for bad in (bytearray(8192), b"", mmap.mmap(-1, 4096)):
            try:
                r.__init__(bad)
            except shmtf.SegmentError as exc:
                print("init", type(exc).__name__)
        print("state", r.state())
        for call in (lambda: r.lookup("map", "odom", 0), r.frames, r.header, r.frame_names,
                     lambda: r.samples("map"), r.all_frames_as_string, r.clock):
            try:
                call()
                print("answered")
            except ValueError as exc:
                print("ValueError")
        r.__init__(golden())   # a later good __init__ makes it whole
        print(r.lookup("world", "map", 0).translation[0] is not None)
    """)
    assert out == ["init SegmentCorruptError"] * 3 + ["state None"] + ["ValueError"] * 7 + ["True"]


def test_reader_reinitialised_after_a_good_init_then_a_failed_one_keeps_the_good_state():
    out = child_output("""
        good = golden()
        r = _core.Reader(good)
        print(r.lookup("world", "base_link", 0).stamp_ns)
        try:
            r.__init__(bytearray(8192))
        except shmtf.SegmentCorruptError:
            print("refused")
        print(r.lookup("world", "base_link", 0).stamp_ns, r.state())
    """)
    assert out == ["2000000000", "refused", "2000000000 1"]


def test_writer_whose_init_failed_raises_instead_of_crashing():
    out = child_output("""
        w = _core.Writer.__new__(_core.Writer)
        for bad in (bytearray(8192), mmap.mmap(-1, 4096)):
            try:
                w.__init__(bad)
            except shmtf.SegmentError as exc:
                print("init", type(exc).__name__)
        calls = (lambda: w.set_transform("a", "b", 1, 0., 0., 0., 0., 0., 0., 1., False, ""),
                 lambda: w.ingest_cdr(b"\\0\\1\\0\\0" + bytes(4), False, "", []),
                 w.count_message, w.clear, w.header, lambda: w.heartbeat(1, 0),
                 lambda: w.set_state(1))
        for call in calls:
            try:
                call()
                print("answered")
            except ValueError:
                print("ValueError")
    """)
    assert out == ["init SegmentCorruptError"] * 2 + ["ValueError"] * 7


def test_reader_initialised_again_on_a_smaller_segment_answers_from_the_new_one():
    """The old name cache must go: a cached id of the big segment read past the small one."""
    out = child_output("""
        from support.store import unique_name
        from shmtf.writer import TransformStore
        big = golden()
        r = _core.Reader(big)
        for name in ("gps", "cam", "tool"):   # ids 9, 7, 8: warm the name cache
            r.lookup("world", name, 0) if name != "tool" else r.lookup("laser", name, 0)
        small = mmap.mmap(-1, _core.segment_size(2, 8, 2))
        _core.format(small, max_frames=2, ring_capacity=2, name_capacity=8,
                     cache_time_ns=10**10, incarnation=2, pid=1, created_ns=0)
        w = _core.Writer(small)
        w.set_transform("world", "gps", 7, 1., 2., 3., 0., 0., 0., 1., False, "")
        r.__init__(small)
        t = r.lookup("world", "gps", 0)
        print(t.stamp_ns, t.translation.tolist())
        for name in ("cam", "tool"):
            try:
                r.lookup("world", name, 0)
            except shmtf.LookupException:
                print("LookupException")
        print(r.incarnation, r.frame_names())
        big.close()   # the first buffer's export was released
        print("closed")
    """)
    assert out == [
        "7 [1.0, 2.0, 3.0]",
        "LookupException",
        "LookupException",
        "2 ['gps', 'world']",
        "closed",
    ]


def test_writer_initialised_twice_lets_go_of_the_first_buffer():
    out = child_output("""
        first, second = golden(), golden()
        w = _core.Writer(first)
        w.__init__(second)
        first.close()
        print("closed first")
        w.set_transform("world", "gps", 21 * 10**9, 1., 0., 0., 0., 0., 0., 1., False, "x")
        print([s[0] for s in _core.Reader(second).samples("gps")])
        try:
            second.close()
        except BufferError:
            print("second still held")
        w.release()
        second.close()
        print("closed second")
    """)
    assert out == [
        "closed first",
        "[20000000000, 21000000000]",
        "second still held",
        "closed second",
    ]


# ------------------------------------------------------------------------------ re-entrant names

REENTRANT = """
    import numpy as np
    mem = golden()
    r = _core.Reader(mem)
    ran = []
    def pull_the_rug():
        ran.append(1)
        r.release()
        try:
            mem.close()
        except BufferError:
            ran.append("busy")
    class Eq(str):
        __hash__ = str.__hash__
        def __eq__(self, other):
            pull_the_rug()
            return str.__eq__(self, other)
    class Hash(str):
        def __hash__(self):
            pull_the_rug()
            return str.__hash__(self)
        __eq__ = str.__eq__
"""


@pytest.mark.parametrize("kind", ["Eq", "Hash"])
@pytest.mark.parametrize(
    "call",
    [
        "r.lookup(N('world'), 'base_link', 0)",
        "r.lookup('world', N('base_link'), 0)",
        "r.lookup(N('odom'), N('odom'), 0)",
        "r.lookup_full(N('world'), 0, 'base_link', 0, N('odom'))",
        "r.can_transform(N('world'), 'base_link', 0)",
        "r.can_transform_full('world', 0, N('base_link'), 0, 'odom')",
        "r.lookup_many(N('world'), 'base_link', np.full(16, 1500000000), np.empty((16, 3)),"
        " np.empty((16, 4)))",
        "r.samples(N('base_link'))",
    ],
)
def test_str_subclass_names_run_no_python_code_inside_a_lookup(kind, call):
    """A name's __eq__/__hash__ that releases the reader and closes its mmap, reached from the
    name lookup, made the core read unmapped memory; names are now copied to exact str first."""
    out = child_output(
        REENTRANT
        + f"""
    N = {kind}
    try:
        result = {call}
        print("answered")
    except Exception as exc:
        print(type(exc).__name__, exc)
    print("ran", ran)
    """
    )
    assert out == ["answered", "ran []"], out


def test_a_name_released_by_another_call_between_lookups_is_refused_cleanly():
    out = child_output(
        REENTRANT
        + """
    print(r.lookup(Eq('world'), 'base_link', 0).stamp_ns)
    r.release()
    mem.close()
    try:
        r.lookup(Eq('world'), 'base_link', 0)
    except ValueError:
        print("ValueError")
    """
    )
    assert out == ["2000000000", "ValueError"]


# ------------------------------------------------------------------------------ authorities


@pytest.mark.parametrize(
    "authority",
    ["b'\\xff\\xfe'", "bytearray(b'node')", "b'node'", "'\\udcff'", "memoryview(b'x')", "3"],
)
def test_authority_that_is_not_utf8_str_is_refused_and_the_segment_stays_readable(authority):
    out = child_output(f"""
        mem = mmap.mmap(-1, _core.segment_size(8, 16, 8))
        _core.format(mem, max_frames=8, ring_capacity=8, name_capacity=16,
                     cache_time_ns=10**10, incarnation=1, pid=1, created_ns=0)
        w = _core.Writer(mem)
        msg = tfmessage((1, 0, "a", "b"))
        for call in (lambda: w.ingest_cdr(msg, False, {authority}, []),
                     lambda: w.set_transform("a", "b", 2, 0., 0., 0., 0., 0., 0., 1., False,
                                             {authority})):
            try:
                call()
                print("accepted")
            except (TypeError, ValueError) as exc:
                print("refused")
        w.ingest_cdr(msg, False, "ok", [])
        print([f["authority"] for f in _core.Reader(mem).frames()])
    """)
    assert out == ["refused", "refused", "['ok', '']"]


def test_store_ingest_refuses_a_bytes_authority():
    out = child_output("""
        from support.store import unique_name
        from shmtf.writer import TransformStore
        store = TransformStore.create(unique_name(), max_frames=8, ring_capacity=8,
                                      name_capacity=16, heartbeat_hz=0)
        try:
            try:
                store.ingest_cdr(b"\\0\\1\\0\\0" + bytes(4), static=False, authority=b"\\xff")
                print("accepted")
            except TypeError:
                print("TypeError")
        finally:
            store.close(); store.unlink()
    """)
    assert out == ["TypeError"]


# ------------------------------------------------------------------------------ damaged segments


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("start", 2**20),
        ("start", 8),
        ("count", 2**20),
        ("count", 9),
        ("count", 2**32 - 1),
        ("kind", 7),
    ],
)
def test_writer_on_a_damaged_frame_record_stays_in_bounds(field, value):
    """base_link's record (frame 3) damaged before the writer attaches, then written to."""
    offset = {"kind": 8, "start": 12, "count": 16}[field]
    out = child_output(f"""
        import numpy as np
        mem = golden()
        struct.pack_into("<I", mem, frame_offset(3) + {offset}, {value})
        w = _core.Writer(mem)
        for k in range(12):
            w.set_transform("odom", "base_link", (21 + k) * 10**8, 1., 0., 0., 0., 0., 0., 1.,
                            False, "")
        r = _core.Reader(mem)
        s = r.samples("base_link")
        print(len(s) <= 8, s[-1][0])
        print(r.lookup("odom", "base_link", 0).stamp_ns)
    """)
    assert out == ["True 3200000000", "3200000000"]


@pytest.mark.parametrize("nth", [2, 3, 5])
@pytest.mark.parametrize(
    "call",
    ["r.frames()", "r.all_frames_as_string()"],
)
def test_a_finalizer_that_releases_the_reader_inside_a_call_is_refused_cleanly(call, nth):
    """Python code can also run inside a call through the garbage collector: a collected cycle's
    __del__ that releases the reader and closes its mmap, at the nth collection, which a call's
    allocations trigger (threshold 1)."""
    out = child_output(f"""
        import gc
        mem = golden()
        r = _core.Reader(mem)
        collections = [0]
        class Bomb:
            def __del__(self):
                collections[0] += 1
                if collections[0] == {nth}:
                    r.release()
                    mem.close()
                else:
                    arm()
        def arm():
            b = Bomb()
            b.cycle = b  # only the collector frees it
        r.frame_names()
        arm()
        gc.collect()
        arm()
        gc.set_threshold(1)
        try:
            {call}
            print("answered")
        except ValueError:
            print("ValueError")
        gc.set_threshold(700)
    """)
    assert out[-1] in ("answered", "ValueError")


def test_a_message_whose_stamp_is_past_the_range_is_counted_not_raised():
    """The message form (the writer node's generated-message path) counts and logs it, as the CDR
    path does: a ValueError there would drop the rest of the message and stop the listener."""
    geometry_msgs = pytest.importorskip("geometry_msgs.msg")
    out = child_output("""
        from geometry_msgs.msg import TransformStamped
        from support.store import unique_name
        from shmtf.writer import TransformStore
        store = TransformStore.create(unique_name(), max_frames=8, ring_capacity=8,
                                      name_capacity=16, heartbeat_hz=0)
        try:
            msgs = []
            for sec, nanosec in ((2**31 - 1, 2**32 - 1), (2**31 - 1, 999_999_999)):
                m = TransformStamped()
                m.header.frame_id, m.child_frame_id = "a", "b"
                m.header.stamp.sec, m.header.stamp.nanosec = sec, nanosec
                m.transform.rotation.w = 1.0
                msgs.append(m)
            print(store.set_transforms(msgs, "node"), store.counters()["TF_MALFORMED_MESSAGE"])
        finally:
            store.close(); store.unlink()
    """)
    assert geometry_msgs is not None
    assert out == ["1 1"]
