"""Backups of the job database: ``python -m cspr.ops.backup dump --dir DIR`` and ``... restore FILE``.

The database is the job service's (``CSPR_DATABASE_URL``, else the SQLite file in ``CSPR_DATA_DIR``), read from the
Settings object like the service does.

- SQLite: an online, consistent copy with SQLite's backup API (the service may keep running: WAL readers and
  writers are not blocked for long); restore copies the backup back the same way. File ``cspr-jobs-<UTC>.sqlite``.
- PostgreSQL: ``pg_dump --format=custom`` (a consistent snapshot while the service runs); restore is
  ``pg_restore --clean --if-exists --no-owner`` into the database of the URL. File ``cspr-jobs-<UTC>.pgdump``.
  The client tools are found on PATH or in /usr/lib/postgresql/*/bin. A password in the URL is passed as
  PGPASSWORD, never on the command line.

Restore with every job-service instance stopped (``systemctl stop cspr-api``): the queue and the robots are
reconciled when they start again (docs/jobs.md). The control services do not need the database to stay safe.
``--keep N`` removes all but the N newest backups of the folder after a dump.
"""

from __future__ import annotations

import argparse
import datetime as dt
import glob
import logging
import os
import shutil
import sqlite3
import subprocess
import sys
from pathlib import Path

from sqlalchemy.engine import make_url

from cspr.settings import get_settings

log = logging.getLogger("cspr.ops.backup")

SUFFIX = {"sqlite": ".sqlite", "postgresql": ".pgdump"}


def current_url() -> str:
    """The job database URL exactly as the job service computes it."""
    from cspr.jobs.db import database_url

    return database_url(get_settings())


def _pg_tool(name: str) -> str:
    found = shutil.which(name)
    if found:
        return found
    cands = sorted(glob.glob(f"/usr/lib/postgresql/*/bin/{name}"), key=lambda p: int(Path(p).parent.parent.name))
    if not cands:
        raise RuntimeError(f"{name} not found (install the PostgreSQL client tools: apt-get install postgresql-client)")
    return cands[-1]


def _pg_args(url: str) -> tuple[list[str], dict[str, str]]:
    u = make_url(url)
    args = [
        "-h",
        u.host or "127.0.0.1",
        "-p",
        str(u.port or 5432),
        "-U",
        u.username or "postgres",
        "-d",
        u.database or "",
    ]
    env = dict(os.environ)
    if u.password:
        env["PGPASSWORD"] = str(u.password)
    return args, env


def _sqlite_path(url: str) -> Path:
    db = make_url(url).database
    if not db:
        raise ValueError(f"not a SQLite file URL: {url}")
    return Path(db)


def dump(url: str, folder: Path, keep: int = 0) -> Path:
    """Write one backup of the database at url into folder; returns its path."""
    kind = make_url(url).get_backend_name()
    if kind not in SUFFIX:
        raise ValueError(f"unsupported database {kind!r} (sqlite or postgresql)")
    folder.mkdir(parents=True, exist_ok=True)
    stamp = dt.datetime.now(dt.UTC).strftime("%Y%m%dT%H%M%S%fZ")
    out = folder / f"cspr-jobs-{stamp}{SUFFIX[kind]}"
    tmp = out.with_suffix(out.suffix + ".part")
    if kind == "sqlite":
        src = sqlite3.connect(f"file:{_sqlite_path(url)}?mode=ro", uri=True)
        dst = sqlite3.connect(tmp)
        try:
            src.backup(dst)
            # one self-contained file: the copy would otherwise keep the WAL mode and grow -wal/-shm companions
            dst.execute("PRAGMA journal_mode=DELETE")
        finally:
            dst.close()
            src.close()
    else:
        args, env = _pg_args(url)
        subprocess.run([_pg_tool("pg_dump"), "--format=custom", "-f", str(tmp), *args], env=env, check=True)
    tmp.rename(out)  # a backup is either complete or absent
    log.info("backup of the job database written: %s (%d bytes)", out, out.stat().st_size)
    if keep > 0:
        olds = sorted(folder.glob(f"cspr-jobs-*{SUFFIX[kind]}"))[:-keep]
        for old in olds:
            old.unlink()
            log.info("old backup removed: %s", old)
    return out


def restore(url: str, backup: Path) -> None:
    """Replace the database at url by the backup's content (every job-service instance stopped)."""
    kind = make_url(url).get_backend_name()
    if backup.suffix != SUFFIX.get(kind):
        raise ValueError(f"{backup.name} is not a {kind} backup (expected *{SUFFIX.get(kind)})")
    if kind == "sqlite":
        path = _sqlite_path(url)
        path.parent.mkdir(parents=True, exist_ok=True)
        src = sqlite3.connect(f"file:{backup}?mode=ro", uri=True)
        dst = sqlite3.connect(path)
        try:
            src.backup(dst)
        finally:
            dst.close()
            src.close()
    else:
        args, env = _pg_args(url)
        cmd = [_pg_tool("pg_restore"), "--clean", "--if-exists", "--no-owner", "--single-transaction", *args]
        subprocess.run([*cmd, str(backup)], env=env, check=True)
    log.info("job database restored from %s", backup)


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m cspr.ops.backup", description="backups of the cspr job database")
    sub = ap.add_subparsers(dest="cmd", required=True)
    d = sub.add_parser("dump", help="write one backup into --dir")
    d.add_argument("--dir", type=Path, required=True)
    d.add_argument("--keep", type=int, default=0, help="keep only the N newest backups (0: keep all)")
    r = sub.add_parser("restore", help="replace the database by a backup (stop the job service first)")
    r.add_argument("file", type=Path)
    return ap


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    url = current_url()
    if args.cmd == "dump":
        sys.stdout.write(f"{dump(url, args.dir, args.keep)}\n")
    else:
        restore(url, args.file)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
