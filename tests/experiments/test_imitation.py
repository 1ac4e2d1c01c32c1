"""The imitation study: its tracks never meet the experiment's, it never drives in the test family, and its
smallest real run (PyBullet demonstrations, torch training, closed-loop driving) writes a complete report."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from experiments.config import SIZES
from experiments.pipeline import eval_track_seeds, robot_tracks
from experiments.studies.imitation.study import RECIPES, StudyConfig, own_eval_tracks, val_eval_tracks

ROOT = Path(__file__).resolve().parents[2]


def test_recipes_share_their_first_tracks_and_never_meet_other_tracks():
    cfg = SIZES["full"]
    for seed in range(1, 30):
        six = robot_tracks(seed, 0, 6)
        assert robot_tracks(seed, 0, 1) == six[:1] == [10 * seed]  # the experiment's private track
        assert robot_tracks(seed, 0, 12)[:6] == six  # more tracks extend the fewer
        assert len(set(robot_tracks(seed, 0, 12))) == 12
        cloud = {1000 + 10 * seed + i for i in range(len(cfg.scene_families))}
        cloud |= {t + 500 for t in cloud}
        study = StudyConfig()
        for other in (cloud, set(own_eval_tracks(study, seed)), set(eval_track_seeds(cfg, seed))):
            assert not set(robot_tracks(seed, 0, 12)) & other
    other_seed = {t for s in range(1, 30) if s != 7 for j in (0, 1) for t in robot_tracks(s, j, 50)}
    assert not set(robot_tracks(7, 0, 50)) & other_seed
    for seed in range(1, 30):  # the two robots of a sensor never share a track
        assert not set(robot_tracks(seed, 0, 50)) & set(robot_tracks(seed, 1, 50))
    with pytest.raises(ValueError, match="two robots a sensor"):
        robot_tracks(1, 2, 12)


def test_the_study_drives_in_the_validation_family_never_the_test_family():
    assert StudyConfig().family == SIZES["full"].validation
    with pytest.raises(ValueError, match="must not drive in the test family"):
        StudyConfig(family=SIZES["full"].heldout)
    with pytest.raises(ValueError, match="unknown recipe 'huge'"):
        StudyConfig(recipes=("one-track", "huge"))
    assert val_eval_tracks(StudyConfig(), 3) == [130, 131]


def test_the_recipes_keep_frames_per_track_whole():
    for r in RECIPES.values():
        assert r.frames % r.tracks == 0 and r.frames // r.tracks >= 1000


@pytest.mark.slow  # collects, trains and drives (10-17 s): `make test` runs it, `make check` does not
def test_a_recipe_trains_with_its_own_preset(tmp_path):
    """A recipe may name the policy's preset (the mid-size ones against ``fast``); the robot trains that
    net on its own demonstrations and the history records the recipe."""
    from experiments.studies.imitation.study import SMOKE_RECIPES, train_robot  # noqa: PLC0415
    from fil.runtime import policy_load  # noqa: PLC0415

    assert RECIPES["twelve-tracks-fine"].preset == "fine" and RECIPES["twelve-tracks-wide"].preset == "wide"
    assert "preset `fine`" in SMOKE_RECIPES["two-tracks-fine"].label
    cfg = StudyConfig(recipes=("two-tracks-fine",), robots=(("rgb", "town"),), smoke=True)
    (row,) = train_robot(cfg, tmp_path, 1, "rgb", "town", 0)
    model = policy_load(row["path"])
    assert model.preset.name == "fine" and model.preset.first_stride == 1
    hist = json.loads(Path(row["history"]).read_text())
    assert hist["recipe"]["preset"] == "fine" and hist["frames"] == 800
    with pytest.raises(ValueError, match="at least one robot"):
        StudyConfig(robots=())


@pytest.mark.slow  # collects, trains and drives (10-17 s): `make test` runs it, `make check` does not
def test_a_recipe_of_another_input_size_collects_and_drives_at_that_size(tmp_path):
    """``fine96`` takes 96×96 frames: its robot demonstrates at that size (folders of their own beside the
    64×64 ones), and its policy is driven with a camera of that size."""
    from experiments.studies.imitation.study import SMOKE_RECIPES, train_robot  # noqa: PLC0415
    from fil.dataset import ShardDataset  # noqa: PLC0415
    from fil.runtime import SteeringPolicy, policy_load  # noqa: PLC0415
    from sim.evaluate import evaluate_policy  # noqa: PLC0415

    assert RECIPES["twelve-tracks-fine96"].image_size("fast") == 96
    assert RECIPES["twelve-tracks-fine"].image_size("fast") == 64
    cfg = StudyConfig(recipes=("two-tracks-fine96",), robots=(("rgb", "town"),), smoke=True)
    assert SMOKE_RECIPES["two-tracks-fine96"].tracks == 2
    (row,) = train_robot(cfg, tmp_path, 1, "rgb", "town", 0)
    folders = sorted((tmp_path / "data").iterdir())
    assert [f.name for f in folders] == ["town-10-400-96px", "town-5101-400-96px"]
    batch = next(ShardDataset(folders, ["rgb"]).all().batches(8))
    assert batch["rgb"].shape[1:] == (96, 96, 3)
    policy = SteeringPolicy(policy_load(row["path"]))
    assert policy.image_size == 96
    res = evaluate_policy(policy, "suburb", [131], starts=1, track_length=150.0)  # a 64x64 frame would raise
    assert res.routes == 1


@pytest.mark.slow
def test_smoke_study_writes_a_report_with_paired_comparisons(tmp_path):
    out = tmp_path / "imitation"
    run = subprocess.run(
        [sys.executable, "-m", "experiments.cli", "imitation", "--smoke", "--out", str(out)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=900,
        check=False,
    )
    assert run.returncode == 0, run.stderr[-4000:]
    res = json.loads((out / "results.json").read_text())
    assert (out / "imitation.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    text = (out / "report.md").read_text()
    assert "## Validation family" in text and "### segmentation" in text
    wheres = {c["where"] for c in res["cells"]}
    assert wheres == {"validation", "own-rgb", "own-depth", "own-segmentation"}
    # each robot's own family: the references and both recipes drove the same challenges
    whole = [c for c in res["comparisons"] if c["kind"] is None]
    assert len(whole) == 6 and all("error" not in c for c in whole), whole
    for c in whole:
        assert c["seeds"] == 2 and c["verdict"] in {
            "helps",
            "hurts",
            "within noise",
            "unclear (the intervals disagree)",
        }
        assert c["arm"] == "two-tracks-steer" and c["baseline"] == "one-track"
    hist = res["histories"]["two-tracks-steer"]["rgb"]
    assert [h["frames"] for h in hist] == [800, 800]
    # a rerun reuses everything: nothing is collected, trained or driven again
    again = subprocess.run(
        [sys.executable, "-m", "experiments.cli", "imitation", "--smoke", "--out", str(out)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=900,
        check=False,
    )
    assert again.returncode == 0 and "val MAE" not in again.stderr
    second = json.loads((out / "results.json").read_text())
    assert second["cells"] == res["cells"]
    # the time here counts both parts, each recorded in parts.json
    parts = json.loads((out / "work" / "parts.json").read_text())
    assert len(parts) == 2 and len(res["parts"]) == 1 and len(second["parts"]) == 2
    assert second["wall_s"] == sum(p["wall_s"] for p in parts) > res["wall_s"]
    assert " min here over 2 parts." in (out / "report.md").read_text()
