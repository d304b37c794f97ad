"""What the shmtf-dump tests share: segments the tests write, the CLI as a subprocess, goldens.

Every segment has a unique name and is unlinked afterwards. Stores are made with
``heartbeat_hz=0`` unless a test needs a live writer, so nothing but the test
changes the segment, and the test controls every stamp and the writer's clock.
The heartbeat's age is pinned with the CLI's hidden ``--now-mono``.

Goldens live in tests/golden/dump/. ``SHMTF_REGEN_GOLDEN=1`` rewrites them from
the current output (then review the diff before committing it).
"""

from __future__ import annotations

import contextlib
import json
import math
import mmap
import os
import re
import struct
import subprocess
import uuid
from collections.abc import Callable, Iterator
from concurrent.futures import ThreadPoolExecutor
from typing import Any

from support.children import Child, python_module, run_child
from support.paths import GOLDEN as GOLDEN_DIR
from support.paths import REPO

S = 1_000_000_000
GOLDEN = GOLDEN_DIR / "dump"
SCHEMA = REPO / "docs" / "dump-json-schema.json"
IDENTITY = (0.0, 0.0, 0.0, 1.0)

# header offsets (docs/format.md, section 3)
OFF_VERSION = 8
OFF_HEARTBEAT = 80
OFF_STATE = 68


def yaw(deg: float) -> tuple[float, float, float, float]:
    """The quaternion (x, y, z, w) of a rotation about z."""
    half = math.radians(deg) / 2
    return (0.0, 0.0, math.sin(half), math.cos(half))


def unique_name() -> str:
    return f"shmtf_dump_test_{uuid.uuid4().hex[:12]}"


@contextlib.contextmanager
def store(heartbeat_hz: float = 0.0, **caps: int) -> Iterator[Any]:
    """A TransformStore on a fresh segment, closed and unlinked afterwards."""
    import shmtf.writer as writer

    params = {"max_frames": 16, "ring_capacity": 8, "name_capacity": 64, "cache_time_ns": 10 * S}
    params.update(caps)
    st = writer.TransformStore.create(unique_name(), heartbeat_hz=heartbeat_hz, **params)
    try:
        yield st
    finally:
        st.close()
        st.unlink()


def fill_robot(st: Any) -> None:
    """A small robot: map -> odom -> base_link (dynamic), sensors (static), a few refusals.

    The ring (8) overflows for base_link; refusals: a self transform, a NaN,
    data older than the cache. The writer's clock ends at 103.25 s.
    """
    for k in range(3):
        st.set_transform(
            "map", "odom", (100 + k) * S, (0.5 * k, 0.0, 0.0), yaw(0), authority="amcl"
        )
    for k in range(12):
        st.set_transform(
            "odom",
            "base_link",
            102 * S + k * S // 10,
            (1.0 + 0.1 * k, 2.0, 0.0),
            yaw(90),
            authority="ekf_node",
        )
    st.set_transform(
        "base_link",
        "laser",
        0,
        (0.2, 0.0, 0.3),
        IDENTITY,
        static=True,
        authority="robot_state_publisher",
    )
    st.set_transform(
        "base_link",
        "camera_link",
        0,
        (0.1, 0.0, 0.5),
        IDENTITY,
        static=True,
        authority="robot_state_publisher",
    )
    st.set_transform(
        "camera_link",
        "camera_optical_frame",
        0,
        (0.0, 0.0, 0.0),
        (-0.5, 0.5, -0.5, 0.5),
        static=True,
        authority="robot_state_publisher",
    )
    st.set_transform("odom", "odom", 102 * S, (0, 0, 0), IDENTITY)  # TF_SELF_TRANSFORM
    st.set_transform("odom", "base_link", 102 * S, (math.nan, 0, 0), IDENTITY)  # TF_NAN_INPUT
    st.set_transform("odom", "base_link", 80 * S, (0, 0, 0), IDENTITY)  # TF_OLD_DATA
    st.set_clock(103 * S + 250_000_000)


def header_u64(name: str, offset: int) -> int:
    with open(f"/dev/shm/{name.lstrip('/')}", "rb") as f:
        f.seek(offset)
        return int.from_bytes(f.read(8), "little")


