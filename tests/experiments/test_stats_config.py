"""Intervals, configuration checks and the FedAvg average (pure functions)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
import torch

from experiments.config import SIZES, config_for
from experiments.fedavg import weights_average
from experiments.stats import fmt_ci, mean_ci, t_critical

ROOT = Path(__file__).resolve().parents[2]


def test_mean_ci_matches_students_t():
    s = mean_ci([1.0, 2.0, 3.0])
    assert s["mean"] == pytest.approx(2.0)
    assert s["ci95"] == pytest.approx(4.303 * 1.0 / math.sqrt(3), rel=1e-4)
    assert s["n"] == 3
    assert fmt_ci(s) == "2.0 ± 2.5"


def test_mean_ci_leaves_out_nan_and_handles_one_value():
    assert mean_ci([float("nan"), 5.0]) == {"mean": 5.0, "ci95": None, "n": 1}
    assert mean_ci([]) == {"mean": None, "ci95": None, "n": 0}
    assert fmt_ci(mean_ci([])) == "n/a"
    assert t_critical(2) == pytest.approx(4.303, abs=1e-3)
    assert t_critical(40) == pytest.approx(2.021, abs=1e-3)  # scipy's t, no table cut-off at 30
    with pytest.raises(ValueError):
        t_critical(0)


def test_sizes_are_valid_and_full_has_eight_seeds_and_two_robots_per_sensor():
    assert len(SIZES["full"].seeds) >= 8 and len(SIZES["quick"].seeds) >= 3
    assert SIZES["full"].robots_per_sensor == 2
    assert SIZES["quick"].digest() != SIZES["full"].digest()
    assert config_for("quick", seeds=(4, 5, 6)).seeds == (4, 5, 6)
    # runs in parts share a folder: the digest leaves the seeds out, and nothing else
    assert config_for("full", seeds=(1, 2)).digest() == config_for("full", seeds=(7,)).digest()
    assert config_for("full", epochs=10).digest() != SIZES["full"].digest()


def test_fields_added_later_keep_an_older_runs_digest_until_they_change():
    # the 8-seed run in reports/paper began before robot_tracks, weighting, the scene plan, the transfers
    # and the own-family row existed; at their defaults the config still reads that run's folder
    recorded = json.loads((ROOT / "reports" / "paper" / "work" / "config.json").read_text())["digest"]
    assert SIZES["paper-2026-12"].digest() == recorded
    assert SIZES["full"].digest() != recorded  # the next run is another configuration, in another folder
    for change in (
        {"robot_tracks": 6},
        {"weighting": "steer"},
        {"scene_weather_share": 0.3},
        {"own_family": True},
        {"transfers": ("median", "median-all")},
        {"sensor_presets": (("rgb", "fine"),)},
        {"guide_obstacle_repeat": 4},
    ):
        assert config_for("paper-2026-12", **change).digest() != recorded, change


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        ({"heldout": "town"}, "held-out"),
        ({"rules": ("mean",)}, "median"),
        ({"weathers": ("fog",)}, "normal"),
        ({"eval_robots": 3}, "eval_robots"),
        ({"epochs": 5, "fedavg_local_epochs": 2}, "multiple"),
        ({"seeds": (1, 1)}, "distinct"),
        ({"rules": ("median", "max")}, "unknown fusion rule 'max'"),
        ({"transfers": ("mean",)}, "the paper's"),
        ({"rules": ("median",), "transfers": ("median", "sensor_median")}, "needs the 'sensor_median' guides"),
        ({"transfers": ("median", "deep")}, "unknown transfer 'deep'"),
        ({"weighting": "obstacles"}, "unknown weighting"),
        ({"robot_tracks": 0}, "robot_tracks"),
        ({"scene_weather_share": 1.0}, "scene_weather_share"),
        ({"preset": "huge"}, "a preset is one of"),
        ({"sensor_presets": (("rgb", "huge"),)}, "a preset is one of"),
        ({"sensor_presets": (("lidar", "fine"),)}, "a preset is one of"),
        ({"sensor_presets": (("rgb", "fine"), ("rgb", "wide"))}, "names a sensor twice"),
        ({"guide_obstacle_repeat": 0}, "guide_obstacle_repeat"),
    ],
)
def test_bad_configuration_is_refused_with_a_reason(overrides, message):
    with pytest.raises(ValueError, match=message):
        config_for("full", **overrides)
    with pytest.raises(ValueError, match="unknown size"):
        config_for("huge")


def test_weights_average_is_weighted_by_samples_and_keeps_counters():
    a = {"w": torch.tensor([0.0, 4.0]), "n": torch.tensor(3)}
    b = {"w": torch.tensor([2.0, 0.0]), "n": torch.tensor(7)}
    avg = weights_average([a, b], [1, 3])
    assert torch.allclose(avg["w"], torch.tensor([1.5, 1.0]))
    assert avg["w"].dtype == torch.float32
    assert int(avg["n"]) == 3
    with pytest.raises(ValueError):
        weights_average([a], [0])


def test_the_full_run_in_reports_fil_keeps_its_size_and_the_next_one_differs_only_in_the_database():
    recorded = json.loads((ROOT / "reports" / "fil" / "work" / "config.json").read_text())["digest"]
    assert SIZES["full-2026-12-16"].digest() == recorded
    old, new = SIZES["full-2026-12-16"].to_dict(), SIZES["full-2026-12-17"].to_dict()
    assert {k for k in old if old[k] != new[k]} == {"scene_frames", "scene_tracks"}
    assert (new["scene_frames"], new["scene_tracks"]) == (3 * old["scene_frames"], 3 * old["scene_tracks"])


def test_a_sensor_may_take_its_own_preset_and_the_others_keep_the_runs():
    cfg = config_for("full-2026-12-17", sensor_presets=(("rgb", "fine"),))
    assert cfg.preset_of("rgb") == "fine" and cfg.preset_of("depth") == cfg.preset_of("segmentation") == "fast"
    assert all(SIZES["full-2026-12-17"].preset_of(s) == "fast" for s in SIZES["full"].sensors)
    assert cfg.digest() != SIZES["full-2026-12-17"].digest()


def test_the_run_in_reports_full_keeps_its_size_and_the_next_full_samples_the_obstacle_scenes():
    recorded = json.loads((ROOT / "reports" / "full" / "work" / "config.json").read_text())["digest"]
    assert SIZES["full-2026-12-17"].digest() == recorded
    old, new = SIZES["full-2026-12-17"].to_dict(), SIZES["full"].to_dict()
    assert {k for k in old if old[k] != new[k]} == {"guide_obstacle_repeat", "sensor_presets", "rules", "transfers"}
    assert (old["guide_obstacle_repeat"], new["guide_obstacle_repeat"]) == (1, 4)
    assert SIZES["full"].preset_of("rgb") == "fine96" and SIZES["full"].preset_of("depth") == "fast"
    # the paper's median alone labels, with every transfer depth of its guide
    assert tuple(new["rules"]) == ("median",) and tuple(new["transfers"]) == ("median", "median-block", "median-all")


def test_the_run_in_reports_full_fine_keeps_its_size_and_the_next_full_gives_rgb_96x96_frames():
    recorded = json.loads((ROOT / "reports" / "full-fine" / "work" / "config.json").read_text())["digest"]
    assert SIZES["full-2026-12-17b"].digest() == recorded
    old, new = SIZES["full-2026-12-17b"].to_dict(), SIZES["full"].to_dict()
    assert {k for k in old if old[k] != new[k]} == {"sensor_presets"}
    assert SIZES["full-2026-12-17b"].frame_sizes() == () and SIZES["full"].frame_sizes() == (("rgb", 96),)
