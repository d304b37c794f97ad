"""Build the C11 core of shmtf (``shmtf._core``); everything else is declared in pyproject.toml."""

import numpy
from setuptools import Extension, setup

setup(
    ext_modules=[
        Extension(
            "shmtf._core",
            sources=["shmtf/core/module.c", "shmtf/core/segment.c", "shmtf/core/lookup.c", "shmtf/core/batch.c",
                     "shmtf/core/store.c", "shmtf/core/cdr.c"],
            include_dirs=["shmtf/core", numpy.get_include()],
            define_macros=[("NPY_NO_DEPRECATED_API", "NPY_1_7_API_VERSION")],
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
