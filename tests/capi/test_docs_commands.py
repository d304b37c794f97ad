"""The newcomer's commands of docs/cpp.md and docs/ros.md, run as they stand in the docs.

Each test takes a shell block from the doc, verbatim, and runs it with bash in a scratch
directory laid out like the clone (its ``.venv`` is this venv, ``tests/capi/c/example.cpp`` a
copy), so nothing is written into the repository. The libshmtf they build against is the one
``tools/dev/bootstrap.sh`` installed into the venv, as after the README's set-up.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from support.paths import C_PROGRAMS, REPO
from support.store import S, open_store_and_buffer, unique_name

from shmtf import Buffer, LookupException

VENV = Path(sys.prefix)
EPOCH = 1_700_000_000 * S
NEEDS = ("g++", "cmake", "pkg-config")

needs_tools = pytest.mark.skipif(
    not all(shutil.which(t) for t in NEEDS), reason=f"needs {', '.join(NEEDS)}"
)


def doc_section(doc: str, heading: str) -> str:
    """The text of one ``## heading`` section of a doc under docs/."""
    text = (REPO / "docs" / doc).read_text()
    start = text.index(f"\n## {heading}\n")
    end = text.find("\n## ", start + 1)
    return text[start : end if end >= 0 else None]


def shell_blocks(section: str) -> list[str]:
    """The ```sh blocks of a section, in order."""
    return re.findall(r"```sh\n(.*?)```", section, flags=re.S)


def clone_like(tmp: Path) -> Path:
    """A directory with what the commands use from a clone: .venv and the example's source."""
    (tmp / ".venv").symlink_to(VENV)
    (tmp / "tests" / "capi" / "c").mkdir(parents=True)
    shutil.copy(C_PROGRAMS / "example.cpp", tmp / "tests" / "capi" / "c" / "example.cpp")
    return tmp


def clean_env(**extra: str) -> dict[str, str]:
    """The environment of a fresh shell: no venv active, no ROS prefixes, no pkg-config path."""
    env = {
        k: v
        for k, v in os.environ.items()
        if k
        not in {
            "VIRTUAL_ENV",
            "AMENT_PREFIX_PATH",
            "CMAKE_PREFIX_PATH",
            "PKG_CONFIG_PATH",
            "LD_LIBRARY_PATH",
            "_ROS_WHEELS_BOOTSTRAP_COMPLETE",
        }
    }
    env["PATH"] = "/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin"
    env.update(extra)
    return env


def run_block(block: str, cwd: Path, env: dict[str, str]) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        ["bash", "-e", "-c", block],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
        check=False,
    )


@pytest.fixture(scope="module")
def venv_libshmtf() -> Path:
    pc = VENV / "lib" / "pkgconfig" / "shmtf.pc"
    assert pc.exists(), f"{pc} missing: tools/dev/bootstrap.sh installs libshmtf into the venv"
    return pc


def check_example_output(out: str, yaml: str) -> None:
    lines = out.splitlines()
    assert lines[0] == "base_link at (1.000, 2.000) in map", out
    assert lines[1].startswith('no lidar_top yet: "lidar_top" passed to lookupTransform'), out
    assert out.endswith(yaml)


@needs_tools
@pytest.mark.parametrize("way", ["pkg-config", "cmake"])
def test_cpp_md_example_builds_and_runs_with_the_docs_commands(tmp_path, venv_libshmtf, way):
    blocks = shell_blocks(doc_section("cpp.md", "Building the example"))
    assert len(blocks) == 2, "docs/cpp.md: one block for pkg-config, one for CMake"
    block = blocks[0] if way == "pkg-config" else blocks[1]
    assert ("pkg-config" in block) == (way == "pkg-config")
    cwd = clone_like(tmp_path)
    with open_store_and_buffer() as (store, buf):
        store.set_transform("map", "base_link", EPOCH, (1.0, 2.0, 0.0), (0.0, 0.0, 0.0, 1.0))
        res = run_block(block, cwd, clean_env(SHMTF_SEGMENT=store.name))
        yaml = buf.all_frames_as_yaml()
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    # the program is the last command: its output ends the block's output
    check_example_output(res.stdout[res.stdout.index("base_link at") :], yaml)
    if way == "cmake":  # geometry_msgs came through shmtf::shmtf, not the consumer's CMake
        assert "geometry_msgs" not in block


def ros_md_exports() -> list[str]:
    """docs/ros.md's colcon block: its venv activation and its export line, verbatim."""
    section = (REPO / "docs" / "ros.md").read_text()
    (block,) = [b for b in shell_blocks(section) if "colcon build" in b]
    lines = block.splitlines()
    keep = lines[lines.index(". src/shmtf/.venv/bin/activate") :][:2]
    assert keep[1].startswith("export "), block
    assert (
        "AMENT_PREFIX_PATH=$VIRTUAL_ENV" in keep[1] and "CMAKE_PREFIX_PATH=$VIRTUAL_ENV" in keep[1]
    )
    return keep


