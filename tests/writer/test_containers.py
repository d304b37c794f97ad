"""Readers and writers in containers, built from Linux namespaces with ``unshare`` (no engine).

A container is a set of namespaces. Here a "container" is ``unshare --user --map-root-user
--mount --pid --fork --ipc --mount-proc``, and inside it a second user namespace that maps its
root to uid 4242, so the process runs as another user, as in a rootless container (the venv's
python lives under a 0700 home, which ``setpriv --reuid`` could not start). It has its own pid,
mount and IPC namespaces; its /dev/shm is the host's (``docker run --ipc=host`` or
``-v /dev/shm:/dev/shm``) unless ``private_shm`` mounts a tmpfs of its own there first (Docker's
default).

The writer is the real ``shmtf-writer`` with a real rclpy publisher over Fast DDS.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import signal
import subprocess
import sys
import uuid
from pathlib import Path

import pytest
import yaml
from shmtf.reader import WriterStatus, snapshot
from support.dump import schema_validator
from support.paths import REPO, SUPPORT
from support.writer import S, needs_ros, wait_alive, wait_until

CHILD = SUPPORT / "container_child.py"
UID = 4242
Q90Z = [0.0, 0.0, math.sin(math.pi / 4), math.cos(math.pi / 4)]


def _why_no_namespaces() -> str | None:
    if os.geteuid() != 0:
        return "needs root (unshare of pid, mount and IPC namespaces)"
    if shutil.which("unshare") is None:
        return "needs unshare (util-linux)"
    return None


needs_unshare = pytest.mark.skipif(
    _why_no_namespaces() is not None, reason=str(_why_no_namespaces())
)


def in_namespaces(test):
    """Marks of a test that starts ROS processes and namespaces."""
    for mark in (pytest.mark.slow, pytest.mark.ros, needs_ros, needs_unshare):
        test = mark(test)
    return test


def contained(cmd: list[str], *, private_shm: bool = False) -> list[str]:
    """``cmd`` in pid, mount, IPC and user namespaces of its own, as uid 4242."""
    shm = "mount -t tmpfs -o mode=1777 tmpfs /dev/shm && " if private_shm else ""
    inner = f'{shm}exec unshare --user --map-user={UID} --map-group={UID} -- "$@"'
    return [
        "unshare",
        "--user",
        "--map-root-user",
        "--mount",
        "--pid",
        "--fork",
        "--ipc",
        "--mount-proc",
        "--",
        "sh",
        "-c",
        inner,
        "sh",
        *cmd,
    ]


def reader_cmd(segment: str) -> list[str]:
    return [sys.executable, str(CHILD), "reader", segment]


def dump_cmd(segment: str, *args: str) -> list[str]:
    return [sys.executable, "-m", "shmtf.tools.dump", "--segment", segment, "--color=never", *args]


def run(cmd: list[str], env: dict[str, str], timeout: float = 60.0) -> subprocess.CompletedProcess:
    return subprocess.run(
        cmd, env=env, capture_output=True, text=True, timeout=timeout, check=False
    )


def tf(parent: str, child: str, stamp_ns: int, xyz: list[float], q: list[float] | None = None):
    return [parent, child, int(stamp_ns), xyz, q or [0.0, 0.0, 0.0, 1.0]]


def prefix() -> str:
    return "c" + uuid.uuid4().hex[:6] + "_"


def publish_tree(procs, segment: str, p: str) -> None:
    """A publisher, matched by the writer, sends a small tree; waits until all is stored."""
    pub = procs.role("pub", "shmtf_container_pub")
    for topic in ("/tf", "/tf_static"):
        assert pub.call("wait_subs", topic=topic, count=1)["count"] >= 1
    for k in range(4):
        stamp = 100 * S + k * S // 10
        pub.call(
            "tf",
            transforms=[
                tf(p + "map", p + "odom", stamp, [k * 0.3, 1.0, 0.0], Q90Z),
                tf(p + "odom", p + "base", stamp, [0.1 * k, -0.5, 0.25]),
            ],
        )
    pub.call("static", transforms=[tf(p + "base", p + "lidar", 0, [0.5, 0.0, 1.5], Q90Z)])
    wait_until(lambda: int(snapshot(segment).header["stored"]) >= 9, 20.0, "9 transforms stored")


def queries(p: str) -> list[dict]:
    """Exact, interpolated, latest, static-through-dynamic, and failing lookups."""
    out = []
    for target, source in (
        (p + "map", p + "lidar"),
        (p + "map", p + "base"),
        (p + "odom", p + "lidar"),
    ):
        for t in (0, 100 * S, 100 * S + S // 20, 100 * S + 3 * S // 10, 100 * S + 123_456_789):
            out.append({"target": target, "source": source, "time": t})
    out.append({"target": p + "map", "source": p + "base", "time": 99 * S})  # extrapolation
    out.append({"target": p + "map", "source": p + "nowhere", "time": 0})  # unknown frame
    return out


def ask_all(child, qs: list[dict]) -> list[dict]:
    replies = []
    for q in qs:
        reply = child.call("lookup", **q)
        reply.pop("event", None)
        replies.append(reply)
    return replies


def wait_status(child, want: str, timeout: float = 15.0) -> dict:
    return wait_until(
        lambda: (r := child.call("status"))["buffer"] == want and r["snapshot"] == want and r,
        timeout,
        f"the contained reader to judge the writer {want}",
    )


# ---------------------------------------------------------------- sharing the host's /dev/shm


@in_namespaces
def test_a_contained_reader_as_another_uid_gets_the_host_readers_answers(procs, segment):
    writer = procs.writer(segment)
    wait_alive(segment, writer)
    p = prefix()
    publish_tree(procs, segment, p)
    host = procs.start(reader_cmd(segment), name="host-reader")
    inside = procs.start(contained(reader_cmd(segment)), name="contained-reader")
    me, them = host.wait_event("ready"), inside.wait_event("ready")
    assert them["uid"] == UID and them["pidns"] != me["pidns"], them
    assert them["pid"] != inside.pid  # it sees itself by another pid than the host does
    qs = queries(p)
    want, got = ask_all(host, qs), ask_all(inside, qs)
    assert got == want
    assert sum(r["ok"] for r in want) == 15 and want[-2]["type"] == "ExtrapolationException"


@in_namespaces
def test_a_contained_reader_judges_the_writer_alive_and_stale_though_its_pid_means_nothing_there(
    procs, segment
):
    writer = procs.writer(segment)
    wait_alive(segment, writer)
    inside = procs.start(contained(reader_cmd(segment)), name="contained-reader")
    inside.wait_event("ready")
    alive = wait_status(inside, "alive")
    assert alive["header_pid"] == writer.pid  # the host's pid, which names nothing in there
    writer.signal(signal.SIGSTOP)  # hung: the lock is held, the heartbeat stops
    try:
        wait_status(inside, "stale")
    finally:
        writer.signal(signal.SIGCONT)
    wait_status(inside, "alive")
    writer.signal(signal.SIGKILL)  # crashed: no heartbeat, no lock
    writer.wait_exit()
    wait_status(inside, "stale")


@in_namespaces
def test_a_contained_reader_follows_a_writer_restart(procs, segment):
    p = prefix()
    first = procs.writer(segment)
    wait_alive(segment, first)
    publish_tree(procs, segment, p)
    inside = procs.start(contained(reader_cmd(segment)), name="contained-reader")
    inside.wait_event("ready")
    lookup = {"target": p + "map", "source": p + "base", "time": 0}
    before = inside.call("lookup", **lookup)
    assert before["ok"], before
    incarnation = inside.call("status")["incarnation"]
    first.signal(signal.SIGTERM)
    assert first.wait_exit() == 0
    wait_status(inside, "closed")
    second = procs.writer(segment)
    wait_alive(segment, second)
    pub = procs.role("pub", "shmtf_container_pub2")
    assert pub.call("wait_subs", topic="/tf", count=1)["count"] >= 1
    pub.call("tf", transforms=[tf(p + "map", p + "base", 200 * S, [7.0, 8.0, 9.0])])

    def moved() -> dict | None:
        reply = inside.call("lookup", **lookup)
        return reply if reply["ok"] and reply["stamp"] == 200 * S else None

    after = wait_until(moved, 20.0, "the contained reader to read the new writer's transform")
    assert [float.fromhex(v) for v in after["translation"]] == [7.0, 8.0, 9.0]
    status = wait_status(inside, "alive")
    assert status["incarnation"] != incarnation


@in_namespaces
def test_dump_in_a_container_shows_the_writers_health_without_a_misleading_pid(procs, segment):
    writer = procs.writer(segment)
    wait_alive(segment, writer)
    inside = run(contained(dump_cmd(segment)), procs.env)
    assert inside.returncode == 0, inside.stderr
    line = next(ln for ln in inside.stdout.splitlines() if ln.startswith("writer "))
    assert f"in another pid namespace (pid {writer.pid} there)" in line and "alive" in line
    assert f"writer       pid {writer.pid}" not in inside.stdout
    doc = json.loads(run(contained(dump_cmd(segment, "--json")), procs.env).stdout)
    assert doc["segment"]["writer"]["pid"] == writer.pid
    assert doc["segment"]["writer"]["pid_here"] is None
    assert schema_validator()(doc) == []
    host = run(dump_cmd(segment), procs.env)
    assert f"writer       pid {writer.pid}  alive" in host.stdout, host.stdout


@in_namespaces
def test_dump_on_the_host_names_a_contained_writer_by_its_host_pid(procs, segment):
    cmd = [sys.executable, "-m", "shmtf.writer.main", "--ros-args", "-p", f"segment:={segment}"]
    writer = procs.start(contained(cmd), name=f"writer:contained:{segment}")
    procs.segments.append(segment)

    def alive():
        snap = snapshot(segment)
        return snap.status is WriterStatus.ALIVE and snap

    snap = wait_until(alive, 30.0, "the contained writer alive")
    inner = int(snap.header["writer_pid"])
    # the writer is the namespace's first process (sh exec'd unshare, which exec'd python)
    assert inner != writer.pid and snap.writer_pid_here not in (None, 0, inner)
    host = run(dump_cmd(segment), procs.env)
    assert f"pid {snap.writer_pid_here} ({inner} in its own pid namespace)  alive" in host.stdout
    doc = json.loads(run(dump_cmd(segment, "--json"), procs.env).stdout)
    assert doc["segment"]["writer"]["pid"] == inner
    assert doc["segment"]["writer"]["pid_here"] == snap.writer_pid_here
    assert schema_validator()(doc) == []


@in_namespaces
def test_a_second_writer_in_another_pid_namespace_is_refused_with_exit_3(procs, segment):
    first = procs.writer(segment)
    wait_alive(segment, first)
    cmd = [sys.executable, "-m", "shmtf.writer.main", "--ros-args", "-p", f"segment:={segment}"]
    second = procs.start(contained(cmd), name="writer2:contained")
    assert second.wait_exit(60.0) == 3, second.output()
    assert "another shmtf writer" in second.output()
    assert wait_alive(segment, first).header["writer_pid"] == first.pid  # untouched


@in_namespaces
def test_a_second_writer_in_another_pid_namespace_names_the_owner_as_it_holds_there(procs, segment):
    """The refusal names the first writer so that it holds in the second one's pid namespace.

    The header's pid is a pid in the first writer's namespace: printed bare it names no process,
    or another one, in the second's. The message must say that the owner is in another pid
    namespace (or name it by a pid valid there).
    """
    first = procs.writer(segment)
    wait_alive(segment, first)
    cmd = [sys.executable, "-m", "shmtf.writer.main", "--ros-args", "-p", f"segment:={segment}"]
    second = procs.start(contained(cmd), name="writer2:contained")
    assert second.wait_exit(60.0) == 3, second.output()
    text = second.output()
    assert "pid namespace" in text, text
    assert f"(pid {first.pid})" not in text, text


# ---------------------------------------------------------------- a private /dev/shm


@in_namespaces
def test_a_container_with_a_private_dev_shm_says_the_segment_is_not_visible_and_how_to_share(
    procs, segment
):
    writer = procs.writer(segment)
    wait_alive(segment, writer)  # the segment exists, on the host's /dev/shm
    code = (
        "import shmtf, sys\n"
        "try:\n"
        f"    shmtf.Buffer(name={segment!r}, require_writer=True)\n"
        "except shmtf.SegmentNotFoundError as exc:\n"
        "    print('attach:', exc)\n"
        f"buf = shmtf.Buffer(name={segment!r})\n"
        "try:\n"
        "    buf.lookup('map', 'base', 0)\n"
        "except shmtf.LookupException as exc:\n"
        "    print('lookup:', exc)\n"
    )
    res = run(contained([sys.executable, "-c", code], private_shm=True), procs.env)
    assert res.returncode == 0, res.stderr
    lines = dict(ln.split(": ", 1) for ln in res.stdout.splitlines())
    for text in (lines["attach"], lines["lookup"]):
        assert "the shmtf writer is not running, or its segment is not visible here" in text
        assert "runs in a container (its own pid namespace, its own IPC namespace" in text
        assert "--ipc=host" in text and "-v /dev/shm:/dev/shm" in text and segment in text
    assert lines["lookup"].startswith('"map" passed to lookupTransform argument target_frame')
    dump = run(contained(dump_cmd(segment), private_shm=True), procs.env)
    assert dump.returncode == 3, dump.stderr
    assert "not visible here" in dump.stderr and "--ipc=host" in dump.stderr


@in_namespaces
def test_a_container_that_sees_other_segments_lists_them_instead(procs, segment):
    """With the host's /dev/shm but another name (another ROS_DOMAIN_ID): the visible are listed."""
    writer = procs.writer(segment)
    wait_alive(segment, writer)
    code = (
        "import shmtf\n"
        "try:\n"
        f"    shmtf.Buffer(name={segment + '_other'!r}, require_writer=True)\n"
        "except shmtf.SegmentNotFoundError as exc:\n"
        "    print(exc)\n"
    )
    res = run(contained([sys.executable, "-c", code]), procs.env)
    assert "shmtf segments here: " in res.stdout and repr(segment) in res.stdout, res.stdout
    assert "not visible" not in res.stdout


