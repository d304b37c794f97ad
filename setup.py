"""Build the C11 core of shmtf (``shmtf._core``); everything else is declared in pyproject.toml.

CMakeLists.txt builds the same sources with the same flags (libshmtf and, in a colcon
workspace, this extension): tests/test_packaging.py holds the two lists equal.
"""

from pathlib import Path

import numpy
from setuptools import Extension, setup
from setuptools.command.build_py import build_py

HERE = Path(__file__).resolve().parent
VERSION = (HERE / "VERSION").read_text(encoding="utf-8").strip()

# Developer scripts in tools/ that are not part of the installed package (the wheel).
DEV_MODULES = {("shmtf.tools", "build_tf2_msgs"), ("shmtf.tools", "check_ros")}


class BuildPy(build_py):
    """build_py without the developer scripts of tools/."""

    def find_package_modules(self, package, package_dir):  # noqa: ANN001, ANN201
        return [
            m for m in super().find_package_modules(package, package_dir)
            if (m[0], m[1]) not in DEV_MODULES
        ]


setup(
    cmdclass={"build_py": BuildPy},
    ext_modules=[
        Extension(
            "shmtf._core",
            sources=["shmtf/core/module.c", "shmtf/core/segment.c", "shmtf/core/lookup.c", "shmtf/core/batch.c",
                     "shmtf/core/names.c", "shmtf/core/text.c", "shmtf/core/query.c",
                     "shmtf/core/store.c", "shmtf/core/cdr.c"],
            include_dirs=["shmtf/core", "shmtf/include", numpy.get_include()],
            define_macros=[("NPY_NO_DEPRECATED_API", "NPY_1_7_API_VERSION"),
                           ("SHMTF_VERSION_STRING", f'"{VERSION}"')],
            extra_compile_args=[
                "-std=c11", "-O3", "-Wall", "-Wextra", "-Wno-missing-field-initializers",
                # errno is never read, so sqrt can be an instruction; no FMA contraction, so
                # results are the same on x86-64 and aarch64 and follow tf2's operation order.
                # Floating-point traps are never enabled, so the batch kernel's selects may
                # compute both arms and vectorise (values and rounding are unchanged).
                "-fno-math-errno", "-fno-trapping-math", "-ffp-contract=off",
            ],
        ),
        Extension(
            "shmtf._convert",
            sources=["shmtf/core/convert.c"],
            extra_compile_args=["-std=c11", "-O3", "-Wall", "-Wextra", "-ffp-contract=off"],
        ),
    ],
)
