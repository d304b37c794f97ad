"""tools/tf2check, the checks against real tf2, in the parts that run without a tf2 build.

The differential itself needs tf2 (README, "Checking against real tf2"); here: how it names
differences, that its scenarios replay and keep their profiles' promises, that its shmtf and
reference sides answer alike where they must, that the stand-ins make tf2's names shmtf's, how
the test runner reads pytest's results, and the error without a build.
"""

from __future__ import annotations

import math
import os
import sys
import textwrap

import shmtf.tools.tf2check.reference as reference_tf2
from shmtf.tools.tf2check import compare, scenario, sides, standin
from shmtf.tools.tf2check.runtests import parse_junit
from support.children import run_child

OK = ("ok", (1.0, 2.0, 3.0), (0.0, 0.0, 0.6, 0.8), 5, "a", "b")


def test_difference_names_each_way_an_answer_can_differ_from_tf2():
    err = ("err", "ExtrapolationException", "Lookup would require extrapolation ...")
    cases = [
        (OK, OK, None),
        (OK, ("ok", (1.0, 2.0, 3.0 + 1e-10), (0.0, 0.0, 0.6, 0.8), 5, "a", "b"), None),
        (OK, ("ok", (1.0, 2.0, 3.0 + 1e-8), (0.0, 0.0, 0.6, 0.8), 5, "a", "b"), "translation"),
        (OK, ("ok", (1.0, 2.0, 3.0), (0.0, 0.0, 0.6, 0.8), 6, "a", "b"), "stamp"),
        (OK, ("ok", (1.0, 2.0, 3.0), (0.0, 0.0, 0.8, 0.6), 5, "a", "b"), "rotation"),
        (OK, ("ok", (1.0, 2.0, 3.0), (0.0, 0.0, 0.6, 0.8), 5, "b", "a"), "frame ids"),
        (OK, err, "raised ExtrapolationException where tf2 answered"),
        (err, OK, "answered where tf2 raised ExtrapolationException"),
        (err, ("err", "LookupException", err[2]), "exception class"),
        (err, ("err", err[1], "other text"), "exception message"),
        (("can", False, "x"), ("can", True, ""), "can_transform result"),
        (("can", False, "x"), ("can", False, "y"), "can_transform message"),
        (("text", "A\n--- yaml ---\nB"), ("text", "A\n--- yaml ---\nC"), "allFramesAsYAML"),
        (("text", "A\n--- yaml ---\nB"), ("text", "Z\n--- yaml ---\nB"), "allFramesAsString"),
        (("time", 5), ("time", 6), "latest common time"),
        (OK, ("crash", "AttributeError", "no such method"), "crash (AttributeError)"),
        (OK, ("n/a",), None),
        (("many", ((0.0,) * 7,)), ("many", ((0.0,) * 7, (0.0,) * 7)), "batch length"),
        (("many", ((1.0,) * 7,)), ("many", ((1.0, 1.0, 2.0, *(1.0,) * 4),)), "batch translation"),
        (None, ("crash", "TypeError", "bad stamp"), "set/clear outcome"),
    ]
    for expected, actual, kind in cases:
        assert compare.difference(expected, actual) == kind, (expected, actual)


def test_rotation_equal_only_when_negated_is_its_own_kind():
    negated = ("ok", (1.0, 2.0, 3.0), (-0.0, -0.0, -0.6, -0.8), 5, "a", "b")
    assert compare.difference(OK, negated) == "rotation sign"
    nan = ("ok", (math.nan, 2.0, 3.0), (0.0, 0.0, 0.6, 0.8), 5, "a", "b")
    assert compare.difference(nan, nan) is None
    assert compare.difference(OK, nan) == "translation"


def test_scenarios_replay_identically_from_seed_and_index():
    a, b = scenario.make_scenario(7, 3), scenario.make_scenario(7, 3)
    assert repr(a) == repr(b)  # repr: NaN quaternions compare unequal to themselves
    assert repr(scenario.make_scenario(7, 4).ops) != repr(a.ops)
    assert repr(scenario.make_scenario(8, 3).ops) != repr(a.ops)


def test_profiles_cycle_with_the_scenario_index():
    names = list(scenario.PROFILES)
    assert [scenario.make_scenario(1, i).profile for i in range(len(names))] == names


def test_plain_profile_sends_unit_quaternions_and_one_sample_per_stamp():
    for index in range(20):
        sc = scenario.make_scenario(5, index, "plain")
        seen: set[tuple[str, int]] = set()
        for op in sc.ops:
            if op[0] != "set":
                continue
            _, _, child, stamp, _, q, _, _ = op
            assert abs(sum(v * v for v in q) - 1.0) < 1e-12, op
            key = (child.lstrip("/"), stamp)
            assert key not in seen, op
            seen.add(key)


