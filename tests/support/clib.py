"""Building libshmtf and the probe programs for the C and C++ tests, and talking to them.

The library is built by the project's CMakeLists.txt with the system compiler and installed
into a scratch prefix; the probes (tests/c/probe.c, probe.cpp) are compiled against that
install as a user's program would be, and answer one command per line (see probe.c).
"""

from __future__ import annotations

import os
import shutil
import struct
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

from support.children import run_child
from support.paths import C_PROGRAMS, REPO

ROOT = REPO
PROBES = C_PROGRAMS


#: SHMTF_CLIB_SANITIZE=1 builds libshmtf and the programs with AddressSanitizer and
#: UndefinedBehaviorSanitizer (any report ends the program with an error, failing its test).
SANITIZE = (
    [
        "-fsanitize=address,undefined",
        "-fno-sanitize-recover=undefined",
        "-fno-omit-frame-pointer",
        "-g",
    ]
    if os.environ.get("SHMTF_CLIB_SANITIZE")
    else []
)


def _run(cmd: list[str], cwd: Path | None = None) -> None:
    res = run_child(cmd, cwd=cwd, timeout=900)
    if res.returncode != 0:
        raise AssertionError(f"{' '.join(cmd)} failed:\n{res.stdout[-4000:]}\n{res.stderr[-4000:]}")


def build_library(work: Path, *, python: bool = False, extra: list[str] | None = None) -> Path:
    """Configure, build and install this repository with CMake; returns the install prefix."""
    build, prefix = work / "build", work / "install"
    cmd = [
        "cmake",
        "-S",
        str(ROOT),
        "-B",
        str(build),
        f"-DCMAKE_INSTALL_PREFIX={prefix}",
        f"-DSHMTF_BUILD_PYTHON={'ON' if python else 'OFF'}",
        f"-DPython3_EXECUTABLE={sys.executable}",
    ]
    if SANITIZE:
        flags = " ".join(SANITIZE)
        cmd += [
            f"-DCMAKE_C_FLAGS={flags}",
            f"-DCMAKE_CXX_FLAGS={flags}",
            f"-DCMAKE_SHARED_LINKER_FLAGS={flags}",
        ]
    _run(cmd + (extra or []))
    _run(["cmake", "--build", str(build), "-j2"])
    _run(["cmake", "--install", str(build)])
    return prefix


def ros_include_flags() -> list[str]:
    """-I flags for the ROS message headers the wheels put in the venv's include/ (may be none)."""
    inc = Path(sys.prefix) / "include"
    return [f"-I{d}" for d in sorted(inc.iterdir()) if d.is_dir()] if inc.is_dir() else []


def compile_probe(prefix: Path, out: Path, lang: str, flags: list[str] | None = None) -> Path:
    """Compile probe.c (lang "c") or probe.cpp ("c++") against the installed library."""
    inc, lib = prefix / "include" / "shmtf", prefix / "lib"
    if lang == "c":
        cmd = ["gcc", "-std=c11", "-O2", "-Wall", "-Werror", str(PROBES / "probe.c")]
    else:
        cmd = ["g++", "-std=c++17", "-O2", "-Wall", "-Wextra", "-Werror", str(PROBES / "probe.cpp")]
    cmd += [
        f"-I{inc}",
        *(flags or []),
        *SANITIZE,
        f"-L{lib}",
        "-lshmtf",
        f"-Wl,-rpath,{lib}",
        "-o",
        str(out),
    ]
    _run(cmd)
    return out


def have_compilers() -> bool:
    return all(shutil.which(t) for t in ("cmake", "gcc", "g++"))


@dataclass
class Reply:
    """One answer: ok with fields and extra lines, or err with status, exception and message."""

    ok: bool
    fields: list[str]
    lines: list[str]
    text: str = ""

    @property
    def exception(self) -> str:
        return self.fields[1] if not self.ok else ""

    @property
    def message(self) -> str:
        return unescape(self.fields[2]) if not self.ok else ""


def unescape(s: str) -> str:
    out, i = [], 0
    while i < len(s):
        if s[i] == "\\" and i + 1 < len(s):
            out.append({"n": "\n", "t": "\t", "\\": "\\"}[s[i + 1]])
            i += 2
        else:
            out.append(s[i])
            i += 1
    return "".join(out)


def ask(probe: Path, commands: list[str], env: dict[str, str] | None = None) -> list[Reply]:
    """Send commands (tab-separated fields) to a probe; parse one Reply per command."""
    data = ("\n".join(commands) + "\n").encode()
    res = subprocess.run(
        [str(probe)],
        input=data,
        capture_output=True,
        check=True,
        timeout=600,
        env={**os.environ, **(env or {})},
    )
    out = res.stdout
    replies, pos = [], 0
    for cmd in commands:
        end = out.index(b"\n", pos)
        head = out[pos:end].decode()
        pos = end + 1
        parts = head.split("\t")
        if parts[0] == "err":
            replies.append(Reply(False, parts[1:], []))
            continue
        name = cmd.split("\t")[0]
        rep = Reply(True, parts[1:], [])
        if name in ("many", "points"):
            k = int(cmd.split("\t")[3])
            for _ in range(k):
                end = out.index(b"\n", pos)
                rep.lines.append(out[pos:end].decode())
                pos = end + 1
        elif name in ("yaml", "string"):
            n = int(parts[1])
            rep.text = out[pos : pos + n].decode()
            pos += n + 1
        elif name == "frames":
            for _ in range(int(parts[1])):
                end = out.index(b"\n", pos)
                rep.lines.append(out[pos:end].decode())
                pos = end + 1
        replies.append(rep)
    return replies


def bits(values: list[float] | tuple[float, ...]) -> bytes:
    """The IEEE-754 bytes of doubles: equal bits, not merely equal values."""
    return struct.pack(f"<{len(values)}d", *values)


def hex_floats(fields: list[str]) -> list[float]:
    return [float.fromhex(f) for f in fields]


def compile_cpp(prefix: Path, source: Path, out: Path, flags: list[str] | None = None) -> Path:
    """Compile a C++17 program against the installed library (and the ROS headers if found)."""
    inc, lib = prefix / "include" / "shmtf", prefix / "lib"
    _run(
        [
            "g++",
            "-std=c++17",
            "-O2",
            "-Wall",
            "-Wextra",
            "-Werror",
            str(source),
            f"-I{inc}",
            *ros_include_flags(),
            *(flags or []),
            *SANITIZE,
            f"-L{lib}",
            "-lshmtf",
            f"-Wl,-rpath,{lib}",
            "-pthread",
            "-o",
            str(out),
        ]
    )
    return out
