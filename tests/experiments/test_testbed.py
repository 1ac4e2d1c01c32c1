"""The test bed: its per-seed fleets on drawn worlds, its statistics on made-up outcomes, and its smoke run."""

from __future__ import annotations

import hashlib
import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from experiments.cli import main as experiment_main
from experiments.config import SIZES, ExperimentConfig
from experiments.newcomer import newcomer_home
from experiments.testbed import _sensor_md, analyse, closure
from sim.prior import RANGES, draw_role, draw_seed, draw_slice, narrow_home

ROOT = Path(__file__).resolve().parents[2]


def test_every_seed_has_a_fleet_of_its_own_on_disjoint_ranges():
    cfg = SIZES["testbed"]
    seen_homes, seen_cloud, seen_val, seen_test = set(), set(), set(), set()
    for seed in range(0, 100, 7):
        homes = dict(cfg.robots_of(seed))
        assert list(homes) == ["rgb", "depth", "segmentation"]
        assert all(draw_role(draw_seed(h)) == "home-narrow" for h in homes.values())
        # the fleet covers the three slices; sensor i of seed s sits in slice (i + s) mod 3
        assert sorted(draw_slice(draw_seed(h)) for h in homes.values()) == ["middle", "open", "tight"]
        cloud = set(cfg.scene_families_of(seed))
        val = {f for f, _ in cfg.eval_worlds("validation", seed)}
        test = {f for f, _ in cfg.eval_worlds("test", seed)}
        assert len(cloud) == cfg.cloud_draws and len(val) == len(test) == cfg.eval_draws
        assert {draw_role(draw_seed(f)) for f in cloud} == {"cloud"}
        assert {draw_role(draw_seed(f)) for f in val} == {"validation"}
        assert {draw_role(draw_seed(f)) for f in test} == {"test"}
        assert all(t == draw_seed(f) for f, t in cfg.eval_worlds("test", seed))  # a world's track names it
        for new, seen in ((set(homes.values()), seen_homes), (cloud, seen_cloud), (val, seen_val), (test, seen_test)):
            assert not new & seen  # fresh for every seed
            seen.update(new)
    slices = {draw_slice(draw_seed(dict(cfg.robots_of(s))["depth"])) for s in (1, 2, 3)}
    assert slices == {"tight", "open", "middle"}  # every sensor meets every slice over three seeds
    assert max(draw_seed(h) for s in (99,) for _, h in cfg.robots_of(s)) < RANGES["home-narrow"][1]


def test_the_exams_recorded_homes_follow_the_shared_rule_and_the_demo_has_slot_zero():
    """sim.prior.narrow_home is the rule the sealed exam's fleets were drawn by: the homes its index recorded
    for seeds 1-4 are what the rule gives, and slot 0 (no experiment's seed) is a fleet of its own."""
    index = json.loads((ROOT / "reports" / "testbed-exam" / "models" / "index.json").read_text())["models"]
    recorded = {(m["seed"], m["sensor"]): m["family"] for m in index if m["role"] == "general"}
    assert {s for s, _ in recorded} >= {1, 2, 3, 4}
    cfg = SIZES["testbed"]
    for (seed, sensor), family in recorded.items():
        assert dict(cfg.robots_of(seed))[sensor] == family
    demo = [narrow_home(0, i) for i in range(3)]
    assert sorted(draw_slice(draw_seed(h)) for h in demo) == ["middle", "open", "tight"]
    assert not set(demo) & {h for s in range(1, 100) for _, h in cfg.robots_of(s)}
    for slot, index in ((-1, 0), (0, 4)):
        with pytest.raises(ValueError, match="fleet slot"):
            narrow_home(slot, index)
    # no fleet's home is a newcomer's (experiments.newcomer takes a slot's seeds from 12 on)
    newcomers = {newcomer_home(cfg, s, sensor) for s in range(1, 100) for sensor in cfg.sensors}
    assert not newcomers & {narrow_home(s, i) for s in range(100) for i in range(4)}


