"""Packaging: one version, one build definition of the core, and an sdist that builds.

The sdist is built from this tree, a wheel from the sdist, and the wheel installed into a clean
virtual environment, where a lookup runs and the shipped commands start (the tf2 differential,
shmtf-simrobot) (pip's cache serves the build requirements).
"""

from __future__ import annotations

import ast
import os
import re
import sys
import tarfile
import uuid
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

from shmtf.tools.tf2check.locate import PREFIX_ENV
from support.children import run_child
from support.paths import REPO as ROOT

import shmtf

PIP_ENV = {**os.environ, "PIP_DISABLE_PIP_VERSION_CHECK": "1", "PYTHONNOUSERSITE": "1"}


def _run(cmd: list[str], **kw) -> str:
    res = run_child(cmd, env=PIP_ENV, timeout=900, **kw)
    assert res.returncode == 0, f"{cmd}:\n{res.stdout[-3000:]}\n{res.stderr[-3000:]}"
    return res.stdout


def test_the_version_has_one_source():
    version = (ROOT / "VERSION").read_text().strip()
    assert re.fullmatch(r"\d+\.\d+\.\d+", version)
    assert shmtf.__version__ == version
    assert ET.parse(ROOT / "package.xml").getroot().findtext("version") == version
    assert (
        'file(READ "${CMAKE_CURRENT_SOURCE_DIR}/VERSION"' in (ROOT / "CMakeLists.txt").read_text()
    )
    assert (
        "version ="
        not in (ROOT / "pyproject.toml").read_text().split("[tool.setuptools.dynamic]")[0]
    )


def _setup_py_extension() -> tuple[list[str], list[str]]:
    """The shmtf._core Extension's sources and flags (a flags name is read from setup.py)."""
    tree = ast.parse((ROOT / "setup.py").read_text())
    call = next(
        n
        for n in ast.walk(tree)
        if isinstance(n, ast.Call)
        and getattr(n.func, "id", "") == "Extension"
        and n.args
        and ast.literal_eval(n.args[0]) == "shmtf._core"
    )
    kw = {k.arg: k.value for k in call.keywords}
    flags = kw["extra_compile_args"]
    if isinstance(flags, ast.Name):
        flags = next(
            n.value
            for n in tree.body
            if isinstance(n, ast.Assign)
            and any(getattr(t, "id", "") == flags.id for t in n.targets)
        )
    return ast.literal_eval(kw["sources"]), ast.literal_eval(flags)


def test_setup_py_and_cmake_build_the_core_from_the_same_sources_and_flags():
    """Python (setup.py) and C (CMakeLists.txt) compile the core alike: bit-identical answers."""
    sources, flags = _setup_py_extension()
    cmake = (ROOT / "CMakeLists.txt").read_text()
    cmake_flags = re.search(r"set\(SHMTF_CORE_FLAGS(.*?)\)", cmake, re.S).group(1).split()
    assert sorted(f for f in flags if f != "-std=c11") == sorted(cmake_flags)
    assert "C_STANDARD 11" in cmake and "-std=c11" in flags
    reader = re.search(r"set\(SHMTF_READER_SOURCES(.*?)\)", cmake, re.S).group(1).split()
    ext = re.search(r"Python3_add_library\(shmtf_core MODULE WITH_SOABI(.*?)\)", cmake, re.S)
    ext_sources = ext.group(1).split()
    cmake_ext = sorted(
        s.replace("${CORE}", "shmtf/core")
        for part in ext_sources
        for s in (reader if part == "${SHMTF_READER_SOURCES}" else [part])
    )
    assert cmake_ext == sorted(sources)


