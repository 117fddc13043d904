"""Build of the C core as the CPython extension ``cspr._core``.

setuptools ``ext_modules`` here; the project metadata lives in pyproject.toml.
"""

import os
import shlex
import subprocess
import sysconfig
import tempfile
from pathlib import Path

from setuptools import Extension, setup

CORE = Path("backend/core")
SOURCES = sorted(str(p) for p in (CORE / "src").glob("*.c")) + sorted(str(p) for p in (CORE / "python").glob("*.c"))


def _tune_flags() -> list[str]:
    """``-mtune=native`` when the compiler takes it: instruction scheduling for the building CPU, the instruction set
    unchanged (the extension still runs on any CPU of the architecture, and its results are the same bits), ~2 % of a
    simulated tick on the CI machine (docs/benchmarks.md). ``CSPR_GENERIC_TUNE=1`` leaves it out (a wheel built for
    other machines)."""
    if os.environ.get("CSPR_GENERIC_TUNE") == "1":
        return []
    cc = shlex.split(os.environ.get("CC") or sysconfig.get_config_var("CC") or "cc")
    with tempfile.TemporaryDirectory() as tmp:
        src = Path(tmp) / "probe.c"
        src.write_text("int main(void) { return 0; }\n")
        try:
            ok = subprocess.run(
                [*cc, "-mtune=native", "-Werror", "-c", str(src), "-o", str(Path(tmp) / "probe.o")],
                capture_output=True,
                check=False,
            )
        except OSError:
            return []
    return ["-mtune=native"] if ok.returncode == 0 else []


setup(
    ext_modules=[
        Extension(
            "cspr._core",
            sources=SOURCES,
            include_dirs=[str(CORE / "include"), str(CORE / "src")],
            # -fvisibility=hidden -fno-semantic-interposition: only PyInit__core is exported, so calls between the
            # core's files stay direct (no PLT) and may be inlined; ~1.5 % of a simulated tick (docs/benchmarks.md).
            # CFLAGS=-march=native at build time is honoured (~4 % more in an A/B, docs/benchmarks.md; not the
            # default: a build on one CPU may not run on another).
            extra_compile_args=[
                *("-std=c11", "-O2", "-Wall", "-Wextra", "-Werror", "-fno-math-errno"),
                *("-fvisibility=hidden", "-fno-semantic-interposition"),
                *_tune_flags(),
            ],
            define_macros=[("_POSIX_C_SOURCE", "200809L")],
        )
    ],
)
