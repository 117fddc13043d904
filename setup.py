"""Build of the C core as the CPython extension ``cspr._core``.

setuptools ``ext_modules`` here; the project metadata lives in pyproject.toml.
"""

from pathlib import Path

from setuptools import Extension, setup

CORE = Path("backend/core")
SOURCES = sorted(str(p) for p in (CORE / "src").glob("*.c")) + sorted(str(p) for p in (CORE / "python").glob("*.c"))

setup(
    ext_modules=[
        Extension(
            "cspr._core",
            sources=SOURCES,
            include_dirs=[str(CORE / "include"), str(CORE / "src")],
            # -fvisibility=hidden -fno-semantic-interposition: only PyInit__core is exported, so calls between the
            # core's files stay direct (no PLT) and may be inlined; ~1.5 % of a simulated tick (docs/benchmarks.md).
            # CFLAGS=-march=native at build time is honoured (a further 5-8 %, not the default: a build on one CPU
            # may not run on another).
            extra_compile_args=[
                *("-std=c11", "-O2", "-Wall", "-Wextra", "-Werror", "-fno-math-errno"),
                *("-fvisibility=hidden", "-fno-semantic-interposition"),
            ],
            define_macros=[("_POSIX_C_SOURCE", "200809L")],
        )
    ],
)