def poke(name: str, offset: int, data: bytes) -> None:
    """Write bytes into the segment as its writer would (to fake a crash, a version, garbage)."""
    fd = os.open(f"/dev/shm/{name.lstrip('/')}", os.O_RDWR)
    try:
        with mmap.mmap(fd, 4096) as m:
            m[offset : offset + len(data)] = data
    finally:
        os.close(fd)


def make_stale(name: str, seconds: float = 5.0) -> None:
    """Set the heartbeat ``seconds`` into the past, as a writer that died that long ago left it."""
    import time

    poke(name, OFF_HEARTBEAT, struct.pack("<Q", time.monotonic_ns() - int(seconds * S)))


def segment_bytes(name: str) -> bytes:
    with open(f"/dev/shm/{name.lstrip('/')}", "rb") as f:
        return f.read()


def clean_env(**extra: str) -> dict[str, str]:
    """The environment for a reproducible run: no colour variables, 100 columns."""
    env = {
        k: v
        for k, v in os.environ.items()
        if k not in ("NO_COLOR", "FORCE_COLOR", "COLUMNS", "LINES", "TERM", "SHMTF_SEGMENT")
    }
    env["COLUMNS"] = "100"
    env["PYTHONIOENCODING"] = "utf-8"
    env.update(extra)
    return {k: v for k, v in env.items() if v != ""}


def run_dump(
    *args: str, env: dict[str, str] | None = None, timeout: float = 30.0
) -> subprocess.CompletedProcess[str]:
    """Run ``python -m shmtf.tools.dump ARGS`` as a real subprocess, pipes for stdout and stderr."""
    return run_child(
        python_module("shmtf.tools.dump", *args),
        env=clean_env() if env is None else env,
        timeout=timeout,
    )


def dump_child(*args: str, env: dict[str, str] | None = None) -> Child:
    """``python -m shmtf.tools.dump ARGS`` running in the background (``with``: killed after)."""
    return Child(
        python_module("shmtf.tools.dump", *args),
        name="shmtf-dump",
        env=clean_env() if env is None else env,
        events=False,
    )


def run_many(
    runs: dict[str, Any], env: dict[str, str] | None = None, workers: int = 4
) -> dict[str, subprocess.CompletedProcess[str]]:
    """Run several shmtf-dump command lines at once (each is a process that mostly imports numpy).

    A run is a list of arguments (run with ``env``) or a pair (arguments, its own env).
    """

    def start(run: Any) -> subprocess.CompletedProcess[str]:
        args, own_env = run if isinstance(run, tuple) else (run, env)
        return run_dump(*args, env=own_env)

    with ThreadPoolExecutor(max_workers=workers) as pool:
        futures = {key: pool.submit(start, run) for key, run in runs.items()}
        return {key: f.result() for key, f in futures.items()}


def transcript(proc: subprocess.CompletedProcess[str], st: Any, shown: str) -> str:
    """A run as a golden holds it: command, exit code, stdout, stderr; run-to-run values masked."""
    return mask(
        f"$ shmtf-dump {shown}\nexit: {proc.returncode}\n--- stdout\n{proc.stdout}"
        f"--- stderr\n{proc.stderr}",
        st,
    )


def pinned(st: Any, heartbeat_age_s: float = 0.25) -> list[str]:
    """Arguments that pin the heartbeat's age: ``--now-mono`` = heartbeat + age."""
    hb = header_u64(st.name, OFF_HEARTBEAT)
    return ["--segment", st.name, "--now-mono", str(hb + int(heartbeat_age_s * S))]


def mask(text: str, st: Any) -> str:
    """Replace what changes from run to run (name, pid, incarnation, creation time) by tags."""
    head = st.header()
    text = text.replace(st.name, "<SEGMENT>")
    text = text.replace(f"{int(head['incarnation']):#018x}", "<INCARNATION>")
    text = re.sub(rf"(pid\"?:? ){head['writer_pid']}\b", r"\1<PID>", text)
    text = text.replace(str(head["created_realtime_ns"]), "<CREATED_NS>")
    text = re.sub(r"\d{4}-\d\d-\d\d \d\d:\d\d:\d\d UTC", "<CREATED>", text)
    return re.sub(r'"last_insert_mono_ns": \d+', '"last_insert_mono_ns": "<MONO>"', text)