def test_epoch_profile_stamps_are_epoch_scale():
    sc = scenario.make_scenario(5, 0, "epoch")
    stamps = [op[3] for op in sc.ops if op[0] == "set" and op[3] != 0]
    assert stamps and all(s >= scenario.EPOCH_NS for s in stamps)


def test_shmtf_and_reference_sides_answer_plain_scenarios_alike():
    """Where shmtf agrees with tf2 (plain scenarios), the two adapters give identical outcomes."""
    for index in range(3):
        sc = scenario.make_scenario(11, index, "plain")
        ref = sides.ReferenceSide(reference_tf2, sc.cache_time_ns)
        shm = sides.ShmtfSide(sc.cache_time_ns)
        try:
            for step, op in enumerate(sc.ops):
                if op[0] == "common":  # the model has no getLatestCommonTime
                    continue
                expected, actual = ref.apply(op), shm.apply(op)
                assert compare.difference(expected, actual) is None, (step, op, expected, actual)
        finally:
            shm.close()


def test_standins_make_tf2_names_shmtf(tmp_path):
    standin.write_standins(tmp_path)
    code = textwrap.dedent(
        """
        import shmtf, tf2_ros, tf2_ros.buffer, tf2_py
        from test_tf2_py._tf2_py import BufferCore, LookupException
        assert tf2_ros.Buffer is shmtf.Buffer and tf2_ros.buffer.Buffer is shmtf.Buffer
        assert BufferCore is shmtf.Buffer and tf2_py.BufferCore is shmtf.Buffer
        assert LookupException is shmtf.LookupException
        assert tf2_ros.TransformException is shmtf.TransformException
        print("ok")
        """
    )
    env = dict(os.environ, PYTHONPATH=str(tmp_path))
    done = run_child([sys.executable, "-c", code], env=env, timeout=120)
    assert done.returncode == 0 and done.stdout.strip().endswith("ok"), done.stderr[-2000:]


def test_junit_results_name_each_test_and_its_reason(tmp_path):
    xml = tmp_path / "junit.xml"
    xml.write_text(
        textwrap.dedent(
            """\
            <testsuites><testsuite>
              <testcase classname="test.test_x.TestA" name="test_pass"/>
              <testcase classname="test.test_x.TestA" name="test_fail">
                <failure message="AssertionError">self = x
            E   AttributeError: 'Buffer' object has no attribute 'set_transform'</failure>
              </testcase>
              <testcase classname="test.test_x" name="test_error">
                <error message="collection failure">ModuleNotFoundError: no x</error>
              </testcase>
            </testsuite></testsuites>
            """
        )
    )
    got = [(r.name, r.status, r.reason) for r in parse_junit(xml, "pkg/test/test_x.py")]
    assert got == [
        ("TestA::test_pass", "PASS", ""),
        (
            "TestA::test_fail",
            "FAIL",
            "AttributeError: 'Buffer' object has no attribute 'set_transform'",
        ),
        ("test_x::test_error", "ERROR", "collection failure"),
    ]


def test_differential_without_a_tf2_build_exits_2_saying_how_to_build_it():
    env = {k: v for k, v in os.environ.items() if k != "SHMTF_TF2_PREFIX"}
    done = run_child(
        [sys.executable, "-m", "shmtf.tools.tf2check.differential"], env=env, timeout=120
    )
    assert done.returncode == 2
    assert "no tf2 build given" in done.stderr and "SHMTF_TF2_PREFIX" in done.stderr


def test_local_side_agrees_only_when_the_writer_note_is_all_that_differs():
    local = object.__new__(sides.LocalSide)  # normalize needs no Buffer
    tf2_msg = '"x" passed to lookupTransform argument target_frame does not exist. '
    noted = ("err", "LookupException", tf2_msg + sides.WRITER_NOTE + ": no segment ...)")
    expected = ("err", "LookupException", tf2_msg)
    assert local.normalize(expected, noted) == expected
    other = ("err", "LookupException", "something else " + sides.WRITER_NOTE + ")")
    assert local.normalize(expected, other) == other
    can = ("can", False, "Invalid frame ID ... - frame does not exist")
    assert local.normalize(can, ("can", False, can[2] + " " + sides.WRITER_NOTE + ")")) == can
    assert local.normalize(can, ("can", True, "")) == ("can", True, "")
