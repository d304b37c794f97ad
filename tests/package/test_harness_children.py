"""The tests' process harness (tests/support/children.py) keeps its promises.

Every test that starts a process relies on them: a child and everything it started die with it,
a child that hangs past its time fails the test with what it printed, and a child that dies
before it is ready says why.
"""

from __future__ import annotations

import sys
import textwrap
import time

import pytest
from support.children import Child, Children, run_child


def _python(code: str) -> list[str]:
    return [sys.executable, "-c", textwrap.dedent(code)]


def _running(pid: int) -> bool:
    """Whether ``pid`` is a live process (a zombie waiting for its reaper is not)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except FileNotFoundError:
        return False


def _gone_within(pid: int, seconds: float) -> bool:
    deadline = time.monotonic() + seconds
    while _running(pid):
        if time.monotonic() > deadline:
            return False
        time.sleep(0.02)
    return True


PARENT_OF_A_SLEEPER = """
    import json, subprocess
    sleeper = subprocess.Popen(["sleep", "300"])
    print(json.dumps({"event": "ready", "grandchild": sleeper.pid}), flush=True)
    sleeper.wait()
"""


def test_kill_ends_the_child_and_what_it_started_and_reaps_the_child():
    child = Child(_python(PARENT_OF_A_SLEEPER))
    grandchild = child.wait_ready()["grandchild"]
    assert _running(grandchild)
    child.kill()
    assert child.returncode == -9  # reaped: its status is known
    assert _gone_within(grandchild, 10.0), "the grandchild outlived its process group's kill"


def test_kill_all_ends_a_child_that_ignores_sigterm():
    children = Children()
    stubborn = children.start(
        _python("""
            import json, signal, time
            signal.signal(signal.SIGTERM, signal.SIG_IGN)
            print(json.dumps({"event": "ready"}), flush=True)
            time.sleep(300)
        """)
    )
    stubborn.wait_ready()
    children.kill_all(grace_s=0.5)
    assert stubborn.returncode == -9


def test_run_child_past_its_timeout_kills_the_group_and_fails_with_the_output():
    t0 = time.monotonic()
    with pytest.raises(AssertionError, match="did not exit within 2 s") as info:
        run_child(_python("print('started', flush=True); import time; time.sleep(300)"), timeout=2)
    assert "started" in str(info.value)
    assert time.monotonic() - t0 < 30


def test_a_child_that_dies_before_it_is_ready_fails_the_wait_saying_why():
    child = Child(_python("import sys; print('no config', file=sys.stderr); sys.exit(3)"))
    with child, pytest.raises(AssertionError) as info:
        child.wait_ready(timeout=30.0)
    assert "rc=3" in str(info.value) and "no config" in str(info.value)


def test_events_are_taken_apart_from_the_output_and_commands_get_replies():
    echo = """
        import json, sys
        print("starting up")
        print(json.dumps({"event": "ready"}), flush=True)
        for line in sys.stdin:
            cmd = json.loads(line)
            print(json.dumps({"event": "reply", "twice": 2 * cmd["n"]}), flush=True)
    """
    with Child(_python(echo)) as child:
        child.wait_ready()
        assert child.call("double", n=21)["twice"] == 42
        child.close_stdin()
        assert child.wait_exit() == 0
    assert child.output() == "starting up"


def test_run_child_answers_as_subprocess_run_does():
    done = run_child(
        _python("import sys; print('out'); print('err', file=sys.stderr); sys.exit(4)")
    )
    assert (done.returncode, done.stdout, done.stderr) == (4, "out\n", "err\n")