def configure(tmp: Path, prelude: list[str]) -> subprocess.CompletedProcess[str]:
    """CMake's configure step of this repository (what colcon build runs first)."""
    cmd = [
        *prelude,
        f'cmake -S {REPO} -B {tmp / "build"} -DPython3_EXECUTABLE="$VIRTUAL_ENV/bin/python"',
    ]
    return run_block("\n".join(cmd), tmp, clean_env())


@needs_tools
@pytest.mark.skipif(
    not (VENV / "include" / "rcl" / "rcl" / "rcl.h").exists(), reason="no rcl headers in the venv"
)
def test_ros_md_exports_give_the_c_take_loop_and_the_message_headers(tmp_path):
    activate, export = ros_md_exports()
    activate = activate.replace("src/shmtf/.venv", str(VENV))
    res = configure(tmp_path, [activate, export])
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    assert "shmtf: building the C take loop (shmtf._rclloop)" in res.stdout
    assert "carries the C++ message headers of geometry_msgs" in res.stdout
    assert "CMake Warning" not in res.stderr, res.stderr


@needs_tools
@pytest.mark.skipif(
    not (VENV / "include" / "rcl" / "rcl" / "rcl.h").exists(), reason="no rcl headers in the venv"
)
def test_a_configure_without_the_exports_warns_that_rcl_is_missing(tmp_path):
    activate, _ = ros_md_exports()
    res = configure(tmp_path, [activate.replace("src/shmtf/.venv", str(VENV))])
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    warning = res.stderr[res.stderr.index("CMake Warning") :]
    assert "rcl not found" in warning and "export AMENT_PREFIX_PATH=$VIRTUAL_ENV" in warning
    assert "building the C take loop" not in res.stdout


def test_writer_md_says_what_a_buffer_does_before_the_writer_is_up(monkeypatch):
    """docs/writer.md quotes the lookup's message on a host (not in a container, no other
    segment: the variants are shmtf.visibility's, tested in tests/core/test_visibility.py and
    tests/writer/test_containers.py); Buffer() itself does not raise."""
    from shmtf import visibility

    monkeypatch.setattr(visibility, "_own_evidence", lambda: ())
    monkeypatch.setattr(visibility, "_recent_segments", lambda: [])
    text = doc_section("writer.md", "When no writer runs: the fallback")
    (quoted,) = re.findall(r'``("map" passed to lookupTransform.*?)``', text, flags=re.S)
    name = unique_name()
    buf = Buffer(name=name)  # no writer, no segment: no exception
    with pytest.raises(LookupException) as info:
        buf.lookup_transform("map", "odom", 0)
    assert str(info.value) == quoted.replace("/shmtf_domain_0", "/" + name.lstrip("/"))
    assert "never fails because the writer is not running" in text


DOCS = [REPO / "README.md", *sorted((REPO / "docs").glob("*.md"))]


@pytest.mark.parametrize("doc", DOCS, ids=lambda p: p.name)
def test_docs_cite_only_files_inside_the_repository(doc):
    text = doc.read_text()
    for target in re.findall(r"\]\(([^)\s]+)\)", text):
        if re.match(r"[a-z]+:", target) or target.startswith("#"):
            continue  # a web address, or an anchor in the same page
        path = (doc.parent / target.split("#", 1)[0]).resolve()
        assert path.is_relative_to(REPO), f"{doc.name} links outside the repository: {target}"
        assert path.exists(), f"{doc.name} links to a missing file: {target}"
    outside = re.findall(r"(?<![\w/.-])(?:\.\./)*shared/[\w.-]+", text)
    assert not outside, f"{doc.name} cites files outside the repository: {outside}"


#: Paths a doc names that are not in this repository: install layouts, other projects.
NOT_REPO_PATHS = re.compile(r"^(include|share|lib|install|autoware_launch)/|^shmtf/buffer\.hpp$")


@pytest.mark.parametrize("doc", sorted((REPO / "docs").glob("*.md")), ids=lambda p: p.name)
def test_the_repository_files_a_doc_names_exist(doc):
    """A path in backticks that starts in one of the repository's folders names a real file."""
    roots = "tests|tools|shmtf|reader|writer|bench|launch|cmake|docs"
    named = re.findall(rf"`((?:{roots})/[\w./-]*)`", doc.read_text())
    missing = [p for p in named if not NOT_REPO_PATHS.search(p) and not (REPO / p).exists()]
    assert not missing, f"{doc.name} names files that do not exist: {missing}"
