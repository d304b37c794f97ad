"""The writer under systemd: sd_notify messages on a fake $NOTIFY_SOCKET, the watchdog, the unit.

A datagram socket of the test's own stands in for systemd's: the writer is a real separate
process that finds it in ``$NOTIFY_SOCKET`` (a path, or an abstract name), as under
``Type=notify``. The store is made to hang with the writer's documented test hook
(``SHMTF_TEST_HANG_STORE_S``: SIGUSR2 holds the store's lock, as a store that does not return).
The unit itself is checked with ``systemd-analyze verify``, its paths filled in.
"""

from __future__ import annotations

import os
import shutil
import signal
import socket
import statistics
import subprocess
import sys
import threading
import time
import uuid
from collections.abc import Iterator
from pathlib import Path

import pytest
from shmtf.writer.sdnotify import Notifier, watchdog_period_s
from shmtf.writer.testhooks import HANG_STORE_ENV, HANG_STORE_SIGNAL
from support.paths import REPO
from support.writer import needs_ros, wait_until

UNIT = REPO / "tools" / "systemd" / "shmtf-writer.service"
S = 1_000_000_000


class FakeSystemd:
    """A bound ``AF_UNIX`` datagram socket collecting sd_notify messages as they arrive.

    A thread receives them, so that each is timed when it came, not when the test looked.
    """

    def __init__(self, directory: Path, abstract: bool) -> None:
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        if abstract:
            name = f"shmtf-test-notify-{os.getpid()}-{uuid.uuid4().hex[:8]}"
            self.sock.bind("\0" + name)
            self.address = "@" + name
        else:
            path = directory / "notify.sock"
            self.sock.bind(str(path))
            self.address = str(path)
        self.sock.settimeout(0.05)
        self.messages: list[tuple[float, str]] = []
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._receive, daemon=True)
        self._thread.start()

    def _receive(self) -> None:
        while not self._stop.is_set():
            try:
                data = self.sock.recv(4096)
            except TimeoutError:
                continue
            except OSError:
                return
            with self._lock:
                self.messages.append((time.monotonic(), data.decode()))

    def poll(self, seconds: float = 0.0) -> list[tuple[float, str]]:
        """Wait ``seconds``; every message so far, with its arrival time."""
        time.sleep(seconds)
        with self._lock:
            return list(self.messages)

    def wait_for(self, line: str, timeout: float = 30.0, after: float = 0.0) -> float:
        """Wait for a message with ``line`` among its lines, arrived after ``after``; its
        arrival time."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            for at, text in self.poll(0.05):
                if at > after and line in text.split("\n"):
                    return at
        raise AssertionError(f"no {line!r} within {timeout} s; got {self.kinds()}")

    def kinds(self) -> list[str]:
        """Each message's first assignment's key (READY, STATUS, WATCHDOG, STOPPING)."""
        return [text.split("\n")[0].split("=")[0] for _, text in self.poll()]

    def close(self) -> None:
        self._stop.set()
        self._thread.join()
        self.sock.close()


@pytest.fixture(params=[False, True], ids=["path", "abstract"])
def fake_systemd(request: pytest.FixtureRequest, tmp_path: Path) -> Iterator[FakeSystemd]:
    fake = FakeSystemd(tmp_path, abstract=request.param)
    try:
        yield fake
    finally:
        fake.close()


def _writer(procs, segment: str, env: dict[str, str], *params: str):  # type: ignore[no-untyped-def]
    procs.segments.append(segment)
    cmd = [sys.executable, "-m", "shmtf.writer.main", "--ros-args", "-p", f"segment:={segment}"]
    for p in params:
        cmd += ["-p", p]
    return procs.start(cmd, name=f"writer:{segment}", env={**procs.env, **env})


# ---------------------------------------------------------------------- without ROS


def test_the_notifier_sends_one_datagram_per_message_to_a_path_or_an_abstract_socket(
    fake_systemd,
):
    notifier = Notifier({"NOTIFY_SOCKET": fake_systemd.address, "WATCHDOG_USEC": "2000000"})
    assert notifier.enabled and notifier.watchdog_s == 2.0
    assert notifier.watchdog() is True  # the caller decides when it is healthy
    assert notifier.ready("frames 0,\nstored 0") is True
    assert notifier.watchdog(min_interval_s=60.0) is False  # rate-limited by the caller's bound
    notifier.stopping("bye")
    notifier.close()
    got = [text for _, text in fake_systemd.poll(0.2)]
    assert got == ["WATCHDOG=1", "READY=1\nSTATUS=frames 0, stored 0", "STOPPING=1\nSTATUS=bye"]


def test_without_notify_socket_nothing_is_sent_and_a_foreign_watchdog_pid_is_not_ours():
    silent = Notifier({"WATCHDOG_USEC": "2000000"})
    assert not silent.enabled and silent.watchdog_s is None
    assert silent.ready("x") is False and silent.watchdog() is False
    env = {"WATCHDOG_USEC": "5000000", "WATCHDOG_PID": str(os.getpid() + 1)}
    assert watchdog_period_s(env) is None
    assert watchdog_period_s({**env, "WATCHDOG_PID": str(os.getpid())}) == 5.0
    assert watchdog_period_s({"WATCHDOG_USEC": "0"}) is None
    assert watchdog_period_s({"WATCHDOG_USEC": "ten"}) is None


def _systemd_analyze() -> str | None:
    """The path of systemd-analyze, installing Debian's systemd package if it is missing."""
    found = shutil.which("systemd-analyze")
    if found or os.geteuid() != 0 or shutil.which("apt-get") is None:
        return found
    env = {**os.environ, "DEBIAN_FRONTEND": "noninteractive"}
    for cmd in (["apt-get", "update", "-qq"], ["apt-get", "install", "-y", "-qq", "systemd"]):
        subprocess.run(cmd, env=env, capture_output=True, timeout=600, check=False)
    return shutil.which("systemd-analyze")