def test_a_config_refuses_seeds_outside_the_ranges_and_homes_in_unseen_draws():
    with pytest.raises(ValueError, match="seeds must lie in"):
        replace(SIZES["testbed"], seeds=(1, 100))
    with pytest.raises(ValueError, match="validation range"):
        ExperimentConfig(robots=(("rgb", "draw:30005"),))
    with pytest.raises(ValueError, match="test range"):
        ExperimentConfig(scene_families=("town", "draw:40005"))
    with pytest.raises(ValueError, match="draw:<seed>"):
        ExperimentConfig(scene_families=("town", "draw:nope"))
    # the fields added for the test bed leave every earlier size's digest as it was (computed on 39c6750)
    before = {
        "full": "5047bcb5ec1ff30b",
        "full-2026-12-17b": "934cc340d43d0190",
        "full-2026-12-17": "4418f5f34f93b145",
        "full-2026-12-16": "6428aeb294efba98",
        "paper-2026-12": "87d9a0e938c5d70d",
        "quick": "88645a7656df7818",
    }
    assert {k: SIZES[k].digest() for k in before} == before
    assert SIZES["smoke"].digest() == "a5a05fbe420bb898"  # f915ddbbdd54e442 until its track went to 250 m
    # the test bed's gates ran in these configurations (reports/testbed-gate, -gate-2, -gate-3)
    gates = {
        "testbed-2026-12-21": "a0f278081c349293",
        "testbed-2026-12-21b": "f92befcbed949df7",
        "testbed-2026-12-22": "95c1eaadd71cb248",
    }
    assert {k: SIZES[k].digest() for k in gates} == gates
    assert SIZES["testbed"].digest() == replace(SIZES["testbed"], gate_only=True).digest()  # a run option


def _rows(fail: dict[str, list[list[bool]]], seeds=(1, 2), robots=("rgb-1", "rgb-2")) -> list[dict]:
    """Evaluation rows: ``fail[method][world]`` is each challenge's failure, the same for every seed and robot."""
    rows = []
    for seed in seeds:
        for method, worlds in fail.items():
            who = robots if method in ("local", "fil-median") else (None,)
            for robot in who:
                outcomes = [
                    {"track_seed": 30000 + w, "route": 0, "index": i, "kind": "obstacle", "detail": "box", "s": 0.0}
                    | {"passed": not f}
                    for w, world in enumerate(worlds)
                    for i, f in enumerate(world)
                ]
                n_fail = sum(not o["passed"] for o in outcomes)
                rows.append(
                    {
                        "seed": seed,
                        "method": method,
                        "sensor": "all" if method in ("expert", "straight") else "rgb",
                        "robot": robot,
                        "weather": "normal",
                        "outcomes": outcomes,
                        "challenges": {"total": len(outcomes), "failed": n_fail},
                    }
                )
    return rows


