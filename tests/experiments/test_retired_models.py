"""A superseded run's kept models out of the tree (experiments.models.models_retire): its index keeps
every entry and says where the files are; a study that needs them names the command that restores them."""

from __future__ import annotations

import json

import numpy as np
from safetensors.numpy import save_file

from experiments.models import models_missing, models_restore, models_retire
from experiments.retire import retired_hint, work_retire


def _kept(root):
    (root / "seed-1" / "rgb-1").mkdir(parents=True)
    save_file({"w": np.ones(3, dtype=np.float32)}, str(root / "seed-1" / "rgb-1" / "general.safetensors"))
    entry = {"path": "seed-1/rgb-1/general.safetensors", "role": "general", "seed": 1, "sha256": "ab"}
    (root / "index.json").write_text(json.dumps({"models": [entry]}))
    return entry


def test_retiring_keeps_the_entries_and_records_how_to_restore(tmp_path):
    root = tmp_path / "reports" / "old" / "models"
    entry = _kept(root)
    files = models_retire(root, "c0ffee")
    assert files == [root / "seed-1" / "rgb-1" / "general.safetensors"]
    index = json.loads((root / "index.json").read_text())
    assert index["models"] == [entry]
    assert index["files_last_at"] == "c0ffee"
    assert index["restore"] == f"git checkout c0ffee -- {root.as_posix()}"
    assert list(index)[:3] == ["files_last_at", "restore", "why_removed"]
    # retiring twice records the newer commit once
    models_retire(root, "beef")
    again = json.loads((root / "index.json").read_text())
    assert again["files_last_at"] == "beef" and list(again).count("restore") == 1


def test_a_missing_policy_is_named_with_the_restore_command(tmp_path):
    root = tmp_path / "models"
    _kept(root)
    work_model = tmp_path / "work" / "seed-1" / "robots" / "rgb-1" / "models" / "general.safetensors"
    manifests = [
        {"seed": 1, "policies": [{"method": "local", "robot": "rgb-1", "sensor": "rgb", "path": str(work_model)}]}
    ]
    assert models_restore(manifests, root) == 1 and models_missing(manifests, root) is None
    work_model.unlink()
    models_retire(root, "c0ffee")
    (root / "seed-1" / "rgb-1" / "general.safetensors").unlink()  # what git rm does
    assert models_restore(manifests, root) == 0
    msg = models_missing(manifests, root)
    assert msg is not None and "1 of the run's policies are missing" in msg
    assert f"git checkout c0ffee -- {root.as_posix()}" in msg


def _work(root):
    files = {
        "config.json": '{"digest": "d"}',
        "parts.json": "[]",
        "seed-1/manifest.json": "{}",
        "seed-1/evals/local_rgb-1-normal.json": '{"error_rate_pct": 12.5}',
        "seed-1/cloud/stats-median.json": "{}",
    }
    for rel, text in files.items():
        (root / rel).parent.mkdir(parents=True, exist_ok=True)
        (root / rel).write_text(text)
    return [root / rel for rel in files]


def test_retiring_a_work_folder_keeps_its_config_and_manifests_and_lists_the_rest(tmp_path):
    work = tmp_path / "reports" / "old" / "work"
    tracked = _work(work)
    (work / "seed-1" / "scenes").mkdir()
    (work / "seed-1" / "scenes" / "frames.npy").write_bytes(b"untracked")  # never listed: not in the commit
    gone = work_retire(work, "c0ffee" * 6 + "c0ff", tracked)
    assert [p.relative_to(work).as_posix() for p in gone] == [
        "seed-1/cloud/stats-median.json",
        "seed-1/evals/local_rgb-1-normal.json",
    ]
    record = json.loads((work / "retired.json").read_text())
    assert record["restore"] == f"git checkout {'c0ffee' * 6 + 'c0ff'} -- {work.as_posix()}"
    entry = next(e for e in record["files"] if e["path"].endswith("local_rgb-1-normal.json"))
    assert entry["bytes"] == len('{"error_rate_pct": 12.5}') and len(entry["sha256"]) == 64
    # what a report-only call says once the files are gone
    for p in gone:
        p.unlink()
    hint = retired_hint(work)
    assert "2 of its files left the tree" in hint and record["restore"] in hint
    assert retired_hint(tmp_path / "reports" / "new" / "work") == ""
    # retiring again (a file added since) keeps the earlier entries and records the newer commit
    (work / "seed-1" / "evals" / "late.json").write_text("{}")
    again = work_retire(work, "beef", [*tracked, work / "seed-1" / "evals" / "late.json"])
    assert [p.name for p in again] == ["late.json"]
    record = json.loads((work / "retired.json").read_text())
    assert record["files_last_at"] == "beef" and len(record["files"]) == 3


