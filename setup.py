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
            extra_compile_args=["-std=c11", "-O2", "-Wall", "-Wextra", "-Werror", "-fno-math-errno"],
            define_macros=[("_POSIX_C_SOURCE", "200809L")],
        )
    ],
)
