"""The validation split stays off the test family; kept models and their index match the files."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

import sim.evaluate
from experiments.config import config_for
from experiments.evaluation import OWN_FAMILY, eval_jobs, run_eval
from experiments.models import models_keep, models_restore

MANIFEST = {
    "seed": 3,
    "robots": [{"name": "rgb-1", "sensor": "rgb", "family": "town", "index": 0, "track_seed": 30}],
    "eval_tracks": [130],
    "policies": [
        {"id": "local/rgb-1", "method": "local", "sensor": "rgb", "robot": "rgb-1", "path": "general.safetensors"},
        {"id": "fil-median/rgb-1", "method": "fil-median", "sensor": "rgb", "robot": "rgb-1", "path": "t.safetensors"},
        {"id": "guide-median/rgb", "method": "guide-median", "sensor": "rgb", "robot": None, "path": "g.safetensors"},
    ],
}


def test_validation_split_never_builds_a_test_family_track(tmp_path, monkeypatch):
    cfg = config_for("smoke", robots=(("rgb", "town"),), weathers=("normal", "fog"), eval_track_length=150.0)
    every = eval_jobs(cfg, MANIFEST, tmp_path, "validation")
    assert "neighborhood" not in {j.family for j in every}
    # the own-family row drives the robot's home family (the same jobs on either split); the rest is unseen
    own = [j for j in every if j.method == OWN_FAMILY]
    assert own and {j.family for j in own} == {"town"}
    jobs = [j for j in every if j.method != OWN_FAMILY]
    assert {j.family for j in jobs} == {"suburb"}
    assert all(Path(j.out).parent.name == "evals-validation" for j in jobs)
    test_jobs = eval_jobs(cfg, MANIFEST, tmp_path, "test")
    assert {j.family for j in test_jobs if j.method != OWN_FAMILY} == {"neighborhood"}
    built: list[str] = []
    real = sim.evaluate.track_generate

    def recording(family, seed, length=900.0):
        built.append(family)
        return real(family, seed, length)

    monkeypatch.setattr(sim.evaluate, "track_generate", recording)
    for job in jobs:
        if job.method in ("expert", "straight"):  # blind references: real tracks, no trained policy needed
            row = run_eval(job)
            assert row["family"] == "suburb" and row["outcomes"]
    assert built and set(built) == {"suburb"}


def test_no_robot_or_cloud_scene_may_come_from_an_unseen_family():
    with pytest.raises(ValueError, match="held-out or validation"):
        config_for("smoke", robots=(("rgb", "suburb"),))
    with pytest.raises(ValueError, match="held-out or validation"):
        config_for("smoke", scene_families=("town", "suburb"))
    with pytest.raises(ValueError, match="unknown split"):
        config_for("smoke").eval_family("neighbourhood")


def test_models_keep_writes_an_index_that_matches_the_files_and_never_rewrites(tmp_path):
    work = tmp_path / "work"
    work.mkdir()
    man = json.loads(json.dumps(MANIFEST))
    for p in man["policies"]:
        f = work / p["path"]
        f.write_bytes(p["id"].encode())
        p["path"] = str(f)
    index = models_keep([man], tmp_path / "models")
    entries = json.loads(index.read_text())["models"]
    assert {e["role"] for e in entries} == {"general", "transferred", "guide"}
    for e in entries:
        assert (index.parent / e["path"]).is_file()
        assert e["seed"] == 3 and e["sensor"] == "rgb"
        assert e["family"] == ("town" if e["robot"] == "rgb-1" else None)
    assert (tmp_path / "models/seed-3/rgb-1/general.safetensors").read_bytes() == b"local/rgb-1"
    assert (tmp_path / "models/seed-3/cloud/guide-rgb.safetensors").is_file()
    models_keep([man], tmp_path / "models")  # the same files again: nothing to do
    Path(man["policies"][0]["path"]).write_bytes(b"retrained")
    with pytest.raises(ValueError, match="refusing to rewrite"):
        models_keep([man], tmp_path / "models")


def test_kept_models_are_restored_where_a_fresh_checkouts_manifests_expect_them(tmp_path):
    work = tmp_path / "work"
    work.mkdir()
    man = json.loads(json.dumps(MANIFEST))
    for p in man["policies"]:
        f = work / p["path"]
        f.write_bytes(p["id"].encode())
        p["path"] = str(f)
    models_keep([man], tmp_path / "models")
    for p in man["policies"]:  # a clone has the work folder's JSON, not its model files
        Path(p["path"]).unlink()
    assert models_restore([man], tmp_path / "models") == 3
    assert Path(man["policies"][2]["path"]).read_bytes() == b"guide-median/rgb"
    assert models_restore([man], tmp_path / "models") == 0
