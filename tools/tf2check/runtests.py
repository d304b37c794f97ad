"""Run tf2's own Python tests with shmtf standing in for tf2_ros, tf2_py and the conversions.

Run with an interpreter that has shmtf, rclpy, geometry_msgs, sensor_msgs, numpy, rpyutils
and pytest (the tf2 build's venv has them all)::

    python -m shmtf.tools.tf2check.runtests --geometry2 /path/to/geometry2 \\
        --sensor-msgs-py /path/to/common_interfaces/sensor_msgs_py

The four test files are read from the geometry2 checkout given (``--geometry2``, else
``$SHMTF_GEOMETRY2_SRC``, else ``$SHMTF_TF2_PREFIX/src``); nothing of theirs is copied into
shmtf. Each file runs in its own pytest process (tf2_py's test package asserts that tf2_py was
not imported before it), from its package directory, with the stand-ins of ``standin.py``
first on the path and no inherited ``PYTHONPATH``, so the real tf2 cannot be picked up; a
plugin checks that every tf2 name came from a stand-in. No writer runs: ``SHMTF_SEGMENT`` names
a segment that does not exist.

Prints one line per test (``PASS``, ``FAIL``, ``ERROR``, ``SKIP``, with the first line of the
reason), then ``N passed, M failed``; exits 1 unless all pass.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import uuid
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

from shmtf.tools.tf2check.locate import PREFIX_ENV, locate_build
from shmtf.tools.tf2check.standin import REPORT_ENV, write_standins

__all__ = ["TEST_FILES", "TestResult", "main", "run_file"]

#: tf2's Python tests, as paths in a geometry2 checkout (25 tests in all in tf2 0.36.4).
TEST_FILES = (
    "tf2_ros_py/test/test_buffer.py",
    "tf2_py/test/test_buffer_core.py",
    "tf2_geometry_msgs/test/test_tf2_geometry_msgs.py",
    "tf2_sensor_msgs/test/test_tf2_sensor_msgs.py",
)

GEOMETRY2_ENV = "SHMTF_GEOMETRY2_SRC"
SENSOR_MSGS_PY_ENV = "SHMTF_SENSOR_MSGS_PY"

#: What the tests import besides tf2 (checked first, so a missing one is named once).
NEEDED = (
    "pytest",
    "rclpy",
    "geometry_msgs.msg",
    "sensor_msgs.msg",
    "std_msgs.msg",
    "numpy",
    "rpyutils",
    "sensor_msgs_py.point_cloud2",
    "shmtf",
)


@dataclass
class TestResult:
    """One test's outcome: PASS, FAIL, ERROR or SKIP, and why."""

    file: str
    name: str
    status: str
    reason: str = ""


def _first_line(text: str | None) -> str:
    for raw in (text or "").splitlines():
        line = raw.strip()
        if line:
            return line[:300]
    return ""


def _reason(node: ET.Element) -> str:
    """The most telling line of a failure: the last 'E   ...' line, else the message."""
    text = node.text or ""
    e_lines = [ln[1:].strip() for ln in text.splitlines() if ln.startswith("E ")]
    if e_lines:
        return e_lines[-1][:300]
    return _first_line(node.get("message")) or _first_line(text)


def parse_junit(path: Path, file: str) -> list[TestResult]:
    """The results in a pytest junit XML file."""
    results = []
    for case in ET.parse(path).iter("testcase"):
        name = case.get("name", "?")
        if case.get("classname"):
            name = f"{case.get('classname', '').rsplit('.', 1)[-1]}::{name}"
        status, reason = "PASS", ""
        for tag, label in (("failure", "FAIL"), ("error", "ERROR"), ("skipped", "SKIP")):
            node = case.find(tag)
            if node is not None:
                status, reason = label, _reason(node)
                break
        results.append(TestResult(file, name, status, reason))
    return results