def test_gap_closure_and_the_gate_on_made_up_outcomes():
    """local fails 5 of 10 challenges, the label oracle 1, the guide 3, the transfer 5: the guide closes
    (50 - 30) / (50 - 10) = 50% of the gap, the transfer none; the gate is met (10% <= 15, 40 pp >= 10)."""
    ten = lambda k: [i < k for i in range(5)]  # noqa: E731
    fail = {
        "local": [ten(3), ten(2)],
        "label-oracle": [ten(1), ten(0)],
        "guide-median": [ten(2), ten(1)],
        "fil-median": [ten(3), ten(2)],
        "oracle": [ten(0), ten(0)],
        "straight": [ten(5), ten(5)],
        "expert": [ten(0), ten(0)],
    }
    rows = _rows(fail)
    c = closure(rows, "guide-median", "label-oracle", "rgb", samples=2000)
    assert c["gap_pp"] == pytest.approx(40.0) and c["closure"] == pytest.approx(0.5)
    lo, hi = c["bootstrap_ci"]
    assert lo <= 0.5 <= hi
    assert closure(rows, "fil-median", "label-oracle", "rgb", samples=500)["closure"] == pytest.approx(0.0)
    assert closure(rows, "guide-median", "oracle", "rgb", samples=500)["closure"] == pytest.approx(0.4)
    cfg = replace(SIZES["testbed-smoke"], robots=(("rgb", "town"),))
    res = analyse(cfg, [{"seed": 1, "robots": []}, {"seed": 2, "robots": []}], rows)
    gate = res["sensors"]["rgb"]["gate"]
    assert gate["label_oracle_pct"] == pytest.approx(10.0) and gate["headroom_pp"] == pytest.approx(40.0)
    assert gate["met"]
    levels = res["sensors"]["rgb"]["levels"]
    assert levels["straight"]["pct"] == pytest.approx(100.0) and levels["local"]["pct"] == pytest.approx(50.0)
    # obstacles by kind, pooled: two robots a seed for local, one policy a seed for the references
    boxes = res["sensors"]["rgb"]["by_obstacle"]["box"]
    assert boxes["local"] == [20, 40] and boxes["label-oracle"] == [2, 20] and boxes["straight"] == [20, 20]
    assert "expert" not in boxes
    md = "\n".join(_sensor_md("rgb", res["sensors"]["rgb"]))
    assert "| obstacle | local | guide | transfer (head) | pooled oracle | label oracle | never steer |" in md
    assert "| box | 20/40 | 6/20 | 20/40 | 0/20 | 2/20 | 20/20 |" in md
    # a label oracle that fails 30% misses the gate on its level (its 20 points of headroom are enough)
    fail["label-oracle"] = [ten(2), ten(1)]
    gate = analyse(cfg, [{"seed": 1, "robots": []}], _rows(fail, seeds=(1,)))["sensors"]["rgb"]["gate"]
    assert (gate["oracle_ok"], gate["headroom_ok"], gate["met"]) == (False, True, False)
    # and a local policy no better than a 10% label oracle has no headroom
    fail["label-oracle"], fail["local"] = [ten(1), ten(0)], [ten(1), ten(0)]
    gate = analyse(cfg, [{"seed": 1, "robots": []}], _rows(fail, seeds=(1,)))["sensors"]["rgb"]["gate"]
    assert (gate["oracle_ok"], gate["headroom_ok"], gate["met"]) == (True, False, False)


def test_the_test_draws_need_the_seal(capsys):
    assert experiment_main(["testbed", "--size", "testbed-smoke", "--split", "test", "--out", "/nonexistent"]) == 2
    assert "sealed exam" in capsys.readouterr().err
    assert not Path("/nonexistent").exists()


