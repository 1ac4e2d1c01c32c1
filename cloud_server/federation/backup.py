"""Backup and restore of a whole cloud: its database, its uploads and guides, and its scene database.

A backup is a folder::

    manifest.json       what is in it, and the SHA-256 and size of every file below
    db.sqlite3          the database (SQLite: a consistent copy by SQLite's own backup API), or
    db.pgdump           (PostgreSQL: ``pg_dump --format=custom``, restored with ``pg_restore``)
    media/...           the uploads and the guides (MEDIA_ROOT)
    scenes/...          the scene database (FIL_SCENE_DIR)

The database is saved first and the files after it: a file is always written before the row that names it
commits, so every row of the copy finds its file (a file newer than the copy is an orphan the workers'
sweep removes). ``restore`` checks the whole manifest before it touches anything and refuses a backup whose
files do not match it, or a cloud that already holds robots, uploads or rounds; the scene database's
folders are re-rooted under the restoring cloud's ``FIL_SCENE_DIR``. Restore into a cloud whose web and
worker are stopped (they hold the database open), then start them.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import sqlite3
import subprocess
from dataclasses import dataclass
from pathlib import Path

from django.conf import settings
from django.db import connection
from django.utils import timezone

from fil.clikit import version

FORMAT = 1
MANIFEST = "manifest.json"
DUMPS = {"sqlite": "db.sqlite3", "postgresql": "db.pgdump"}


class BackupError(Exception):
    """A backup that cannot be made or restored; the message says why, and nothing was changed."""


@dataclass(frozen=True)
class Summary:
    folder: Path
    files: int
    bytes: int
    engine: str


def _engine() -> str:
    vendor = connection.vendor
    if vendor not in DUMPS:
        raise BackupError(f"the database is {vendor}; backup knows sqlite and postgresql")
    return vendor


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _pg_env_args() -> tuple[dict, list[str]]:
    db = settings.DATABASES["default"]
    env = {**os.environ, "PGPASSWORD": str(db.get("PASSWORD") or "")}
    args = ["-h", str(db.get("HOST") or "127.0.0.1"), "-p", str(db.get("PORT") or 5432)]
    args += ["-U", str(db.get("USER") or "postgres"), "-d", str(db["NAME"])]
    return env, args


def _run(cmd: list[str], env: dict) -> None:
    res = subprocess.run(cmd, env=env, capture_output=True, text=True, check=False)
    if res.returncode != 0:
        raise BackupError(f"{cmd[0]} failed ({res.returncode}): {res.stderr.strip()[-2000:]}")


def _dump_database(dest: Path) -> str:
    engine = _engine()
    out = dest / DUMPS[engine]
    if engine == "sqlite":
        if connection.in_atomic_block:  # SQLite's backup would wait forever on this connection's own lock
            raise BackupError("a SQLite backup is made outside a transaction")
        connection.ensure_connection()
        target = sqlite3.connect(out)
        try:
            connection.connection.backup(target)
        finally:
            target.close()
    else:
        env, args = _pg_env_args()
        _run(["pg_dump", "--format=custom", "--no-owner", "--no-privileges", "--file", str(out), *args], env)
    return engine


def _copy_tree(src: Path, dest: Path) -> None:
    if src.exists():
        shutil.copytree(src, dest, dirs_exist_ok=False)


def backup(dest: str | Path) -> Summary:
    """Save this cloud into ``dest`` (a new or empty folder)."""
    dest = Path(dest)
    if dest.exists() and any(dest.iterdir()):
        raise BackupError(f"{dest} is not empty: a backup goes into a new or empty folder")
    dest.mkdir(parents=True, exist_ok=True)
    engine = _dump_database(dest)  # first: every row it holds already has its file
    _copy_tree(Path(settings.MEDIA_ROOT), dest / "media")
    _copy_tree(Path(settings.FIL_SCENE_DIR), dest / "scenes")
    files = sorted(p for p in dest.rglob("*") if p.is_file() and p.name != MANIFEST)
    manifest = {
        "format": FORMAT,
        "created": timezone.now().isoformat(),
        "fil_version": version(),
        "engine": engine,
        "database": DUMPS[engine],
        "scene_dir": str(Path(settings.FIL_SCENE_DIR).resolve()),
        "files": [
            {"path": p.relative_to(dest).as_posix(), "sha256": _sha256(p), "bytes": p.stat().st_size} for p in files
        ],
    }
    (dest / MANIFEST).write_text(json.dumps(manifest, indent=1))
    return Summary(dest, len(files), sum(f["bytes"] for f in manifest["files"]), engine)


def verify(src: str | Path) -> dict:
    """The manifest of the backup at ``src`` after checking every file against it; :class:`BackupError`
    naming the first file that is missing, altered or not in the manifest."""
    src = Path(src)
    path = src / MANIFEST
    if not path.exists():
        raise BackupError(f"{src} holds no {MANIFEST}: not a backup")
    try:
        manifest = json.loads(path.read_text())
        listed = {f["path"]: f for f in manifest["files"]}
        engine, dump = manifest["engine"], manifest["database"]
    except (ValueError, KeyError, TypeError) as e:
        raise BackupError(f"{path} is not a backup manifest: {e}") from None
    if manifest.get("format") != FORMAT:
        raise BackupError(f"{path} is format {manifest.get('format')!r}; this version reads format {FORMAT}")
    if DUMPS.get(engine) != dump or dump not in listed:
        raise BackupError(f"{path} names no {engine} database file")
    for rel, f in listed.items():
        p = src / rel
        if ".." in Path(rel).parts or not p.is_file():
            raise BackupError(f"{rel} is in the manifest but not in the backup")
        if p.stat().st_size != f["bytes"] or _sha256(p) != f["sha256"]:
            raise BackupError(f"{rel} does not match the manifest's SHA-256: the backup was altered or damaged")
    extra = sorted(p.relative_to(src).as_posix() for p in src.rglob("*") if p.is_file() and p.name != MANIFEST)
    extra = [e for e in extra if e not in listed]
    if extra:
        raise BackupError(f"{extra[0]} is in the backup but not in its manifest")
    return manifest


def _empty() -> None:
    from cloud_server.federation.models import FusionRound, Upload  # noqa: PLC0415
    from cloud_server.robots.models import Robot  # noqa: PLC0415

    held = [m.__name__ for m in (Robot, Upload, FusionRound) if m.objects.exists()]
    if held:
        raise BackupError(f"this cloud already holds {', '.join(held)} rows: restore goes into an empty cloud")


def _load_database(src: Path, manifest: dict) -> None:
    engine = _engine()
    if engine != manifest["engine"]:
        raise BackupError(f"the backup is of a {manifest['engine']} database; this cloud's is {engine}")
    if engine == "sqlite":
        if connection.in_atomic_block:
            raise BackupError("a SQLite restore is made outside a transaction")
        source = sqlite3.connect(src / manifest["database"])
        try:
            connection.ensure_connection()
            source.backup(connection.connection)
        finally:
            source.close()
    else:
        env, args = _pg_env_args()
        connection.close()  # pg_restore drops and recreates the tables this connection may hold
        _run(
            [
                "pg_restore",
                "--clean",
                "--if-exists",
                "--no-owner",
                "--no-privileges",
                *args,
                str(src / manifest["database"]),
            ],
            env,
        )


def _file_targets(manifest: dict) -> list[tuple[str, Path, str]]:
    """(path in the backup, where it goes in this cloud, its SHA-256) for the media and scene files."""
    roots = {"media": Path(settings.MEDIA_ROOT), "scenes": Path(settings.FIL_SCENE_DIR)}
    out = []
    for f in manifest["files"]:
        top, _, rest = f["path"].partition("/")
        if top in roots:
            out.append((f["path"], roots[top] / rest, f["sha256"]))
    return out


def _check_no_overwrite(targets: list[tuple[str, Path, str]]) -> None:
    for _, dest, sha in targets:
        if dest.exists() and _sha256(dest) != sha:
            raise BackupError(f"{dest} exists with other content: restore never overwrites a file")


def _place_files(src: Path, targets: list[tuple[str, Path, str]]) -> None:
    for rel, dest, _ in targets:
        dest.parent.mkdir(parents=True, exist_ok=True)
        if not dest.exists():
            shutil.copyfile(src / rel, dest)


def _reroot_scenes(old_root: str) -> int:
    """Scene collections saved under the backed-up cloud's FIL_SCENE_DIR, moved under this cloud's."""
    from cloud_server.federation.models import SceneCollection  # noqa: PLC0415

    new_root = Path(settings.FIL_SCENE_DIR).resolve()
    n = 0
    for c in SceneCollection.objects.all():
        folder = Path(c.folder)
        if folder.is_relative_to(old_root):
            c.folder = str(new_root / folder.relative_to(old_root))
            c.save(update_fields=["folder"])
            n += 1
    return n


def restore(src: str | Path) -> Summary:
    """Bring the backup at ``src`` into this (empty, stopped) cloud."""
    src = Path(src)
    manifest = verify(src)  # every check before anything is touched
    _empty()
    targets = _file_targets(manifest)
    _check_no_overwrite(targets)
    _load_database(src, manifest)
    _place_files(src, targets)
    _reroot_scenes(manifest["scene_dir"])
    return Summary(src, len(manifest["files"]), sum(f["bytes"] for f in manifest["files"]), manifest["engine"])
