"""Model files on disk that a row always finds whole, and never outlive every row for long.

An upload's file is written BEFORE its row commits: to a temporary name in its final folder, flushed and
fsynced, then renamed into place (``os.replace`` is atomic on one file system), so a name a row holds is
always a complete file. Every file has a name of its own (the sha256 plus a random token), so deleting it
never takes a file from another row. If the row's transaction fails, whatever fails, the request deletes
its file; if the process dies first (killed, power lost), the file is an orphan, and
:func:`sweep_orphans` removes orphans and stray temporary files once they are older than a grace period
(longer than any upload's transaction). The worker runs the sweep every few minutes
(:mod:`cloud_server.robots.heartbeat`); ``manage.py sweep_files`` runs it by hand.
"""

from __future__ import annotations

import os
import secrets
import time
from dataclasses import dataclass
from pathlib import Path

from django.conf import settings
from django.core.files.storage import default_storage
from django.utils import timezone

TMP_MARK = ".part-"
GRACE_S = 15 * 60  # far longer than any upload's transaction
MAX_NAME = 100  # Django's FileField max_length, which the models keep


def write_whole(folder: str, filename: str, data: bytes) -> str:
    """Write ``data`` under MEDIA_ROOT/``folder`` as a new file named after ``filename`` (a token is
    added), atomically; returns the storage name a FileField holds."""
    base = Path(settings.MEDIA_ROOT)
    stem, dot, ext = filename.rpartition(".")
    name = f"{folder.strip('/')}/{stem}-{secrets.token_hex(4)}{dot}{ext}"
    if len(name) > MAX_NAME:  # a FileField's column; SQLite would not say, PostgreSQL would refuse the row
        raise ValueError(f"file name {name!r} is longer than {MAX_NAME} characters")
    final = base / name
    final.parent.mkdir(parents=True, exist_ok=True)
    tmp = final.with_name(f"{final.name}{TMP_MARK}{secrets.token_hex(4)}")
    try:
        with open(tmp, "xb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, final)
    finally:
        tmp.unlink(missing_ok=True)
    return name


def discard(name: str) -> None:
    """Remove a file written for a row that never committed."""
    if name:
        default_storage.delete(name)


def dated_folder(prefix: str) -> str:
    return f"{prefix}/{timezone.now():%Y/%m/%d}"


@dataclass
class SweepResult:
    removed: list[str]
    kept: int


def referenced_names() -> set[str]:
    from cloud_server.federation.models import Upload  # noqa: PLC0415 (apps are ready when a sweep runs)
    from cloud_server.guides.models import Guide  # noqa: PLC0415

    names = set(Upload.objects.values_list("file", flat=True))
    names |= set(Guide.objects.values_list("file", flat=True))
    return names


def sweep_orphans(folders: tuple[str, ...] = ("uploads", "guides"), grace_s: float = GRACE_S) -> SweepResult:
    """Delete files under MEDIA_ROOT/``folders`` that no row references and that are older than
    ``grace_s`` (so a file whose row is still being committed is left alone), and stray temporary files."""
    base = Path(settings.MEDIA_ROOT)
    cutoff = time.time() - grace_s
    # the listing comes first: a file written after it is not looked at, and one written before it is
    # older than the grace period only if its row had that long to commit
    candidates = [p for folder in folders for p in (base / folder).rglob("*") if p.is_file()]
    old = [p for p in candidates if p.stat().st_mtime < cutoff]
    referenced = referenced_names()
    removed = []
    for p in old:
        name = p.relative_to(base).as_posix()
        if TMP_MARK in p.name or name not in referenced:
            p.unlink(missing_ok=True)
            removed.append(name)
    return SweepResult(removed, len(candidates) - len(removed))
