"""A superseded run's kept models out of the tree (experiments.models.models_retire): its index keeps
every entry and says where the files are; a study that needs them names the command that restores them."""

from __future__ import annotations

import json

import numpy as np
from safetensors.numpy import save_file

from experiments.models import models_missing, models_restore, models_retire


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