def check_golden(name: str, text: str) -> None:
    """Compare ``text`` with tests/golden/dump/NAME, or rewrite it under SHMTF_REGEN_GOLDEN=1."""
    path = GOLDEN / name
    if os.environ.get("SHMTF_REGEN_GOLDEN") == "1":
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text, encoding="utf-8")
        return
    assert path.exists(), f"no golden {path}: run with SHMTF_REGEN_GOLDEN=1 to create it"
    expected = path.read_text(encoding="utf-8")
    assert text == expected, f"output differs from {path} (SHMTF_REGEN_GOLDEN=1 regenerates it)"


def schema_validator() -> Callable[[dict[str, Any]], list[str]]:
    """A function returning the schema errors of a document (jsonschema, else a small checker)."""
    schema = json.loads(SCHEMA.read_text())
    try:
        import jsonschema
    except ImportError:
        return lambda doc: mini_validate(schema, doc, schema)
    jsonschema.Draft202012Validator.check_schema(schema)
    validator = jsonschema.Draft202012Validator(schema)
    return lambda doc: [f"{list(e.absolute_path)}: {e.message}" for e in validator.iter_errors(doc)]


_TYPES: dict[str, Callable[[Any], bool]] = {
    "object": lambda v: isinstance(v, dict),
    "array": lambda v: isinstance(v, list),
    "string": lambda v: isinstance(v, str),
    "integer": lambda v: isinstance(v, int) and not isinstance(v, bool),
    "number": lambda v: isinstance(v, (int, float)) and not isinstance(v, bool),
    "boolean": lambda v: isinstance(v, bool),
    "null": lambda v: v is None,
}


def mini_validate(
    node: dict[str, Any], value: Any, root: dict[str, Any], path: str = "$"
) -> list[str]:
    """The subset of JSON Schema that docs/dump-json-schema.json uses, when jsonschema is absent.

    Keywords: $ref, type, const, enum, minimum, pattern, properties, required,
    additionalProperties, items, minItems, maxItems, oneOf, anyOf, not, if/then/else.
    """
    errors: list[str] = []
    if "$ref" in node:
        target: Any = root
        for part in node["$ref"].lstrip("#/").split("/"):
            target = target[part]
        errors += mini_validate(target, value, root, path)
    if "type" in node:
        types = node["type"] if isinstance(node["type"], list) else [node["type"]]
        if not any(_TYPES[t](value) for t in types):
            return [*errors, f"{path}: {value!r} is not of type {types}"]
    if "const" in node and value != node["const"]:
        errors.append(f"{path}: {value!r} != {node['const']!r}")
    if "enum" in node and value not in node["enum"]:
        errors.append(f"{path}: {value!r} not in {node['enum']}")
    if "minimum" in node and _TYPES["number"](value) and value < node["minimum"]:
        errors.append(f"{path}: {value!r} < {node['minimum']}")
    if "pattern" in node and isinstance(value, str) and not re.search(node["pattern"], value):
        errors.append(f"{path}: {value!r} does not match {node['pattern']}")
    if isinstance(value, dict):
        props = node.get("properties", {})
        errors += [f"{path}: missing {k!r}" for k in node.get("required", []) if k not in value]
        for k, v in value.items():
            if k in props:
                errors += mini_validate(props[k], v, root, f"{path}.{k}")
            elif node.get("additionalProperties") is False:
                errors.append(f"{path}: unexpected {k!r}")
            elif isinstance(node.get("additionalProperties"), dict):
                errors += mini_validate(node["additionalProperties"], v, root, f"{path}.{k}")
    if isinstance(value, list):
        if "minItems" in node and len(value) < node["minItems"]:
            errors.append(f"{path}: fewer than {node['minItems']} items")
        if "maxItems" in node and len(value) > node["maxItems"]:
            errors.append(f"{path}: more than {node['maxItems']} items")
        if "items" in node:
            for i, v in enumerate(value):
                errors += mini_validate(node["items"], v, root, f"{path}[{i}]")
    for key in ("oneOf", "anyOf"):
        if key in node:
            passing = [b for b in node[key] if not mini_validate(b, value, root, path)]
            if (key == "oneOf" and len(passing) != 1) or (key == "anyOf" and not passing):
                errors.append(f"{path}: {len(passing)} branches of {key} match")
    if "not" in node and not mini_validate(node["not"], value, root, path):
        errors.append(f"{path}: matches a 'not' schema")
    if "if" in node and not mini_validate(node["if"], value, root, path):
        errors += mini_validate(node.get("then", {}), value, root, path)
    elif "if" in node:
        errors += mini_validate(node.get("else", {}), value, root, path)
    return errors