def run_file(
    geometry2: Path,
    rel: str,
    standins: Path,
    extra_path: list[Path],
    env: dict[str, str],
    timeout: float,
) -> tuple[list[TestResult], dict[str, str | None]]:
    """Run one test file in its own pytest process; its results and the import report."""
    package_dir = geometry2 / rel.split("/", 1)[0]
    with tempfile.TemporaryDirectory(prefix="tf2check-") as tmp:
        junit, report = Path(tmp) / "junit.xml", Path(tmp) / "imports.json"
        run_env = dict(env)
        run_env["PYTHONPATH"] = os.pathsep.join(str(p) for p in [standins, *extra_path])
        run_env[REPORT_ENV] = str(report)
        # -P: not the working directory first on sys.path (it holds the real package's
        # sources); importlib mode: pytest does not put the package directory there either.
        cmd = [
            sys.executable,
            "-P",
            "-m",
            "pytest",
            "-q",
            "-p",
            "no:cacheprovider",
            "--import-mode=importlib",
            "-p",
            "shmtf_standin_report",
            f"--junitxml={junit}",
            "-o",
            "junit_family=xunit1",
            str(geometry2 / rel),
        ]
        try:
            done = subprocess.run(
                cmd,
                cwd=package_dir,
                env=run_env,
                capture_output=True,
                text=True,
                timeout=timeout,
                check=False,
            )
        except subprocess.TimeoutExpired:
            return [TestResult(rel, "*", "ERROR", f"timed out after {timeout:g} s")], {}
        results = parse_junit(junit, rel) if junit.exists() else []
        if not results:
            tail = _first_line("\n".join((done.stdout + done.stderr).splitlines()[-5:]))
            results = [TestResult(rel, "*", "ERROR", f"pytest exit {done.returncode}: {tail}")]
        imports = json.loads(report.read_text()) if report.exists() else {}
    return results, imports


