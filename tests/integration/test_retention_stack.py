"""Retention on the real stack (issue 37): three rounds published by the real worker, then the retention
the workers' sweep runs (``retention.prune``, here through ``manage.py shell`` against the same database
and files, instead of waiting the sweep's five minutes) with one round's inputs and one guide per sensor
kept. Every row that keeps a file name finds its file, the newest guides are served unchanged, an old
round's guide answers 410 with what to fetch instead, and a round after the pruning publishes: nothing a
kept row needs was lost."""

from __future__ import annotations

import ast
import uuid

import requests

from .test_faults import _wait
from .test_round_end_to_end import PRIVATE, _upload, trained_models  # noqa: F401 (the fixture)

PRUNE = (
    "from cloud_server.federation.retention import prune; "
    "print({k: v.pruned for k, v in prune(retain_rounds=1, retain_guides=1).items()})"
)


def _weights(cloud, token: str, path: str) -> requests.Response:
    return requests.get(f"{cloud.url}/api/v1/{path}", headers={"Authorization": f"Bearer {token}"}, timeout=60)


def _files(cloud, folder: str) -> set[str]:
    root = cloud.data_dir / "media" / folder
    return {p.relative_to(root.parent).as_posix() for p in root.rglob("*") if p.is_file()} if root.exists() else set()


def _round(stack, tokens: dict, trained_models: dict) -> int:  # noqa: F811
    for sensor, data in trained_models.items():
        assert _upload(stack, tokens[sensor], sensor, data, str(uuid.uuid4())).status_code == 201
    rid = stack.staff_client().round_start(epochs=1)["id"]
    assert _wait(stack, rid, ("published", "failed"), 600)["state"] == "published", stack.logs()
    return rid


def test_pruning_on_the_real_stack_keeps_every_file_a_kept_row_needs(stack, trained_models):  # noqa: F811
    tokens = {s: stack.create_robot(f"rt-{s}-{stack.backend}", s) for s in PRIVATE}
    rids = [_round(stack, tokens, trained_models) for _ in range(3)]
    newest = {s: _weights(stack, tokens[s], f"guides/{s}/weights/") for s in PRIVATE}
    assert all(w.status_code == 200 and w.headers["X-Fil-Round"] == str(rids[-1]) for w in newest.values())
    uploads_before, guides_before = _files(stack, "uploads"), _files(stack, "guides")

    out = stack.manage("shell", "-c", PRUNE).strip().splitlines()[-1]
    pruned = ast.literal_eval(out)
    # each robot's two older uploads (inputs of the two older rounds only), and those rounds' guides
    assert len(pruned["uploads"]) == 2 * len(PRIVATE) and len(pruned["guides"]) == 2 * len(PRIVATE), pruned

    staff = stack.staff_client()
    uploads = staff.uploads()
    kept = [u for u in uploads if u["id"] not in pruned["uploads"]]
    assert len(kept) == len(PRIVATE) and len(_files(stack, "uploads")) == len(PRIVATE)
    assert _files(stack, "uploads") < uploads_before  # only files went, none appeared
    guides = [g for rid in rids for g in staff.round_get(rid)["guides"]]
    served = [g for g in guides if g["pruned_at"] is None]
    assert {g["round"] for g in served} == {rids[-1]} and len(_files(stack, "guides")) == len(served)
    assert _files(stack, "guides") < guides_before
    for s in PRIVATE:
        again = _weights(stack, tokens[s], f"guides/{s}/weights/")
        assert again.status_code == 200 and again.content == newest[s].content  # the newest, unchanged
        gone = _weights(stack, tokens[s], f"rounds/{rids[0]}/guides/{s}/weights/")
        assert gone.status_code == 410 and gone.json()["error"]["code"] == "guide_pruned", gone.text
    # the kept uploads are what the next round fuses: it publishes
    rid = stack.staff_client().round_start(epochs=1)["id"]
    assert _wait(stack, rid, ("published", "failed"), 600)["state"] == "published", stack.logs()
    after = ast.literal_eval(stack.manage("shell", "-c", PRUNE).strip().splitlines()[-1])
    assert after["uploads"] == []  # every robot's newest upload is the newest finished round's input: kept
    superseded = sorted(g["id"] for g in staff.round_get(rids[-1])["guides"])
    assert sorted(after["guides"]) == superseded  # round 3's guides, now that round 4's are served