# ---------------------------------------------------------------- docs/containers.md


def _compose() -> dict:
    text = (REPO / "docs" / "containers.md").read_text("utf-8")
    block = text.split("```yaml\n", 1)[1].split("```", 1)[0]
    return yaml.safe_load(block)


def _shares_dev_shm(service: dict, writer: str) -> bool:
    volumes = [str(v).split(":")[:2] for v in service.get("volumes", [])]
    return (
        service.get("ipc") in ("host", f"service:{writer}") or ["/dev/shm", "/dev/shm"] in volumes
    )


def test_the_compose_file_runs_one_writer_and_nodes_that_share_its_dev_shm():
    doc = _compose()
    services = doc["services"]
    writers = [n for n, s in services.items() if "shmtf-writer" in " ".join(s.get("command", []))]
    assert len(writers) == 1, writers
    (writer,) = writers
    nodes = [n for n in services if n != writer]
    assert len(nodes) >= 2
    assert services[writer].get("ipc") in ("host", "shareable")  # nodes can join it
    for name in nodes:
        node = services[name]
        assert _shares_dev_shm(node, writer), name
        assert writer in node.get("depends_on", []), name  # (start-up order does not matter,
        # but a node on ipc: service:<writer> needs the writer's container to exist)
    for name, service in services.items():
        env = dict(str(e).split("=", 1) for e in service.get("environment", []))
        assert env.get("ROS_DOMAIN_ID") == "${ROS_DOMAIN_ID:-0}", name  # one domain, one segment
        assert service.get("network_mode") == "host", name  # DDS discovery between containers
    assert Path(REPO / "docs" / "containers.md").read_text("utf-8").count("```yaml") == 1
