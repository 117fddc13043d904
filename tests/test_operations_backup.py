"""Backups of the job database (``python -m cspr.ops.backup``) on SQLite and PostgreSQL: a dump taken while the
database is in use, changes made after it, a restore that brings the database back to the dump exactly (the later
changes gone, the earlier data there), and a backup of the wrong kind refused."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
from cspr.jobs.db import Database
from cspr.jobs.security import create_token, list_tokens
from cspr.ops.backup import dump, restore


def names(url: str) -> list[str]:
    db = Database(url, run_migrations=False)
    try:
        return sorted(t["name"] for t in list_tokens(db))
    finally:
        db.close()


def roundtrip(url: str, folder: Path) -> None:
    db = Database(url)  # migrated, as the job service leaves it
    try:
        create_token(db, "operator", "before-1")
        create_token(db, "viewer", "before-2")
        backup = dump(url, folder, keep=2)  # while the database is open
        create_token(db, "operator", "after")
    finally:
        db.close()
    assert names(url) == ["after", "before-1", "before-2"]
    restore(url, backup)
    assert names(url) == ["before-1", "before-2"]
    # the service's migrations still consider the restored database current (it opens and migrates nothing new)
    Database(url).close()
    # --keep: the folder holds at most the 2 newest
    dump(url, folder, keep=2)
    dump(url, folder, keep=2)
    assert len(list(folder.iterdir())) == 2


def test_sqlite_backup_and_restore(tmp_path):
    roundtrip(f"sqlite:///{tmp_path / 'jobs.sqlite'}", tmp_path / "backups")


def test_postgresql_backup_and_restore(postgres, tmp_path):
    roundtrip(postgres.create_database("backup"), tmp_path / "backups")


def test_restore_refuses_a_backup_of_the_other_kind(tmp_path):
    url = f"sqlite:///{tmp_path / 'jobs.sqlite'}"
    Database(url).close()
    fake = tmp_path / "cspr-jobs-x.pgdump"
    fake.write_bytes(b"PGDMP")
    with pytest.raises(ValueError, match="not a sqlite backup"):
        restore(url, fake)


def test_command_line_uses_the_settings(tmp_path):
    """``dump`` from the command line backs up the database the Settings name (CSPR_DATA_DIR: its SQLite file)."""
    data = tmp_path / "data"
    env = {"CSPR_DATA_DIR": str(data), "CSPR_DATABASE_URL": "", "PATH": "/usr/bin:/bin"}
    data.mkdir()
    Database(f"sqlite:///{data / 'cspr-jobs.sqlite'}").close()
    p = subprocess.run(
        [sys.executable, "-m", "cspr.ops.backup", "dump", "--dir", str(tmp_path / "b")],
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert p.returncode == 0, p.stderr
    out = Path(p.stdout.strip())
    assert out.parent == tmp_path / "b" and out.suffix == ".sqlite" and out.stat().st_size > 0
