"""The weather check: it never drives in the test family, its tracks meet no other study's, and its smallest
real run (demonstrations in the weather, torch training, closed-loop driving in it) writes a report."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from experiments.config import SIZES
from experiments.pipeline import eval_track_seeds
from experiments.studies.imitation.study import StudyConfig, val_eval_tracks
from experiments.studies.weather.study import WeatherCheckConfig, analyse, informative_cells

ROOT = Path(__file__).resolve().parents[2]


def test_the_check_drives_in_the_validation_family_on_its_own_tracks():
    cfg = WeatherCheckConfig()
    assert cfg.family == SIZES["full"].validation
    with pytest.raises(ValueError, match="must not drive in the test family"):
        WeatherCheckConfig(family=SIZES["full"].heldout)
    with pytest.raises(ValueError, match="weather"):
        WeatherCheckConfig(weathers=("hail",))
    full = SIZES["full"]
    for seed in range(1, 20):
        train = set(cfg.train_track_seeds(seed))
        assert cfg.eval_track_seeds(seed) == val_eval_tracks(StudyConfig(), seed)
        assert not train & set(cfg.eval_track_seeds(seed))
        # the validation family's other tracks: where the experiment and the imitation study drive it
        assert not train & set(eval_track_seeds(full, seed))
        assert not train & {t for s in range(1, 20) if s != seed for t in cfg.train_track_seeds(s)}
    assert cfg.severity_of("normal") == 0.0 and cfg.severity_of("fog") == full.severity


def _row(seed, weather, method, sensor, err):
    return {
        "seed": seed,
        "weather": weather,
        "method": method,
        "sensor": sensor,
        "error_rate_pct": err,
        "hit_obstacle_pct": err,
        "missed_turns_pct": None,
        "straight_mistakes_pct": 0.0,
    }


def test_a_cell_is_informative_when_its_own_weather_policy_clears_the_threshold(tmp_path):
    cfg = WeatherCheckConfig(seeds=(1, 2), weathers=("normal", "fog"), sensors=("depth",))
    rows = []
    for seed, (normal, fog) in ((1, (10.0, 20.0)), (2, (12.0, 34.0))):  # fog mean 27 > 25
        rows += [_row(seed, "normal", "own-weather", "depth", normal), _row(seed, "fog", "own-weather", "depth", fog)]
        rows += [_row(seed, w, "straight", "all", 70.0) for w in ("normal", "fog")]
        rows += [_row(seed, w, "expert", "all", 0.0) for w in ("normal", "fog")]
        for w in ("normal", "fog"):
            folder = tmp_path / f"seed-{seed}" / w / "models"
            folder.mkdir(parents=True)
            (folder / "depth.json").write_text(json.dumps({"best_val_mae": 0.05, "mean_baseline_mae": 0.15}))
    res = analyse(cfg, tmp_path, rows, 1.0)
    cells = {c["weather"]: c for c in res["cells"]}
    assert cells["normal"]["mean_error_pct"] == pytest.approx(11.0) and cells["normal"]["informative"]
    assert cells["fog"]["mean_error_pct"] == pytest.approx(27.0) and not cells["fog"]["informative"]
    assert cells["fog"]["turn_pct"] is None and cells["fog"]["obstacle_pct"] == pytest.approx(27.0)
    assert informative_cells(res) == {}
    assert "visibility 76 m" in cells["fog"]["conditions"]


@pytest.mark.slow
def test_smoke_check_writes_a_report_and_a_rerun_reuses_it(tmp_path):
    out = tmp_path / "weather"
    cmd = [sys.executable, "-m", "experiments.cli", "weather", "--smoke", "--out", str(out)]
    run = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=900, check=False)
    assert run.returncode == 0, run.stderr[-4000:]
    res = json.loads((out / "results.json").read_text())
    assert (out / "weather.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert {(c["weather"], c["sensor"]) for c in res["cells"]} == {
        (w, s) for w in ("normal", "fog") for s in ("rgb", "depth", "segmentation")
    }
    for c in res["cells"]:
        assert 0.0 <= c["mean_error_pct"] <= 100.0 and c["seeds"] == [1]
    assert "## Uninformative cells" in (out / "report.md").read_text()
    again = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=900, check=False)
    assert again.returncode == 0 and "val MAE" not in again.stderr
    assert json.loads((out / "results.json").read_text())["cells"] == res["cells"]


def test_the_experiment_names_the_weather_model_it_ran_under():
    from experiments.config import SIZES, WEATHER_MODEL, config_for  # noqa: PLC0415
    from experiments.run import ConfigMismatchError, run_experiment  # noqa: PLC0415
    from sim import weather  # noqa: PLC0415

    assert weather.WEATHER_MODEL == WEATHER_MODEL
    assert SIZES["full"].weather_model == SIZES["smoke"].weather_model == SIZES["quick"].weather_model == WEATHER_MODEL
    # the 8-seed run of 2026-12 keeps its digest (its folder still reports) but is not extended in this world
    assert SIZES["paper-2026-12"].weather_model == "haze-2026-12"
    with pytest.raises(ConfigMismatchError, match="weather model 'haze-2026-12'"):
        run_experiment(config_for("paper-2026-12", seeds=(1,)), Path("/nonexistent/never-written"))
