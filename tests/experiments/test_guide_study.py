"""The guides' study's configuration: its arms, and which weathers a sensor's guide keeps."""

import pytest

from experiments.config import SIZES, WEATHER_CHECK_MAX_PCT
from experiments.studies.guides.study import ARMS, GuideStudyConfig, _all_weather_arm, _guide_done, _label_summary


def _gc(**kw) -> GuideStudyConfig:
    return GuideStudyConfig(
        paper=SIZES["full-2026-12-17b"], size="full-2026-12-17b", source="reports/fil", seeds=(1,), **kw
    )


def test_a_sensor_keeps_the_weathers_the_weather_check_says_it_sees_through():
    gc = _gc()
    checked = {(s, w): p for s, w, p in SIZES["full"].weather_check}
    assert checked[("depth", "rain")] > WEATHER_CHECK_MAX_PCT  # the check that makes this study's point
    assert not gc.informative("depth", "rain") and not gc.informative("depth", "snow")
    assert gc.informative("depth", "fog") and gc.informative("depth", "normal")
    assert all(gc.informative("rgb", w) for w in ("normal", "rain", "snow", "fog", "dust"))
    # without a weather check every weather counts
    plain = GuideStudyConfig(paper=SIZES["paper-2026-12"], size="paper-2026-12", source="x", seeds=(1,))
    assert plain.informative("depth", "rain")


def test_a_run_with_frames_of_other_sizes_is_refused_by_name():
    with pytest.raises(ValueError, match=r"runs on 64x64 frames; the run's configuration gives rgb 96x96"):
        GuideStudyConfig(paper=SIZES["full"], size="full", source="reports/full-96", seeds=(1,))


def test_arms_are_checked_and_paired_with_the_papers():
    with pytest.raises(ValueError, match="unknown arm"):
        _gc(arms=("paper", "bigger"))
    with pytest.raises(ValueError, match="'paper'"):
        _gc(arms=("more",))
    with pytest.raises(ValueError, match="split"):
        _gc(split="train")
    # the expert's labels are a diagnostic, never something the cloud can do
    assert all(a.diagnostic == (a.labels == "expert") for a in ARMS.values())
    # an informative arm whose sensor sees every weather reuses the all-weather guide of its database
    assert _all_weather_arm(1) == "paper" and _all_weather_arm(3) == "more"


def test_a_rule_arm_is_paired_with_the_median_on_its_own_database():
    from experiments.studies.guides.report import ARM_WORDS, _median_twin  # noqa: PLC0415

    assert ARMS["more-ood"].labels == "ood_error_weighted" and ARMS["more-ood"].scale == ARMS["more"].scale
    gc = _gc()
    assert _median_twin(gc, "more-ood") == "more" and _median_twin(gc, "ood") == "paper"
    assert _median_twin(gc, "more") is None and _median_twin(gc, "expert") == "paper"
    assert _median_twin(gc, "more-expert-obstacles") == "more-obstacles"  # the labels alone, same sampling
    # without its twin among the arms there is nothing to pair it with
    assert _median_twin(_gc(arms=("paper", "more-ood")), "more-ood") is None
    assert set(ARM_WORDS) == set(ARMS)  # every arm is described in the report
    from fil.fusion import FUSION_RULE_NAMES, SCORED_RULES  # noqa: PLC0415

    assert all(a.labels in ("expert", *FUSION_RULE_NAMES) for a in ARMS.values())
    assert ARMS["ood"].labels in SCORED_RULES  # the study computes the robots' feature statistics for it


