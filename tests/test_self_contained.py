"""The repository is self-contained: no source, test, benchmark, doc or build file names a folder beside the checkout.

A developer machine may have the project's reference folder ``shared`` next to the checkout; a user's clone
has not. tests/conftest.py also fails the session if the test process opens any file there at run time.
"""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
# Ways a file could reach the folder beside the checkout: a relative path up to ``shared``, ``.parent / "shared"``, the
# absolute path of a developer machine, or ``Path(__file__).parents[N]`` with N at least the file's depth.
PATTERNS = re.compile(r"""\.\./shared|\.parent\s*/\s*["']shared["']|/work/shared""")
PARENTS = re.compile(r"__file__\)(?:\.resolve\(\))?\.parents\[(\d+)\]")


def _escapes(relpath: Path, line: str) -> bool:
    """True if the line names a folder outside the checkout, seen from the file at relpath."""
    if PATTERNS.search(line):
        return True
    return any(int(m.group(1)) >= len(relpath.parts) for m in PARENTS.finditer(line))


THIS = Path(__file__).resolve()
# The run-time guard itself names the folder it watches (and never reads it).
GUARDS = {REPO / "tests" / "conftest.py"}


def _tracked_files() -> list[Path]:
    out = subprocess.run(["git", "ls-files"], cwd=REPO, capture_output=True, text=True, check=True).stdout
    return [REPO / line for line in out.splitlines() if line]


def test_no_file_reads_beside_the_checkout():
    offenders = []
    for path in _tracked_files():
        if (
            path.resolve() == THIS
            or path in GUARDS
            or not path.is_file()
            or path.suffix in {".png", ".jpg", ".ico", ".woff2"}
        ):
            continue
        try:
            text = path.read_text(encoding="utf-8")
        except UnicodeDecodeError:
            continue
        rel = path.relative_to(REPO)
        for n, line in enumerate(text.splitlines(), 1):
            if _escapes(rel, line):
                offenders.append(f"{rel}:{n}: {line.strip()[:100]}")
    assert not offenders, "files that name a folder beside the checkout:\n" + "\n".join(offenders)


def test_reference_data_is_in_the_repository():
    data = REPO / "shared" / "data" / "cogiro.json"
    assert data.is_file(), "shared/data/cogiro.json (the published CoGiRo data) must be in the repository"
    assert '"source"' in data.read_text(encoding="utf-8"), "the data file keeps its sources"


def test_pattern_catches_the_known_forms():
    # The check itself must be able to fail.
    up = ".." + "/shared"  # spelt in two pieces so that this file does not itself name the folder
    for bad in (f'open("{up}/data/x.json")', 'ROOT.parent / "shared" / "data"', "Path(__file__).parents[2]"):
        assert _escapes(Path("tests/test_x.py"), bad), bad
    assert not _escapes(Path("tests/test_x.py"), 'REPO / "shared" / "data" / "cogiro.json"')
    assert not _escapes(Path("backend/cspr/settings.py"), "Path(__file__).resolve().parents[2]")
