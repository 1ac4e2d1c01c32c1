"""Uploads that could not be delivered wait here and are sent when the cloud is back.

Each entry is ``<key>.safetensors`` (the model) and ``<key>.json`` (sensor, preset, metrics); the key is
the upload's Idempotency-Key, so a replay after a lost response is safe. An entry the cloud refuses with
a 4xx moves to ``rejected/`` with the error; it is never retried.
"""

from __future__ import annotations

import json
import logging
import os
import uuid
from dataclasses import dataclass
from pathlib import Path

from robot_client.http import CloudClient, CloudError, CloudUnreachable


@dataclass(frozen=True)
class Pending:
    key: str
    model: Path
    meta: dict


class Outbox:
    def __init__(self, folder: Path) -> None:
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)

    def add(
        self,
        model: bytes,
        *,
        sensor: str,
        preset: str,
        metrics: dict,
        key: str | None = None,
        feature_stats: dict | None = None,
    ) -> Pending:
        key = key or str(uuid.uuid4())
        tmp = self.folder / f".{key}.tmp"
        tmp.write_bytes(model)
        os.replace(tmp, self.folder / f"{key}.safetensors")
        meta = {"sensor": sensor, "preset": preset, "metrics": metrics}
        if feature_stats is not None:
            meta["feature_stats"] = feature_stats
        (self.folder / f"{key}.json").write_text(json.dumps(meta))  # written last: marks the entry complete
        return Pending(key, self.folder / f"{key}.safetensors", meta)

    def pending(self) -> list[Pending]:
        out = []
        for meta in sorted(self.folder.glob("*.json"), key=lambda p: p.stat().st_mtime):
            model = meta.with_suffix(".safetensors")
            if model.exists():
                out.append(Pending(meta.stem, model, json.loads(meta.read_text())))
        return out

    def _done(self, p: Pending) -> None:
        p.model.unlink(missing_ok=True)
        (self.folder / f"{p.key}.json").unlink(missing_ok=True)

    def flush(self, client: CloudClient, log=None) -> list[dict]:
        """Send every pending upload in order; stop at the first that cannot be delivered. ``log`` gets a line
        per upload (by default this module's logger)."""
        log = log or logging.getLogger(__name__).info
        sent = []
        for p in self.pending():
            try:
                body = client.upload(p.model.read_bytes(), key=p.key, **p.meta)
            except CloudUnreachable:
                log(f"outbox: the cloud is still unreachable; {len(self.pending())} upload(s) wait in {self.folder}")
                break
            except CloudError as e:
                if e.status >= 500:
                    log(f"outbox: the cloud failed ({e}); will retry later")
                    break
                rejected = self.folder / "rejected"
                rejected.mkdir(exist_ok=True)
                os.replace(p.model, rejected / p.model.name)
                (rejected / f"{p.key}.error.json").write_text(
                    json.dumps({"status": e.status, "code": e.code, "message": e.message})
                )
                (self.folder / f"{p.key}.json").unlink(missing_ok=True)
                log(f"outbox: upload {p.key} refused ({e}); moved to {rejected}")
                continue
            self._done(p)
            sent.append(body)
            log(f"outbox: delivered upload {body['id']} (key {p.key})")
        return sent