def test_labels_are_scored_apart_where_the_expert_swerves(tmp_path):
    """The avoidance frames (the expert off its lane for an obstacle) are scored apart from the rest, and
    a labels file kept from before gains the figures when its scenes are at hand."""
    import json  # noqa: PLC0415

    import numpy as np  # noqa: PLC0415

    from experiments.studies.guides.study import AVOID_MIN, _avoidance, _with_avoidance  # noqa: PLC0415
    from fil.dataset import dataset_write  # noqa: PLC0415

    n = 40
    expert = np.linspace(-0.5, 0.5, n).astype(np.float32)
    lane = expert.copy()
    lane[:10] += 2 * AVOID_MIN  # 10 frames where the expert swerves
    arrays = {
        "depth": np.zeros((n, 8, 8), np.float32),
        "steering": expert,
        "lane_steering": lane,
        "episode": (np.arange(n) // 10).astype(np.int32),
    }
    folder = str(dataset_write(tmp_path / "scenes", arrays, ("background",), shard_frames=16))
    lab = expert.astype(np.float64) + np.where(np.arange(n) < 10, 0.3, 0.01)  # wrong where it matters
    got = _avoidance([folder], ["depth"], expert.astype(np.float64), lab)
    assert got["avoid_share"] == pytest.approx(0.25)
    assert got["mae_avoid"] == pytest.approx(0.3) and got["mae_rest"] == pytest.approx(0.01)
    kept = tmp_path / "labels.json"
    old = {"labels": lab.tolist(), "mae": float(np.abs(lab - expert).mean())}
    kept.write_text(json.dumps(old))
    assert _with_avoidance(kept, dict(old), [folder], ["depth"])["mae_avoid"] == pytest.approx(0.3)
    assert json.loads(kept.read_text())["mae_rest"] == pytest.approx(0.01)  # written back
    gone = _with_avoidance(kept, dict(old), [str(tmp_path / "gone")], ["depth"])
    assert "mae_avoid" not in gone  # its scenes are gone: never collected again for a diagnostic


def test_a_preset_arm_is_paired_with_its_twin_on_the_same_labels():
    from experiments.studies.guides.report import _preset_twin  # noqa: PLC0415
    from fil.presets import PRESET_NAMES  # noqa: PLC0415

    fine = ARMS["more-fine"]
    assert fine.preset in PRESET_NAMES and (fine.labels, fine.scale, fine.weather) == ("median", 3, "all")
    assert _preset_twin(_gc(), "more-fine") == "more"
    assert _preset_twin(_gc(), "more") is None and _preset_twin(_gc(), "more-ood") is None
    assert _preset_twin(_gc(arms=("paper", "more-fine")), "more-fine") is None


def test_an_obstacle_arm_is_paired_with_its_twin_without_the_repeats():
    from experiments.studies.guides.report import _sampling_twin  # noqa: PLC0415
    from experiments.studies.guides.study import OBSTACLE_REPEAT  # noqa: PLC0415

    assert ARMS["more-obstacles"].obstacles == OBSTACLE_REPEAT > 1
    assert _sampling_twin(_gc(), "more-obstacles") == "more" and _sampling_twin(_gc(), "more") is None
    assert _sampling_twin(_gc(), "more-expert-obstacles") is None  # no expert arm on the 3x database
    assert _all_weather_arm(3) == "more"  # never an arm with another net or sampling


def test_a_finished_arm_reports_again_without_its_labels_or_guides(tmp_path):
    """Guides' files and labels are not kept in the repository: a guide whose history and evaluation are
    kept needs no training, and its labels' figures come from the kept summary, else an earlier part's
    rows; an arm with neither must make its labels."""
    import json  # noqa: PLC0415

    guide = tmp_path / "guides" / "more-rgb.safetensors"
    driven = tmp_path / "evals-validation" / "guide-more_rgb.json"
    guide.parent.mkdir()
    driven.parent.mkdir()
    assert not _guide_done(guide, driven)
    guide.with_suffix(".json").write_text("{}")
    assert not _guide_done(guide, driven)  # a history without the guide or its evaluation
    driven.write_text("{}")
    assert _guide_done(guide, driven)
    assert _label_summary(tmp_path, "median-x3") is None
    row = {"arm": "more", "sensor": "rgb", "scenes": 12000, "label_mae": 0.07, "label_mae_by_weather": {"fog": 0.08}}
    (tmp_path / "guides-validation.json").write_text(json.dumps({"seed": 1, "guides": [row]}))
    got = _label_summary(tmp_path, "median-x3")
    assert got["mae"] == 0.07 and got["mae_by_weather"] == {"fog": 0.08} and got["mae_avoid"] is None
    assert _label_summary(tmp_path, "median-x1") is None  # another database's labels
    lab = {"labels": [0.1, 0.2], "mae": 0.05, "mae_by_weather": {}, "scenes": 2, "folder_rows": [2]}
    kept = _label_summary(tmp_path, "median-x3", lab)
    assert "labels" not in kept and _label_summary(tmp_path, "median-x3") == kept  # the kept one wins


def test_an_uploads_arm_is_paired_with_the_runs_uploads_and_labelled_apart():
    from experiments.studies.guides.report import _uploads_twin  # noqa: PLC0415

    arm = ARMS["more-obstacles-rgb-fine"]
    assert arm.uploads == (("rgb", "fine"),) and arm.uploads_tag == "-rgb-fine"
    assert ARMS["more-obstacles"].uploads_tag == ""  # the run's uploads: the labels' key is unchanged
    assert _uploads_twin(_gc(), "more-obstacles-rgb-fine") == "more-obstacles"
    assert _uploads_twin(_gc(), "more-obstacles") is None