def test_the_unit_passes_systemd_analyze_verify_with_its_paths_filled_in(tmp_path):
    """Every key is known, every value parses, and ExecStart names a program that exists."""
    analyze = _systemd_analyze()
    if analyze is None:
        pytest.skip("systemd-analyze is missing and cannot be installed (needs root and apt-get)")
    writer = Path(sys.executable).parent / "shmtf-writer"
    assert writer.exists(), f"{writer} missing: run tools/dev/bootstrap.sh"
    text = UNIT.read_text()
    assert "/opt/shmtf/.venv/bin/shmtf-writer" in text
    unit = tmp_path / UNIT.name
    unit.write_text(text.replace("/opt/shmtf/.venv/bin/shmtf-writer", str(writer)))
    done = subprocess.run(
        [analyze, "verify", str(unit)], capture_output=True, text=True, timeout=120, check=False
    )
    # verify only warns about an unknown key or a bad value: any line about the unit fails
    complaints = [ln for ln in (done.stdout + done.stderr).splitlines() if UNIT.name in ln]
    assert done.returncode == 0 and not complaints, done.stdout + done.stderr
    for key in (
        "Type=notify",
        "WatchdogSec=",
        "NoNewPrivileges=yes",
        "ProtectSystem=strict",
        "ProtectHome=yes",
        "PrivateTmp=yes",
        "RestrictAddressFamilies=",
        "LockPersonality=yes",
        "ReadWritePaths=/dev/shm",
    ):
        assert f"\n{key}" in text, key
    for forbidden in ("\nPrivateDevices=yes", "\nPrivateIPC=yes", "\nRemoveIPC=yes"):
        assert forbidden not in text  # they would hide the segment from the nodes


# ---------------------------------------------------------------------- the writer