@pytest.mark.slow
@pytest.mark.filterwarnings("error::RuntimeWarning")  # NumPy's "mean of empty slice" on a small run is a defect
def test_the_smoke_test_bed_runs_end_to_end(tmp_path: Path, capsys):
    """Every step on drawn worlds (homes, the cloud's draws, labelled scenes for the label oracle, the
    median's guides and transfers, FedAvg, both oracles, validation draws) and the gate's report."""
    out = tmp_path / "tb"
    assert experiment_main(["testbed", "--size", "testbed-smoke", "--out", str(out)]) == 0
    res = json.loads((out / "validation" / "results.json").read_text())
    rgb = res["sensors"]["rgb"]
    assert {"local", "guide-median", "fil-median", "fil-median-all", "fedavg", "oracle", "label-oracle"} <= set(
        rgb["levels"]
    )
    assert rgb["gate"] is not None and {c["reference"] for c in rgb["closure"]} == {"label-oracle", "oracle"}
    kinds = res["label_error"]["median"][0]
    assert sum(kinds[k]["scenes"] for k in ("obstacle", "turn", "straight")) == kinds["all"]["scenes"] > 0
    assert (out / "validation" / "levels.png").stat().st_size > 5000
    assert "## The gate" in (out / "validation" / "report.md").read_text()
    assert (out / "validation" / "closure.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "## Targets" in (out / "validation" / "report.md").read_text() and len(res["targets"]) == 9
    ranges = json.loads((out / "ranges.json").read_text())["driven"]
    assert [r["split"] for r in ranges] == ["validation"]
    man = json.loads(next((out / "work").glob("seed-1/manifest.json")).read_text())
    assert all(f.startswith("draw:2") for f in man["scene_families"])
    # a seed that finished before every rule was scored is filled in on the next part: its scenes captured
    # again are the same scenes (the median's row is the one measured while it ran)
    path = out / "work" / "seed-1" / "manifest.json"
    man = json.loads(path.read_text())
    assert set(man["rules_by_kind"]) >= {"median", "mean", "sensor_median", "ood_weighted"}
    measured = man.pop("rules_by_kind")
    path.write_text(json.dumps(man))
    assert experiment_main(["testbed", "--size", "testbed-smoke", "--out", str(out)]) == 0
    filled = json.loads(path.read_text())["rules_by_kind"]
    assert filled["median"] == measured["median"]
    guided = man["fusion"]["median"]["by_scene_kind"]  # the guides' labels, kept as float32
    assert {k: v["scenes"] for k, v in guided.items()} == {k: v["scenes"] for k, v in filled["median"].items()}
    assert all(guided[k]["mae"] == pytest.approx(v["mae"], abs=1e-6) for k, v in filled["median"].items())
    assert "ood_weighted" not in filled  # its feature statistics needed the robots' frames, gone by then
    # a rerun reuses every finished step and evaluation, and the report only reads the folder
    capsys.readouterr()
    assert experiment_main(["testbed", "--size", "testbed-smoke", "--out", str(out), "--report-only"]) == 0
    assert "## The gate" in capsys.readouterr().out
    # the sealed exam drives the same trained policies on the test draws, once, and records it
    assert (
        experiment_main(["testbed", "--size", "testbed-smoke", "--out", str(out), "--split", "test", "--sealed"]) == 0
    )
    driven = json.loads((out / "ranges.json").read_text())["driven"]
    assert [r["split"] for r in driven][-1] == "test" and driven[-1]["commit"]
    exam = json.loads((out / "test" / "results.json").read_text())
    assert exam["meta"]["split"] == "test" and exam["seeds"] == [1]
    worlds = {
        o["track_seed"]
        for o in json.loads(next((out / "work" / "seed-1" / "evals").glob("*.json")).read_text())["outcomes"]
    }
    assert {draw_role(w) for w in worlds} == {"test"}
    # the exam's policies are kept, each with its role and its robot's home draw, and re-drive from the index
    index = json.loads((out / "models" / "index.json").read_text())["models"]
    roles = {m["role"] for m in index}
    assert {"general", "guide", "transferred", "fedavg", "oracle", "label-oracle"} <= roles
    homes = {m["family"] for m in index if m["role"] == "general"}
    assert homes and all(draw_role(draw_seed(h)).startswith("home") for h in homes)
    assert all((out / "models" / m["path"]).exists() for m in index)
    # the exam's general and transferred policies in a bad weather, on the same test draws; the exam's
    # report reads it into its weather target
    wargs = ["testbed-weather", "--run", str(out), "--size", "testbed-smoke", "--weathers", "fog"]
    assert experiment_main(wargs) == 0
    wres = json.loads((out / "weather" / "results.json").read_text())
    assert wres["seeds"] == [1] and set(wres["cells"]) == {"rgb", "depth", "segmentation"}
    assert all(set(c) == {"normal", "fog"} for c in wres["cells"].values())
    fog_rows = list((out / "work" / "seed-1" / "evals-weather").glob("*-fog.json"))
    assert len(fog_rows) == 2 + 2 * 3  # the floor, the expert, and each sensor's general and transferred
    assert (out / "weather" / "weather.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert (
        experiment_main(
            ["testbed", "--size", "testbed-smoke", "--out", str(out), "--split", "test", "--sealed", "--report-only"]
        )
        == 0
    )
    exam = json.loads((out / "test" / "results.json").read_text())
    weather_row = next(t for t in exam["targets"] if "weather" in t["target"])
    assert weather_row["value"].startswith("seeds 1: ")
    # a new robot joins the seed's fleet: scratch against the guides, at two sizes of its own data
    args = ["--run", str(out), "--size", "testbed-smoke", "--epochs", "1", "--frames", "60,120", "--val-frames", "60"]
    assert experiment_main(["newcomer", *args]) == 0
    res = json.loads((out / "newcomer" / "results.json").read_text())
    assert set(res["summary"]) == {"rgb", "depth", "segmentation"}
    assert set(res["summary"]["rgb"]["starts"]) == {"scratch", "guide-head", "guide-all", "label-oracle-all"}
    # scratch reaches its own best error at the most frames by definition, at the latest there
    assert all(r["frames_to_target"]["scratch"] in (60, 120) for r in res["rows"])
    assert all(r["epochs_to_target"]["scratch"] is not None for r in res["rows"])
    assert (out / "newcomer" / "newcomer.png").exists()
    # which teacher knows which scene: the seed's frames recaptured, every rule and both discriminators'
    # weights scored, and one rule's guide trained and driven on the seed's validation challenges
    targs = ["--run", str(out), "--size", "testbed-smoke", "--seeds", "1", "--smoke", "--out", str(out / "teachers")]
    drive = ["--drive", "disc-head-z-mean:p1", "--sensors", "segmentation"]
    assert experiment_main(["teachers", *targs, *drive]) == 0
    tres = json.loads((out / "teachers" / "results.json").read_text())
    rules = tres["seeds"]["1"]["rules"]
    assert {"median", "best-teacher (bound)", "disc-mean:p1", "disc-z-mean:p1", "disc-head-z-mean:p1"} <= set(rules)
    # the recaptured scenes are the run's: the median's labels score as the run measured them
    assert rules["median"]["all_scenes"]["all"]["mae"] == pytest.approx(filled["median"]["all"]["mae"], abs=1e-9)
    bound = rules["best-teacher (bound)"]["all_scenes"]["all"]["mae"]
    assert all(bound <= r["all_scenes"]["all"]["mae"] + 1e-12 for r in rules.values())
    rows = tres["drives"]["seed 1"]
    assert {r["method"] for r in rows} == {"local", "guide-median", "label-oracle", "guide-disc-head-z-mean-p1"}
    # paired on the same challenges: the comparison refuses rows that drove other ones
    names = {c["name"] for c in tres["comparisons"]}
    assert {"guide-disc-head-z-mean-p1 vs guide-median", "guide-median vs local"} <= names
    assert all(c["seeds"] == 1 and c["challenges_per_seed"] > 0 for c in tres["comparisons"])
    assert "## Driven" in (out / "teachers" / "report.md").read_text()


def test_newcomer_target_and_reach_on_made_up_curves():
    from experiments.newcomer import reach  # noqa: PLC0415

    curves = {
        "scratch": {
            "100": {"val_mae": [0.3, 0.2], "wall_s": [0, 1], "best_val_mae": 0.2},
            "400": {"val_mae": [0.3, 0.2, 0.1], "wall_s": [0, 1, 2], "best_val_mae": 0.1},
        },
        "guide-all": {
            "100": {"val_mae": [0.2, 0.09], "wall_s": [0, 3], "best_val_mae": 0.09},
            "400": {"val_mae": [0.15, 0.08], "wall_s": [0, 4], "best_val_mae": 0.08},
        },
        "guide-head": {
            "100": {"val_mae": [0.2, 0.15], "wall_s": [0, 1], "best_val_mae": 0.15},
            "400": {"val_mae": [0.2, 0.12], "wall_s": [0, 1], "best_val_mae": 0.12},
        },
    }
    r = reach(curves)
    assert r["target_mae"] == 0.1
    assert r["frames_to_target"] == {"scratch": 400, "guide-all": 100, "guide-head": None}
    assert r["epochs_to_target"] == {"scratch": 2, "guide-all": 1, "guide-head": None}
    assert r["seconds_to_target"]["guide-all"] == 4


def test_newcomer_report_names_the_baseline_and_whether_scratch_was_still_improving(tmp_path: Path):
    from experiments.newcomer import STARTS, reach, summarise, write_report  # noqa: PLC0415

    def curve(maes):
        return {"val_mae": maes, "wall_s": list(range(len(maes))), "best_val_mae": min(maes)}

    rows = []
    for seed, scratch in ((1, [0.20, 0.15, 0.12]), (2, [0.20, 0.11, 0.13])):
        curves = {start: {"60": curve([0.3, 0.25]), "120": curve(scratch)} for start in STARTS}
        curves["guide-all"]["120"] = curve([0.3, min(scratch) - 0.02 * seed])  # better by 0.02, then 0.04
        rows.append({"seed": seed, "sensor": "depth", "epochs": 3, "frames": [60, 120], "curves": curves})
        rows[-1] |= reach(curves) | {"mean_mae": 0.15}
    summary = summarise(rows)["depth"]
    assert summary["scratch_best_epoch"] == [2, 1] and summary["mean_mae"] == [0.15, 0.15]
    text = write_report(summarise(rows), rows, tmp_path, "cmd").read_text()
    assert "predicting the mean steering: 0.1500, 0.1500" in text
    assert "still improving): 2/3, 1/3" in text
    # each start paired with scratch on the same seed: at 120 frames guide-all is 0.02 and 0.04 better,
    # a mean of -0.03 with t(1)'s interval 12.71 * 0.0141 / sqrt(2) = 0.127 wide on each side
    vs = summary["starts"]["guide-all"]["vs_scratch"]
    assert vs["60"]["mean"] == 0 and vs["120"]["n"] == 2
    assert vs["120"]["mean"] == pytest.approx(-0.03) and vs["120"]["ci95"] == pytest.approx(0.127, abs=1e-3)
    assert summary["starts"]["guide-head"]["vs_scratch"]["120"]["mean"] == 0
    assert "vs_scratch" not in summary["starts"]["scratch"]
    assert "| guide-all | +0.0000 [+0.0000, +0.0000] | -0.0300 [-0.1571, +0.0971] |" in text


def test_newcomer_never_reuses_a_row_measured_with_other_epochs_and_names_an_unknown_sensor(tmp_path: Path):
    from experiments.cli import config_for  # noqa: PLC0415
    from experiments.newcomer import run_newcomer  # noqa: PLC0415

    cfg = config_for("testbed-smoke")
    work, out = tmp_path / "work", tmp_path / "newcomer"
    (work / "seed-1").mkdir(parents=True)
    (work / "seed-1" / "manifest.json").write_text("{}")
    out.mkdir()
    (out / "seed-1-depth.json").write_text(json.dumps({"epochs": 8}))
    with pytest.raises(ValueError, match="measured with other epochs than 3: give another --out"):
        run_newcomer(cfg, work, out, [1], 3, "cmd", sensors=("depth",))
    with pytest.raises(ValueError, match="no such sensor in this run: lidar"):
        run_newcomer(cfg, work, out, [1], 8, "cmd", sensors=("lidar",))


def test_holm_adjusts_step_down_and_keeps_the_order():
    from experiments.testbed import holm  # noqa: PLC0415

    # sorted 0.01, 0.02, 0.04 -> 3 x 0.01, 2 x 0.02, 1 x 0.04, each at least the one before
    assert holm([0.04, 0.01, 0.02]) == pytest.approx([0.04, 0.03, 0.04])
    assert holm([0.5, 0.6]) == pytest.approx([1.0, 1.0])  # capped at 1
    assert holm([]) == []


def test_primary_endpoints_and_the_targets_on_made_up_outcomes():
    """Over four seeds the guide fails 1 of 5 challenges fewer than local in every seed (a certain -20 pp),
    the transfer as many as local in two seeds and one fewer in the others: the paired t over seeds and
    Holm's adjustment show the guide and not the transfer, and the targets say so with their numbers."""
    from experiments.testbed import seed_t_p, targets  # noqa: PLC0415

    five = lambda k: [i < k for i in range(5)]  # noqa: E731
    base = {
        "local": [five(2), five(2)],
        "label-oracle": [five(0), five(0)],
        "guide-median": [five(1), five(1)],
        "oracle": [five(1), five(1)],
        "fedavg": [five(2), five(2)],
        "straight": [five(5), five(5)],
        "expert": [five(0), five(0)],
    }
    rows = []
    for seed in (1, 2, 3, 4):
        fail = {**base, "fil-median": [five(2), five(2)] if seed <= 2 else [five(1), five(1)]}
        rows += _rows(fail, seeds=(seed,))
    cfg = replace(SIZES["testbed-smoke"], robots=(("rgb", "town"),))
    manifests = [{"seed": s, "robots": []} for s in (1, 2, 3, 4)]
    res = analyse(cfg, manifests, rows)
    primary = {e["arm"]: e for e in res["primary"]}
    assert primary["guide-median"]["diff_pp"] == pytest.approx(-20.0) and primary["guide-median"]["p"] == 0.0
    assert primary["guide-median"]["verdict"] == "helps"
    # the transfer's per-seed differences 0, 0, -20, -20: t = -1.73 on 3 df, p = 0.18; the larger of Holm's two
    # p-values is multiplied by one, so it stays, and it is above 0.05
    assert primary["fil-median"]["p"] == pytest.approx(0.182, abs=1e-3)
    assert primary["fil-median"]["p_holm"] == pytest.approx(primary["fil-median"]["p"])
    assert primary["fil-median"]["verdict"] == "not shown (Holm)"
    assert seed_t_p(np.array([1.0])) is None and seed_t_p(np.zeros(3)) == 1.0

    gate = {"rgb": {"label_oracle_pct": 0.0, "headroom_pp": 40.0, "met": True}}
    res = analyse(cfg, manifests, rows, gate)
    listed = targets(res, {"per_seed_min": 75.0}, gate)
    by = {t["target"].split(" ")[0]: t for t in listed}
    assert by["gate:"]["met"] is True and "rgb 0.0% / +40.0 pp" in by["gate:"]["value"]
    # the guide closes 50% of the 40-point gap (helps after Holm) but the transfer 25%: missed
    gap = by["gap"]
    assert gap["met"] is False and "rgb guide 50%" in gap["value"] and "transfer (head) 25%" in gap["value"]
    # FIL (the transfer) fails 30% against the pooled oracle's 20%: more than 1.25x; against FedAvg's 40% it is
    # 10 points better on average, 0 in two seeds: the paired t interval crosses zero
    fil = [t for t in listed if t["target"].startswith("FIL")]
    assert [t["met"] for t in fil] == [False, False]
    assert "rgb 30.0% vs 20.0%" in fil[0]["value"] and "rgb -10.0 pp" in fil[1]["value"]
    assert by["mean"]["met"] is False and "25.0%" in by["mean"]["value"]  # (40 - 30) / 40
    assert by["one"]["met"] is False and by["at"]["met"] is False and "4 seed(s)" in by["at"]["value"]
    # a gate missed on validation draws leaves the closure out of the report and the target
    closed = analyse(cfg, manifests, rows, {"rgb": {**gate["rgb"], "met": False}})
    assert closed["sensors"]["rgb"]["closure_reported"] is False
    miss = next(t for t in targets(closed, {}, {"rgb": {**gate["rgb"], "met": False}}) if t["target"].startswith("gap"))
    assert miss["met"] is False and "gate missed" in miss["value"]


def test_a_newcomer_starts_from_the_kept_guides_when_the_work_folder_lost_them(tmp_path: Path):
    """A fresh checkout holds a run's work JSON but its guides only under RUN/models: the newcomer takes
    those, each checked against the index's sha256, and names what is missing or altered."""
    from experiments.newcomer import guide_files  # noqa: PLC0415

    work, models = tmp_path / "work", tmp_path / "models"
    (work / "seed-1" / "cloud").mkdir(parents=True)
    (models / "seed-1" / "cloud").mkdir(parents=True)
    kept = {"seed-1/cloud/guide-depth.safetensors": b"median", "seed-1/cloud/label-oracle-depth.safetensors": b"lo"}
    for rel, data in kept.items():
        (models / rel).write_bytes(data)
    index = [{"path": rel, "sha256": hashlib.sha256(data).hexdigest()} for rel, data in kept.items()]
    (models / "index.json").write_text(json.dumps({"models": index}))
    got = guide_files(work, 1, "depth")
    assert got == {"guide-median": models / "seed-1/cloud/guide-depth.safetensors",
                   "label-oracle": models / "seed-1/cloud/label-oracle-depth.safetensors"}  # fmt: skip
    own = work / "seed-1" / "cloud" / "guide-median-depth.safetensors"
    own.write_bytes(b"the work folder's own")
    assert guide_files(work, 1, "depth")["guide-median"] == own
    (models / "seed-1/cloud/label-oracle-depth.safetensors").write_bytes(b"altered")
    with pytest.raises(ValueError, match="does not match the sha256"):
        guide_files(work, 1, "depth")
    with pytest.raises(ValueError, match="seed 1's guide-median guide for rgb is neither"):
        guide_files(work, 1, "rgb")


def test_newcomer_parts_report_together_and_an_unmeasured_sensor_decides_nothing(tmp_path: Path):
    """A newcomer study run in parts (--sensors depth, then rgb) reports every finished row; the exam's
    target is not met while a sensor of the run has no row, and missed as soon as a measured one misses."""
    from experiments.newcomer import with_finished_rows  # noqa: PLC0415
    from experiments.testbed import _newcomer_target  # noqa: PLC0415

    def row(seed, sensor, frames=(500, 4000), done=True):
        r = {"seed": seed, "sensor": sensor, "frames": list(frames)}
        return r | ({"mean_mae": 0.1} if done else {})

    for r in (row(2, "depth"), row(1, "depth"), row(1, "segmentation", done=False), row(3, "rgb", (60, 120))):
        (tmp_path / f"seed-{r['seed']}-{r['sensor']}.json").write_text(json.dumps(r))
    got = with_finished_rows([row(1, "rgb")], tmp_path, (500, 4000), ("rgb", "depth", "segmentation"))
    assert [(r["seed"], r["sensor"]) for r in got] == [(1, "rgb"), (1, "depth"), (2, "depth")]

    def summary(third):
        return {"starts": {"guide-head": {"third_of_the_frames": third}, "guide-all": {"third_of_the_frames": "0/2"}}}

    sensors = ["rgb", "depth", "segmentation"]
    t = _newcomer_target({"summary": {"depth": summary("2/2")}}, sensors)
    assert t["met"] is None and "rgb not measured" in t["value"] and "segmentation not measured" in t["value"]
    t = _newcomer_target({"summary": {"depth": summary("2/2"), "rgb": summary("1/2")}}, sensors)
    assert t["met"] is False
    everyone = {s: summary("2/2") for s in sensors}
    assert _newcomer_target({"summary": everyone}, sensors)["met"] is True


def test_a_manifest_read_in_another_checkout_names_that_checkouts_files(tmp_path: Path):
    """The exam's manifests name the files by the absolute paths of the checkout that trained them; read
    from a copy elsewhere (a fresh clone, CI), every policy and history lies under the copy's seed folder."""
    import shutil  # noqa: PLC0415

    from experiments.pipeline import load_manifest  # noqa: PLC0415

    src = ROOT / "reports" / "testbed-exam" / "work" / "seed-1"
    raw = json.loads((src / "manifest.json").read_text())
    root = tmp_path / "clone" / "reports" / "testbed-exam" / "work" / "seed-1"
    root.mkdir(parents=True)
    shutil.copyfile(src / "manifest.json", root / "manifest.json")
    man = load_manifest(root)
    assert len(man["policies"]) == len(raw["policies"]) > 10
    for before, after in zip(raw["policies"], man["policies"], strict=True):
        for key in ("path", "history"):
            if before.get(key):
                tail = Path(before[key]).parts[Path(before[key]).parts.index("seed-1") + 1 :]
                assert Path(after[key]) == root.joinpath(*tail)
    # a manifest whose paths already lie under its folder reads unchanged
    (root / "manifest.json").write_text(json.dumps(man))
    assert load_manifest(root) == man
