"""Reusing a finished run's database-independent work (experiments.reuse), on a fake work folder."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import pytest

from experiments.config import config_for
from experiments.report import _reused_lines
from experiments.reuse import CLOUD_ONLY, ReuseError, check_reusable, reuse_independent
from experiments.run import _prepare


def _write(path: Path, text: str) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
    return path


def _source_run(tmp_path: Path, cfg, seed: int = 1, sensors: tuple[str, ...] = ("rgb",)) -> Path:
    """A finished run's folder as the pipeline leaves it: stamp, one seed's manifest, files and evaluations
    (one robot of each of ``sensors``)."""
    work = tmp_path / "old" / "work"
    _prepare(cfg, work, fresh=False)
    root = work / f"seed-{seed}"
    policies = []

    def policy(method: str, sensor: str, robot: str | None, model: Path, hist: Path) -> None:
        _write(model, f"weights of {method} {robot or sensor}")
        _write(hist, json.dumps({"best_val_mae": 0.1}))
        policies.append(
            {
                "id": f"{method}/{robot or sensor}",
                "method": method,
                "sensor": sensor,
                "robot": robot,
                "path": str(model),
                "history": str(hist),
            }
        )

    names = ["expert_all", "straight_all"]
    for sensor in sensors:
        robot = f"{sensor}-1"
        policy(
            "local",
            sensor,
            robot,
            root / f"robots/{robot}/models/general.safetensors",
            root / f"robots/{robot}/history/general.json",
        )
        for method in ("fedavg", "oracle"):
            policy(
                method,
                sensor,
                None,
                root / f"cloud/{method}-{sensor}.safetensors",
                root / f"cloud/{method}-{sensor}.json",
            )
        policy(
            "guide-median",
            sensor,
            None,
            root / f"cloud/guide-median-{sensor}.safetensors",
            root / f"cloud/guide-median-{sensor}.json",
        )
        policy(
            "fil-median",
            sensor,
            robot,
            root / f"robots/{robot}/models/transferred-median.safetensors",
            root / f"robots/{robot}/history/transfer-median.json",
        )
        names += [
            f"local_{robot}",
            f"fedavg_{sensor}",
            f"oracle_{sensor}",
            f"guide-median_{sensor}",
            f"fil-median_{robot}",
        ]
        _write(root / "evals-own" / f"own-family_{robot}.json", "{}")
    for name in names:
        for weather in ("normal", "fog"):
            _write(root / "evals" / f"{name}-{weather}.json", json.dumps({"policy": name, "weather": weather}))
    _write(root / "manifest.json", json.dumps({"seed": seed, "policies": policies}))
    return tmp_path / "old"


def test_reuse_copies_only_database_independent_work(tmp_path: Path) -> None:
    old_cfg = config_for("smoke", seeds=(1, 2))
    source = _source_run(tmp_path, old_cfg)
    cfg = config_for("smoke", seeds=(1, 2), scene_frames=old_cfg.scene_frames * 3, scene_tracks=3)
    work = tmp_path / "new" / "work"
    _prepare(cfg, work, fresh=False)
    # a file this run already has is kept as it is
    mine = _write(work / "seed-1" / "evals" / "oracle_rgb-fog.json", '{"mine": true}')

    copied = reuse_independent(cfg, work, source)

    assert copied == {1: 16}  # seed 2 is not finished in the source: nothing of it
    root = work / "seed-1"
    for rel in (
        "robots/rgb-1/models/general.safetensors",
        "robots/rgb-1/history/general.json",
        "cloud/fedavg-rgb.safetensors",
        "cloud/fedavg-rgb.json",
        "cloud/oracle-rgb.safetensors",
        "cloud/oracle-rgb.json",
        "evals/local_rgb-1-fog.json",
        "evals/expert_all-normal.json",
        "evals/straight_all-fog.json",
        "evals/oracle_rgb-normal.json",
        "evals-own/own-family_rgb-1.json",
    ):
        assert (root / rel).exists(), rel
    assert (root / "robots/rgb-1/models/general.safetensors").read_text() == "weights of local rgb-1"
    # what depends on the database is never copied, nor is the manifest (the pipeline still runs the seed)
    for rel in (
        "cloud/guide-median-rgb.safetensors",
        "robots/rgb-1/models/transferred-median.safetensors",
        "evals/guide-median_rgb-normal.json",
        "evals/fil-median_rgb-1-normal.json",
        "manifest.json",
    ):
        assert not (root / rel).exists(), rel
    assert json.loads(mine.read_text()) == {"mine": True}
    record = json.loads((work / "reused.json").read_text())
    assert record["from"]["1"]["digest"] == json.loads((source / "work/config.json").read_text())["digest"]
    for f in record["files"]:
        assert hashlib.sha256(Path(f["path"]).read_bytes()).hexdigest() == f["sha256"]
    # a second call copies nothing more, and a seed already trained here is left alone
    assert reuse_independent(cfg, work, source) == {1: 0}
    lines = _reused_lines(record, [1, 2])
    assert lines and "Seeds 1 reuse" in lines[0] and "16 files" in lines[0]
    assert _reused_lines(record, [2]) == [] and _reused_lines(None, [1]) == []


def test_reuse_refuses_a_run_whose_robots_differ(tmp_path: Path) -> None:
    source = _source_run(tmp_path, config_for("smoke"))
    with pytest.raises(ReuseError, match="epochs"):
        check_reusable(config_for("smoke", epochs=4), source / "work")
    with pytest.raises(ReuseError, match="no experiment run"):
        check_reusable(config_for("smoke"), tmp_path)
    # the database's fields alone are fine
    assert {"scene_frames", "scene_tracks"} <= CLOUD_ONLY
    check_reusable(config_for("smoke", scene_frames=999, scene_tracks=5), source / "work")


def test_a_field_added_since_the_source_run_counts_at_its_default_there(tmp_path: Path) -> None:
    """A stamp written before a field existed holds that field's default: a run that sets it otherwise
    differs from the source, and is refused where the field reaches the robots."""
    source = _source_run(tmp_path, config_for("smoke"))
    stamp = source / "work" / "config.json"
    old = json.loads(stamp.read_text())
    for added in ("sensor_presets", "guide_obstacle_repeat"):
        old["config"].pop(added)
    stamp.write_text(json.dumps(old))
    # rgb's robots would train another net; the other sensors' are the source's
    _, sensors = check_reusable(config_for("smoke", sensor_presets=(("rgb", "fine"),)), source / "work")
    assert "rgb" not in sensors and set(sensors) == set(config_for("smoke").sensors) - {"rgb"}
    with pytest.raises(ReuseError, match="preset"):  # every sensor's net differs: nothing to reuse
        check_reusable(config_for("smoke", preset="fine"), source / "work")
    # the guides' sampling reaches only the cloud's guides: the robots are the source's
    assert "guide_obstacle_repeat" in CLOUD_ONLY
    check_reusable(config_for("smoke", guide_obstacle_repeat=2), source / "work")


def test_a_sensor_with_another_preset_is_trained_afresh_and_the_others_reused(tmp_path: Path) -> None:
    old_cfg = config_for("smoke")
    source = _source_run(tmp_path, old_cfg, sensors=("rgb", "depth"))
    cfg = config_for("smoke", sensor_presets=(("rgb", "fine"),), guide_obstacle_repeat=2)
    work = tmp_path / "new" / "work"
    _prepare(cfg, work, fresh=False)

    copied = reuse_independent(cfg, work, source)

    root = work / "seed-1"
    assert copied == {1: 17}  # depth's 6 files, 6 evaluations and its own-family one, the references' 4
    for rel in (
        "robots/depth-1/models/general.safetensors",
        "cloud/fedavg-depth.safetensors",
        "cloud/oracle-depth.json",
        "evals/local_depth-1-fog.json",
        "evals/oracle_depth-normal.json",
        "evals/expert_all-normal.json",
        "evals-own/own-family_depth-1.json",
    ):
        assert (root / rel).exists(), rel
    for rel in (  # rgb's policies take another net here: none of its work is the source's
        "robots/rgb-1/models/general.safetensors",
        "cloud/fedavg-rgb.safetensors",
        "cloud/oracle-rgb.safetensors",
        "evals/local_rgb-1-normal.json",
        "evals/fedavg_rgb-fog.json",
        "evals-own/own-family_rgb-1.json",
        "cloud/guide-median-depth.safetensors",
    ):
        assert not (root / rel).exists(), rel
    record = json.loads((work / "reused.json").read_text())
    assert record["from"]["1"]["fresh"] == ["rgb"] and "rgb" not in record["from"]["1"]["sensors"]
    line = _reused_lines(record, [1])[0]
    assert "policies of depth" in line and "preset of rgb" in line


def test_a_policy_whose_model_left_the_tree_is_trained_and_driven_again_not_half_reused(tmp_path: Path) -> None:
    """A retired source run (scripts/retire_models.py) has its manifest and evaluations but no model files:
    such a policy is trained afresh, so its old evaluations must not be copied beside the new model."""
    cfg = config_for("smoke", seeds=(1,))
    source = _source_run(tmp_path, cfg)
    root_src = source / "work" / "seed-1"
    (root_src / "robots/rgb-1/models/general.safetensors").unlink()  # retired: neither in work/ nor models/
    work = tmp_path / "new" / "work"
    _prepare(cfg, work, fresh=False)
    copied = reuse_independent(cfg, work, source)
    root = work / "seed-1"
    assert not (root / "robots/rgb-1/models/general.safetensors").exists()
    for rel in ("evals/local_rgb-1-normal.json", "evals/local_rgb-1-fog.json", "evals-own/own-family_rgb-1.json"):
        assert not (root / rel).exists(), rel  # the old model's outcomes, not the one this run trains
    for rel in ("cloud/oracle-rgb.safetensors", "evals/oracle_rgb-fog.json", "evals/expert_all-normal.json"):
        assert (root / rel).exists(), rel  # the others still lent
    assert copied[1] > 0
