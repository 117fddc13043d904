"""The console's API types (frontend/src/api/schema.d.ts) are generated from the job service's OpenAPI document
with the pinned openapi-typescript; this test regenerates them from ``create_app().openapi()`` and fails when the
checked-in file differs (the service changed and the console was not regenerated).

Regenerate: ``cd frontend && npm run gen-api`` (runs this file with ``--write``).
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
FRONTEND = ROOT / "frontend"
CHECKED_IN = FRONTEND / "src" / "api" / "schema.d.ts"
GENERATOR = FRONTEND / "node_modules" / ".bin" / "openapi-typescript"


def generate(out: Path) -> None:
    """Write the TypeScript types of the job service's current OpenAPI document to ``out``."""
    from cspr.jobs.app import create_app
    from cspr.settings import Settings

    with tempfile.TemporaryDirectory(prefix="cspr-openapi-") as tmp:
        doc = create_app(Settings(data_dir=Path(tmp)), bus=None, start_scheduler=False).openapi()
        spec = Path(tmp) / "openapi.json"
        spec.write_text(json.dumps(doc, indent=1, sort_keys=False))
        subprocess.run([str(GENERATOR), str(spec), "-o", str(out)], check=True, capture_output=True, timeout=120)


def test_checked_in_api_types_match_the_service(tmp_path: Path) -> None:
    if not GENERATOR.exists():
        pytest.skip("frontend/node_modules is missing: `make console` installs the pinned openapi-typescript")
    fresh = tmp_path / "schema.d.ts"
    generate(fresh)
    assert fresh.read_text() == CHECKED_IN.read_text(), (
        "frontend/src/api/schema.d.ts is stale: the job service's OpenAPI changed. Run `cd frontend && npm run gen-api`"
    )


if __name__ == "__main__":
    if "--write" in sys.argv:
        generate(CHECKED_IN)
        print(f"wrote {CHECKED_IN}")