@pytest.mark.slow
@pytest.mark.ros
@needs_ros
def test_the_writer_sends_ready_then_status_and_watchdog_then_stopping_in_order(
    procs, segment, fake_systemd
):
    env = {"NOTIFY_SOCKET": fake_systemd.address, "WATCHDOG_USEC": "2000000"}
    writer = _writer(procs, segment, env)
    ready_at = fake_systemd.wait_for("READY=1")
    from shmtf.reader import snapshot

    snapshot(segment)  # READY=1 came after the segment was created
    pub = procs.role("pub", "shmtf_test_sd_pub")
    assert pub.call("wait_subs", topic="/tf", count=1)["count"] >= 1
    assert pub.call("wait_subs", topic="/tf_static", count=1)["count"] >= 1
    pub.call("tf", transforms=[["map", "odom", 5 * S, [0.0, 0.0, 0.0], [0, 0, 0, 1]]])
    wait_until(
        lambda: any("stored 1" in t for _, t in fake_systemd.poll(0.1) if t.startswith("STATUS")),
        15.0,
        "a STATUS= line with the stored transform",
    )
    fake_systemd.poll(1.0)
    writer.signal(signal.SIGTERM)
    assert writer.wait_exit() == 0
    fake_systemd.poll(0.3)
    kinds = fake_systemd.kinds()
    assert kinds[0] == "READY" and kinds[-1] == "STOPPING", kinds
    middle = set(kinds[1:-1])
    assert middle == {"STATUS", "WATCHDOG"}, kinds
    ready = fake_systemd.poll()[0][1].split("\n")
    assert ready[1].startswith("STATUS=frames 0, stored 0, rejected 0"), ready
    # the watchdog's period is 2 s: it is kept alive every half second (a quarter of it), and
    # never left for the whole period, even on a loaded machine
    beats = [at for at, text in fake_systemd.poll() if text == "WATCHDOG=1"]
    gaps = [b - a for a, b in zip([ready_at, *beats], beats, strict=False)]
    assert beats and max(gaps) < 2.0, gaps
    assert statistics.median(gaps) < 1.0, gaps


@pytest.mark.slow
@pytest.mark.ros
@needs_ros
def test_a_writer_whose_store_hangs_stops_sending_watchdog_within_the_period(
    procs, segment, tmp_path
):
    fake = FakeSystemd(tmp_path, abstract=False)
    try:
        period_s, hang_s = 2.0, 6.0
        env = {
            "NOTIFY_SOCKET": fake.address,
            "WATCHDOG_USEC": str(int(period_s * 1e6)),
            HANG_STORE_ENV: str(hang_s),
        }
        writer = _writer(procs, segment, env)
        fake.wait_for("READY=1")
        fake.wait_for("WATCHDOG=1")
        fake.poll(1.0)
        hung_at = time.monotonic()
        writer.signal(HANG_STORE_SIGNAL)  # the store's lock is held for hang_s from now on
        fake.poll(hang_s - 0.5)
        beats = [at - hung_at for at, text in fake.poll() if text == "WATCHDOG=1"]
        late = [b for b in beats if b > period_s]
        assert not late, f"WATCHDOG=1 went on after the store hung: {beats}"
        assert any(
            "has not come round" in text
            for at, text in fake.poll()
            if at > hung_at and text.startswith("STATUS=")
        ), fake.poll()[-5:]
        # the store returns: the keep-alive comes back (systemd would have restarted it)
        resumed = fake.wait_for("WATCHDOG=1", 10.0, after=hung_at + period_s)
        assert resumed - hung_at >= hang_s - 0.5
        assert writer.alive()
    finally:
        fake.close()


@pytest.mark.slow
@pytest.mark.ros
@needs_ros
def test_without_watchdog_usec_the_writer_sends_no_watchdog(procs, segment, tmp_path):
    fake = FakeSystemd(tmp_path, abstract=False)
    try:
        procs.env.pop("WATCHDOG_USEC", None)
        writer = _writer(procs, segment, {"NOTIFY_SOCKET": fake.address})
        fake.wait_for("READY=1")
        fake.poll(2.5)
        assert "STATUS" in fake.kinds() and "WATCHDOG" not in fake.kinds(), fake.kinds()
        writer.signal(signal.SIGTERM)
        assert writer.wait_exit() == 0
    finally:
        fake.close()


@pytest.mark.slow
@pytest.mark.ros
@needs_ros
@pytest.mark.parametrize(
    ("given", "nearest"),
    [("segmnt:=/shmtf_typo", "segment"), ("max_frame:=2048", "max_frames")],
)
def test_a_misspelled_parameter_exits_2_naming_the_nearest_and_creates_no_segment(
    procs, given, nearest
):
    """Before, ``-p segmnt:=...`` was ignored and the writer created the default segment."""
    default = Path(f"/dev/shm/shmtf_domain_{procs.env['ROS_DOMAIN_ID']}")
    before = default.exists()
    cmd = [sys.executable, "-m", "shmtf.writer.main", "--ros-args", "-p", given]
    writer = procs.start(cmd, name="writer:typo", env=procs.env)
    assert writer.wait_exit(30.0) == 2, writer.output()
    name = given.split(":=")[0]
    wait_until(
        lambda: f"unknown parameter {name!r} (did you mean {nearest!r}?)" in writer.output(),
        5.0,
        f"the refusal naming {nearest}",
    )
    assert default.exists() == before