def _missing(env: dict[str, str], path: list[Path]) -> list[str]:
    """The needed modules that do not import with this interpreter and path."""
    code = (
        "import importlib, sys\n"
        f"for n in {NEEDED!r}:\n"
        "    try:\n        importlib.import_module(n)\n"
        "    except Exception as e:\n        print(f'{n}: {type(e).__name__}: {e}')\n"
    )
    run_env = dict(env, PYTHONPATH=os.pathsep.join(map(str, path)))
    done = subprocess.run(
        [sys.executable, "-c", code],
        env=run_env,
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    return [ln for ln in done.stdout.splitlines() if ln.strip()]


def _default_geometry2() -> str | None:
    if os.environ.get(GEOMETRY2_ENV):
        return os.environ[GEOMETRY2_ENV]
    if os.environ.get(PREFIX_ENV):
        return str(Path(os.environ[PREFIX_ENV]) / "src")
    return None


def _default_sensor_msgs_py(geometry2: Path) -> str | None:
    if os.environ.get(SENSOR_MSGS_PY_ENV):
        return os.environ[SENSOR_MSGS_PY_ENV]
    beside = geometry2 / "sensor_msgs_py"  # the tf2 build's src/ holds both
    return str(beside) if (beside / "sensor_msgs_py").is_dir() else None


def main(argv: list[str] | None = None) -> int:
    """The command line; see the module docstring."""
    p = argparse.ArgumentParser(
        prog="python -m shmtf.tools.tf2check.runtests", description=__doc__.split("\n\n")[0]
    )
    p.add_argument(
        "--geometry2", help=f"geometry2 checkout (default ${GEOMETRY2_ENV}, else ${PREFIX_ENV}/src)"
    )
    p.add_argument(
        "--sensor-msgs-py",
        help="common_interfaces' sensor_msgs_py package directory "
        f"(default ${SENSOR_MSGS_PY_ENV}, else beside the "
        "geometry2 packages)",
    )
    p.add_argument("--timeout", type=float, default=600.0, help="seconds per test file (600)")
    p.add_argument(
        "--real",
        action="store_true",
        help="check the runner itself: run the tests on the real tf2 build "
        f"(--tf2-prefix or ${PREFIX_ENV}) instead of shmtf; all 25 pass there",
    )
    p.add_argument(
        "--tf2-prefix", help=f"the tf2 build directory, for --real (default ${PREFIX_ENV})"
    )
    p.add_argument(
        "--bare-standins",
        action="store_true",
        help="stand-ins that do not import the rclpy modules tf2_py and tf2_ros import as they "
        "load (rclpy.time, .clock, .duration, .node, .task), to see what shmtf alone gives",
    )
    p.add_argument("--keep-standins", type=Path, help="write the stand-ins here and keep them")
    args = p.parse_args(argv)

    given = args.geometry2 or _default_geometry2()
    if not given:
        print(
            f"tf2check: no geometry2 checkout given: pass --geometry2 or set ${GEOMETRY2_ENV} "
            f"(a clone of ros2/geometry2, branch jazzy, or the src/ of a tf2 build)",
            file=sys.stderr,
        )
        return 2
    geometry2 = Path(given).resolve()
    absent = [rel for rel in TEST_FILES if not (geometry2 / rel).is_file()]
    if absent:
        print(f"tf2check: {geometry2} has no {', '.join(absent)}", file=sys.stderr)
        return 2
    smp = args.sensor_msgs_py or _default_sensor_msgs_py(geometry2)
    extra = [Path(smp).resolve()] if smp else []
    env_extra: dict[str, str] = {}
    if args.real:
        build = locate_build(args.tf2_prefix)
        extra = [*build.python_paths(), *extra]
        lib = str(build.install / "lib")
        env_extra["LD_LIBRARY_PATH"] = os.pathsep.join(
            p for p in (lib, os.environ.get("LD_LIBRARY_PATH", "")) if p
        )
        env_extra["AMENT_PREFIX_PATH"] = os.pathsep.join(
            p for p in (str(build.install), os.environ.get("AMENT_PREFIX_PATH", sys.prefix)) if p
        )

    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env.update(env_extra)
    env["SHMTF_SEGMENT"] = f"shmtf_tf2tests_{uuid.uuid4().hex[:12]}"  # no writer has it
    env.pop("_ROS_WHEELS_BOOTSTRAP_COMPLETE", None)  # let the venv's python set its own paths
    with tempfile.TemporaryDirectory(prefix="tf2check-standin-") as tmp:
        standins = write_standins(
            args.keep_standins or Path(tmp), real=args.real, bare=args.bare_standins
        )
        missing = _missing(env, [standins, *extra])
        if missing:
            print(
                f"tf2check: these do not import with this interpreter ({sys.executable}):",
                file=sys.stderr,
            )
            for line in missing:
                print(f"  {line}", file=sys.stderr)
            if not any(line.startswith("shmtf") for line in missing) and not smp:
                print("  (sensor_msgs_py: pass --sensor-msgs-py)", file=sys.stderr)
        results: list[TestResult] = []
        leaks: list[str] = []
        for rel in TEST_FILES:
            got, imports = run_file(geometry2, rel, standins, extra, env, args.timeout)
            results += got
            for name, file in imports.items():
                inside = file is None or Path(file).resolve().is_relative_to(standins.resolve())
                if not args.real and not inside:
                    leaks.append(f"{rel}: {name} came from {file}, not from a stand-in")
    shm = Path("/dev/shm") / env["SHMTF_SEGMENT"]
    if shm.exists():  # a Buffer must not create the writer's segment
        leaks.append(f"{shm} exists after the run (removed)")
        shm.unlink()

    for r in results:
        print(f"{r.status:5s} {r.file}::{r.name}" + (f": {r.reason}" if r.reason else ""))
    for leak in leaks:
        print(f"LEAK  {leak}")
    passed = sum(r.status == "PASS" for r in results)
    failed = sum(r.status in ("FAIL", "ERROR") for r in results)
    skipped = sum(r.status == "SKIP" for r in results)
    who = "on the real tf2 build" if args.real else "with shmtf standing in"
    print(f"tf2's own tests {who} ({geometry2}):")
    uncollected = sorted(
        {r.file for r in results if r.status == "ERROR" and r.name.endswith(Path(r.file).stem)}
    )
    if uncollected:  # one ERROR stands for all of a file's tests
        print(f"(did not collect, counted as one failure each: {', '.join(uncollected)})")
    print(f"{passed} passed, {failed} failed" + (f", {skipped} skipped" if skipped else ""))
    return 0 if failed == 0 and skipped == 0 and not leaks and passed else 1


if __name__ == "__main__":
    sys.exit(main())