def test_an_sdist_builds_a_wheel_that_installs_into_a_clean_venv_and_looks_up(tmp_path):
    build_env = tmp_path / "build-env"
    _run([sys.executable, "-m", "venv", str(build_env)])
    py = build_env / "bin" / "python"
    _run([str(py), "-m", "pip", "install", "-q", "setuptools>=77", "wheel", "numpy>=2.0"])
    dist = tmp_path / "dist"
    sdist = (
        _run(
            [
                str(py),
                "-c",
                f"from setuptools import build_meta as b; print(b.build_sdist({str(dist)!r}))",
            ],
            cwd=ROOT,
        )
        .strip()
        .splitlines()[-1]
    )
    with tarfile.open(dist / sdist) as tar:
        names = tar.getnames()
    top = sdist.removesuffix(".tar.gz")
    for needed in (
        "shmtf/core/batch.h",
        "shmtf/core/segment.h",
        "shmtf/include/shmtf.h",
        "shmtf/include/shmtf/buffer.hpp",
        "VERSION",
        "LICENSE",
        "CHANGELOG.md",
        "CMakeLists.txt",
        "package.xml",
        "launch/shmtf_writer.launch.xml",
    ):
        assert f"{top}/{needed}" in names, needed
    wheels = tmp_path / "wheels"
    _run(
        [
            str(py),
            "-m",
            "pip",
            "wheel",
            "-q",
            "--no-build-isolation",
            "--no-deps",
            "-w",
            str(wheels),
            str(dist / sdist),
        ],
        cwd=tmp_path,
    )
    (wheel,) = wheels.glob("shmtf-*.whl")
    contents = zipfile.ZipFile(wheel).namelist()
    assert any(n.startswith("shmtf/_core.") and n.endswith(".so") for n in contents)
    # developer scripts and the C sources stay out of the wheel
    # (tools/dev/ is no package, so nothing of it is in the wheel)
    assert not any(n.startswith("shmtf/tools/dev/") for n in contents)
    for dev in ("shmtf/core/batch.h",):
        assert dev not in contents, dev
    clean = tmp_path / "clean"
    _run([sys.executable, "-m", "venv", str(clean)])
    _run([str(clean / "bin" / "python"), "-m", "pip", "install", "-q", str(wheel)])
    name = f"shmtf_pkg_{uuid.uuid4().hex[:12]}"
    script = f"""
import shmtf
from shmtf.writer import TransformStore
st = TransformStore.create(name={name!r}, max_frames=8, ring_capacity=8, name_capacity=16)
try:
    st.set_transform("map", "odom", 5, (1.0, 2.0, 3.0), (0.0, 0.0, 0.0, 1.0), authority="pkg")
    with shmtf.Buffer(name={name!r}, timeout=1.0) as b:
        t = b.lookup("map", "odom", 0)
        print(shmtf.__file__, shmtf.__version__, t.translation.tolist(), t.stamp_ns)
finally:
    st.close()
    st.unlink()
"""
    out = _run([str(clean / "bin" / "python"), "-c", script], cwd=tmp_path).split()
    assert out[0].startswith(str(clean)), out  # the installed wheel, not this tree
    assert out[1:] == [shmtf.__version__, "[1.0,", "2.0,", "3.0]", "5"]
    assert (clean / "bin" / "shmtf-dump").exists() and (clean / "bin" / "shmtf-writer").exists()
    _shipped_commands_start_from_the_wheel(clean, tmp_path)


def _shipped_commands_start_from_the_wheel(clean: Path, cwd: Path) -> None:
    """The wheel's commands run there, with no ROS, no tf2 build and no repository.

    The differential loads its reference model from the wheel (``shmtf.tools.tf2check
    .reference``), not from a path in this tree; ``shmtf-simrobot`` is a console script.
    """
    env = {k: v for k, v in PIP_ENV.items() if k not in ("PYTHONPATH", PREFIX_ENV)}
    py = str(clean / "bin" / "python")
    assert (clean / "bin" / "shmtf-simrobot").exists(), "shmtf-simrobot is no console script"
    for cmd, needle in (
        ([py, "-m", "shmtf.tools.tf2check.differential", "--help"], "--tf2-prefix"),
        ([str(clean / "bin" / "shmtf-simrobot"), "--help"], "shmtf-simrobot"),
    ):
        done = run_child(cmd, env=env, cwd=cwd, timeout=120)
        assert done.returncode == 0, f"{cmd}:\n{done.stdout[-2000:]}\n{done.stderr[-3000:]}"
        assert needle in done.stdout, done.stdout
    where = [py, "-c", "import shmtf.tools.tf2check.reference as r; print(r.__file__)"]
    done = run_child(where, env=env, cwd=cwd, check=True)
    assert done.stdout.strip().startswith(str(clean)), done.stdout  # the wheel's, not this tree's
