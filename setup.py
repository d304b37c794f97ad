"""Build the C11 core of shmtf (``shmtf._core``), the conversion kernels (``shmtf._msgkernels``)
and, where rcl is found, the C take loop (``shmtf._rclloop``); everything else is declared in
pyproject.toml.

CMakeLists.txt builds the same _core sources with the same flags (libshmtf and, in a colcon
workspace, this extension): tests/test_packaging.py holds the two lists equal.

``shmtf._rclloop`` is optional: it is built only when rcl's headers and ``librcl`` are found at
build time (the venv of the ROS wheels, ``$SHMTF_RCL_PREFIX``, or a sourced ROS 2 install via
``$AMENT_PREFIX_PATH``), and a failed build of it is not an error. Without it the writer takes
/tf in Python (the log says which path runs).
"""

import os
import sys
from pathlib import Path

import numpy
from setuptools import Extension, setup

HERE = Path(__file__).resolve().parent
VERSION = (HERE / "VERSION").read_text(encoding="utf-8").strip()

CFLAGS = [
    "-std=c11", "-O3", "-Wall", "-Wextra", "-Wno-missing-field-initializers",
    # errno is never read, so sqrt can be an instruction; no FMA contraction, so
    # results are the same on x86-64 and aarch64 and follow tf2's operation order.
    # Floating-point traps are never enabled, so the batch kernel's selects may
    # compute both arms and vectorise (values and rounding are unchanged).
    "-fno-math-errno", "-fno-trapping-math", "-ffp-contract=off",
]


def _rcl_prefix():
    """The first prefix holding include/rcl/rcl/rcl.h and lib/librcl.so, or None."""
    exe_prefix = os.path.dirname(os.path.dirname(os.path.abspath(sys.executable)))
    candidates = [os.environ.get("SHMTF_RCL_PREFIX", ""), sys.prefix, exe_prefix]
    candidates += os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep)
    for prefix in filter(None, candidates):
        if os.path.isfile(os.path.join(prefix, "include", "rcl", "rcl", "rcl.h")) and os.path.isfile(
            os.path.join(prefix, "lib", "librcl.so")
        ):
            return prefix
    return None


def _rclloop():
    prefix = _rcl_prefix()
    if prefix is None or os.environ.get("SHMTF_NO_RCLLOOP"):
        return []
    inc = os.path.join(prefix, "include")
    lib = os.path.join(prefix, "lib")
    # ROS 2 (Humble and later) installs each package's headers in include/<package>/
    pkgs = [os.path.join(inc, d) for d in sorted(os.listdir(inc)) if os.path.isdir(os.path.join(inc, d)) and not d.startswith("python")]
    return [
        Extension(
            "shmtf._rclloop",
            sources=[
                "shmtf/core/rclloop.c",
                "shmtf/core/rclloop_take.c",
                "shmtf/core/rclloop_publishers.c",
                "shmtf/core/rclloop_rejects.c",
            ],
            include_dirs=["shmtf/core", *pkgs],
            library_dirs=[lib],
            runtime_library_dirs=[lib],
            libraries=["rcl", "rmw", "rcutils"],
            extra_compile_args=[*CFLAGS, "-Wno-unused-parameter"],
            optional=True,  # no rcl, or a build that fails: the writer keeps its Python path
        )
    ]


setup(
    ext_modules=[
        Extension(
            "shmtf._core",
            sources=[
                # the Python face (py_core.h lists the files)
                "shmtf/core/module.c",
                "shmtf/core/py_args.c",
                "shmtf/core/py_transform.c",
                "shmtf/core/py_reader.c",
                "shmtf/core/py_reader_lookup.c",
                "shmtf/core/py_reader_inspect.c",
                "shmtf/core/py_overlay.c",
                "shmtf/core/py_buffercore.c",
                "shmtf/core/py_bufferbase.c",
                "shmtf/core/py_writer.c",
                "shmtf/core/py_trust.c",
                # the core
                "shmtf/core/segment.c",
                "shmtf/core/liveness.c",
                "shmtf/core/wait.c",
                "shmtf/core/lookup.c",
                "shmtf/core/overlay.c",
                "shmtf/core/batch.c",
                "shmtf/core/names.c",
                "shmtf/core/text.c",
                "shmtf/core/query.c",
                "shmtf/core/store.c",
                "shmtf/core/cdr.c",
                "shmtf/core/ingest.c",
                "shmtf/core/trust.c",
            ],
            include_dirs=["shmtf/core", "shmtf/include", numpy.get_include()],
            define_macros=[("NPY_NO_DEPRECATED_API", "NPY_1_7_API_VERSION"),
                           ("SHMTF_VERSION_STRING", f'"{VERSION}"')],
            extra_compile_args=CFLAGS,
        ),
        Extension(
            "shmtf._msgkernels",
            sources=["shmtf/core/msgkernels.c"],
            extra_compile_args=["-std=c11", "-O3", "-Wall", "-Wextra", "-ffp-contract=off"],
        ),
        Extension(
            "shmtf._bagscan",  # loading a recording (shmtf.bag)
            sources=["shmtf/core/bagscan.c", "shmtf/core/bagload.c", "shmtf/core/cdr.c",
                     "shmtf/core/store.c", "shmtf/core/names.c", "shmtf/core/segment.c",
                     "shmtf/core/ingest.c"],
            include_dirs=["shmtf/core", "shmtf/include"],
            extra_compile_args=CFLAGS,
        ),
        *_rclloop(),
    ],
)
