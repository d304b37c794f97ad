"""shmtf as a ROS 2 package: `colcon build` of a scratch workspace holding this repository.

colcon comes from PyPI and ament_cmake from the ROS 2 wheels in the venv. The workspace also
holds a small ament_cmake package (tests/capi/colcon/consumer) whose C++ program finds shmtf with
``find_package(shmtf)``, links ``shmtf::shmtf``, and looks up a transform the Python store wrote;
it also builds docs/cpp.md's example, which needs geometry_msgs' headers through shmtf::shmtf.
The launch file must parse and start executables that were installed, with parameters the
writer declares.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
from shmtf.writer.config import PARAMETERS
from support.children import run_child
from support.paths import C_PROGRAMS, TESTS
from support.paths import REPO as ROOT
from support.store import S, open_store_and_buffer

VENV = Path(sys.prefix)


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env["PATH"] = f"{VENV / 'bin'}:{env.get('PATH', '')}"
    for var in ("AMENT_PREFIX_PATH", "CMAKE_PREFIX_PATH"):
        env[var] = str(VENV)
    return env


@pytest.fixture(scope="module")
def workspace(tmp_path_factory) -> Path:
    colcon = VENV / "bin" / "colcon"
    assert colcon.exists(), (
        "colcon is in tools/dev/requirements-test.txt: run tools/dev/bootstrap.sh"
    )
    ws = tmp_path_factory.mktemp("ws")
    shutil.copytree(TESTS / "capi" / "colcon" / "consumer", ws / "src" / "consumer")
    shutil.copy(C_PROGRAMS / "example.cpp", ws / "src" / "consumer" / "example.cpp")
    # --paths: this repository as one package (its .venv holds other package.xml files)
    res = run_child(
        [
            str(colcon),
            "build",
            "--paths",
            str(ROOT),
            str(ws / "src" / "consumer"),
            "--cmake-args",
            f"-DPython3_EXECUTABLE={sys.executable}",
            "-DBUILD_TESTING=OFF",
        ],
        cwd=ws,
        env=_env(),
        timeout=900,
    )
    assert res.returncode == 0, res.stdout[-5000:] + res.stderr[-3000:]
    return ws


def _in_workspace(ws: Path, command: str) -> subprocess.CompletedProcess[str]:
    """Run a shell command with the workspace's install/setup.sh sourced, as a user would."""
    return run_child(
        ["bash", "-c", f". {ws}/install/setup.sh && {command}"], cwd=ws, env=_env(), timeout=120
    )


def test_colcon_installs_the_library_headers_config_pkgconfig_and_executables(workspace):
    pre = workspace / "install" / "shmtf"
    for rel in (
        "include/shmtf/shmtf.h",
        "include/shmtf/shmtf/buffer.hpp",
        "lib/libshmtf.so",
        "lib/pkgconfig/shmtf.pc",
        "share/shmtf/cmake/shmtfConfig.cmake",
        "share/shmtf/package.xml",
        "share/shmtf/launch/shmtf_writer.launch.xml",
        "bin/shmtf-writer",
        "bin/shmtf-dump",
        "lib/shmtf/shmtf_writer",
        "lib/shmtf/shmtf_dump",
    ):
        assert (pre / rel).exists(), rel
    assert list((pre / "lib").glob("python3.*/site-packages/shmtf/_core.*.so"))
    if (VENV / "include" / "rcl" / "rcl" / "rcl.h").exists():  # rcl there: the C take loop too
        assert list((pre / "lib").glob("python3.*/site-packages/shmtf/_rclloop.*.so"))
    pc = (pre / "lib/pkgconfig/shmtf.pc").read_text()
    assert "-lshmtf" in pc and f"prefix={pre}" in pc


