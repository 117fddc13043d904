"""Screenshots the documentation shows (docs/img/) are taken by the browser tests, but written there only on demand.

A plain test run leaves the tracked images alone (its screenshots go to out/screenshots/, the test artifacts);
``make screenshots`` (``CSPR_TEST_DOC_SCREENSHOTS=1``) runs the browser tests and refreshes docs/img/ from them.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

DOC_IMG = Path(__file__).resolve().parents[1] / "docs" / "img"


def publish(shot: Path, name: str) -> Path | None:
    """Copy a test's screenshot to docs/img/<name> when asked to (CSPR_TEST_DOC_SCREENSHOTS=1); else nothing."""
    if os.environ.get("CSPR_TEST_DOC_SCREENSHOTS") != "1":
        return None
    DOC_IMG.mkdir(parents=True, exist_ok=True)
    return Path(shutil.copyfile(shot, DOC_IMG / name))