def test_retiring_roles_keeps_their_entries_and_a_later_part_keeps_them_too(tmp_path):
    """The headline run over the tree's budget sheds some roles: their entries stay, marked out of the tree
    with the commit and command that restore them, and models_keep after a later part neither fails on
    their missing files nor drops their entries."""
    from experiments.models import models_keep, models_retire_roles  # noqa: PLC0415

    work = tmp_path / "work"
    manifests = []
    for seed in (1, 2):
        pols = []
        for method, robot in (("local", "rgb-1"), ("fedavg", None), ("guide-median", None)):
            path = work / f"seed-{seed}" / f"{method}.safetensors"
            path.parent.mkdir(parents=True, exist_ok=True)
            save_file({"w": np.full(3, seed, dtype=np.float32)}, str(path))
            pols.append({"method": method, "robot": robot, "sensor": "rgb", "path": str(path)})
        manifests.append({"seed": seed, "robots": [{"name": "rgb-1", "family": "draw:7"}], "policies": pols})
    root = tmp_path / "reports" / "exam" / "models"
    models_keep(manifests[:1], root)
    try:
        models_retire_roles(root, "c0ffee", {"no-such-role"})
        raise AssertionError("an unknown role was accepted")
    except ValueError as e:
        assert "no-such-role" in str(e)
    files = models_retire_roles(root, "c0ffee", {"fedavg"})
    assert files == [root / "seed-1" / "cloud" / "fedavg-rgb.safetensors"]
    for f in files:
        f.unlink()  # what git rm does
    (work / "seed-1" / "fedavg.safetensors").unlink()  # a fresh checkout: the work folder has no models
    index = json.loads((root / "index.json").read_text())
    gone = [e for e in index["models"] if e.get("in_tree") is False]
    assert [e["role"] for e in gone] == ["fedavg"] and len(index["models"]) == 3
    [record] = index["roles_retired"]
    assert record["roles"] == ["fedavg"] and record["files_last_at"] == "c0ffee"
    assert record["restore"] == f"git checkout c0ffee -- '{root.as_posix()}/seed-*/*/fedavg-rgb.safetensors'"
    # a later part keeps seed 2 (all of it) and seed 1's retired entry as it was
    models_keep(manifests, root)
    again = json.loads((root / "index.json").read_text())
    assert again["roles_retired"] == index["roles_retired"]
    assert [e for e in again["models"] if e["seed"] == 1] == index["models"]
    assert (root / "seed-2" / "cloud" / "fedavg-rgb.safetensors").exists()
    assert [e.get("in_tree", True) for e in again["models"] if e["seed"] == 2] == [True, True, True]
    # retiring the role again after that part adds a record for seed 2's file; seed 1's stays as it was
    assert models_retire_roles(root, "beef", {"fedavg"}) == [root / "seed-2" / "cloud" / "fedavg-rgb.safetensors"]
    last = json.loads((root / "index.json").read_text())
    assert [r["files_last_at"] for r in last["roles_retired"]] == ["c0ffee", "beef"]
    assert {e["seed"]: e["files_last_at"] for e in last["models"] if e["role"] == "fedavg"} == {1: "c0ffee", 2: "beef"}