def test_the_python_package_and_the_executables_run_from_the_install(workspace):
    res = _in_workspace(
        workspace, "python -c 'import shmtf; print(shmtf.__file__, shmtf.__version__)'"
    )
    assert res.returncode == 0, res.stderr
    where, version = res.stdout.split()
    assert where.startswith(str(workspace / "install" / "shmtf")) and version == shmtf_version()
    if (VENV / "include" / "rcl" / "rcl" / "rcl.h").exists():  # the C take loop loads and runs
        res = _in_workspace(
            workspace,
            "python -c 'from shmtf.ingest.rclloop import unavailable; "
            "import shmtf._rclloop as m; print(m.__file__, unavailable())'",
        )
        assert res.returncode == 0, res.stderr
        where, why = res.stdout.split(maxsplit=1)
        assert where.startswith(str(workspace / "install" / "shmtf")) and why.strip() == "None"
    for exe in ("shmtf_writer", "shmtf_dump"):
        res = _in_workspace(workspace, f"{workspace}/install/shmtf/lib/shmtf/{exe} --help")
        assert res.returncode == 0 and "usage" in res.stdout.lower(), (exe, res.stderr)


def shmtf_version() -> str:
    return (ROOT / "VERSION").read_text().strip()


def test_an_ament_cmake_consumer_looks_up_what_the_python_store_wrote(workspace):
    with open_store_and_buffer() as (store, buf):
        store.set_transform(
            "map",
            "odom",
            1_700_000_000 * S + 250_000_000,
            (1.5, -2.0, 0.25),
            (0.0, 0.0, 0.0, 1.0),
            authority="test",
        )
        exe = workspace / "install" / "shmtf_consumer" / "lib" / "shmtf_consumer" / "lookup"
        res = _in_workspace(workspace, f"{exe} {store.name}")
        assert res.returncode == 0, res.stdout + res.stderr
        t = buf.lookup("map", "odom", 0)
        got = res.stdout.split()
        assert got[:2] == ["map", "odom"]
        assert [float(v) for v in got[2:5]] == t.translation.tolist()
        assert int(got[5]) * S + int(got[6]) == t.stamp_ns


def test_cpp_md_example_builds_in_a_package_that_links_only_shmtf(workspace):
    exe = workspace / "install" / "shmtf_consumer" / "lib" / "shmtf_consumer" / "example"
    with open_store_and_buffer() as (store, buf):
        store.set_transform(
            "map", "base_link", 1_700_000_000 * S, (1.0, 2.0, 0.0), (0.0, 0.0, 0.0, 1.0)
        )
        res = _in_workspace(workspace, f"SHMTF_SEGMENT={store.name} {exe}")
        yaml = buf.all_frames_as_yaml()
    assert res.returncode == 0, res.stdout + res.stderr
    assert res.stdout.splitlines()[0] == "base_link at (1.000, 2.000) in map"
    assert res.stdout.endswith(yaml)


def test_the_launch_file_starts_installed_executables_with_the_writers_parameters(workspace):
    path = (
        workspace / "install" / "shmtf" / "share" / "shmtf" / "launch" / "shmtf_writer.launch.xml"
    )
    root = ET.parse(path).getroot()
    assert root.tag == "launch"
    args = {a.get("name"): a.get("default") for a in root.findall("arg")}
    nodes = list(root.iter("node"))
    assert nodes, "no node in the launch file"
    for node in nodes:
        assert node.get("pkg") == "shmtf"
        exe = workspace / "install" / "shmtf" / "lib" / "shmtf" / node.get("exec", "")
        assert exe.exists() and os.access(exe, os.X_OK), exe
        params = {p.get("name") for p in node.findall("param")}
        assert params <= {*PARAMETERS, "use_sim_time"}, params - {*PARAMETERS, "use_sim_time"}
        assert params | {"segment"} >= {*PARAMETERS}, "every writer parameter can be set"
        # every $(var x) names a declared argument
        text = ET.tostring(node, encoding="unicode")
        assert set(re.findall(r"\$\(var (\w+)\)", text)) <= set(args)
    # the defaults are the writer's
    for name, (default, _) in PARAMETERS.items():
        if name in args and name != "segment":
            assert str(args[name]).lower() == str(default).lower(), name
