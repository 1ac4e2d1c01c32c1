"""Two runs paired on their common seeds (experiments.compare_runs), on rows of a known shape."""

from __future__ import annotations

import argparse
from pathlib import Path

import pytest

from experiments import compare_runs as cr
from experiments.cli import _kinds
from experiments.config import config_for
from experiments.outcomes import ChallengeMismatchError


def _outcomes(passed: list[bool], tracks=(5, 6)) -> list[dict]:
    return [
        {"track_seed": tracks[i % 2], "route": 0, "index": i, "kind": "turn", "detail": "", "passed": p}
        for i, p in enumerate(passed)
    ]


def _row(seed: int, method: str, robot: str | None, passed: list[bool], weather: str = "normal") -> dict:
    return {
        "seed": seed,
        "method": method,
        "sensor": "rgb",
        "robot": robot,
        "weather": weather,
        "outcomes": _outcomes(passed),
    }


@pytest.fixture
def runs(monkeypatch):
    cfg = config_for("smoke", robots=(("rgb", "town"),), weathers=("normal",), weather_check=())
    rows = {
        "a": [_row(s, "fil-median", "rgb-1", [True] * 8 + [False] * 2) for s in (1, 2, 3)],  # 20% failed
        "b": [_row(s, "fil-median", "rgb-1", [False] * 4 + [True] * 6) for s in (1, 2)],  # 40%, 2 a track
    }

    def finished(cfg, work, split):
        return [{"seed": r["seed"]} for r in rows[work.name]], rows[work.name]

    monkeypatch.setattr(cr, "collect_finished", finished)
    return cfg, rows


def test_a_method_is_paired_with_itself_in_the_other_run_on_common_seeds(runs, tmp_path):
    cfg, _ = runs
    res = cr.compare_runs((cfg, Path("a")), (cfg, Path("b")), ("fil-median",))
    assert res["seeds"] == [1, 2]  # seed 3 is finished in one run only
    (c,) = [x for x in res["rows"] if "error" not in x]
    assert (c["arm_pct"], c["baseline_pct"], c["diff_pp"]) == pytest.approx((20.0, 40.0, -20.0))
    assert c["bootstrap_ci"] == pytest.approx([-20.0, -20.0])  # the same difference on every track and seed
    path = cr.write_compare(res, tmp_path, "fil-experiment compare ...")
    assert "| rgb: fil-median, normal | 20.0 | 40.0 | -20.0 |" in path.read_text()


def test_seeds_must_be_finished_in_both_and_challenges_must_match(runs):
    cfg, rows = runs
    with pytest.raises(ValueError, match=r"seeds \[3\] are not finished in both"):
        cr.compare_runs((cfg, Path("a")), (cfg, Path("b")), ("fil-median",), seeds=(1, 3))
    rows["b"][0]["outcomes"][0]["route"] = 9  # another challenge: the runs did not drive the same ones
    with pytest.raises(ChallengeMismatchError):
        cr.compare_runs((cfg, Path("a")), (cfg, Path("b")), ("fil-median",))


def test_a_method_one_run_lacks_is_reported_not_fatal(runs):
    cfg, _ = runs
    res = cr.compare_runs((cfg, Path("a")), (cfg, Path("b")), ("guide-mean",))
    assert res["rows"] and all("error" in x for x in res["rows"])


def _kinded(row: dict, kinds: list[str]) -> dict:
    for o, k in zip(row["outcomes"], kinds, strict=True):
        o["kind"] = k
    return row


def test_a_kind_row_counts_only_that_kinds_challenges(runs):
    cfg, rows = runs
    # run a fails its last 2 of 10 (obstacles), run b its first 4 (turns): on obstacles a is worse
    kinds = ["turn"] * 4 + ["straight"] * 4 + ["obstacle"] * 2
    for r in rows["a"] + rows["b"]:
        _kinded(r, kinds)
    res = cr.compare_runs((cfg, Path("a")), (cfg, Path("b")), ("fil-median",), kinds=(None, "obstacle", "turn"))
    by = {x["name"]: x for x in res["rows"]}
    assert by["rgb: fil-median, normal"]["diff_pp"] == pytest.approx(-20.0)
    obstacles = by["rgb: fil-median, normal, obstacle challenges"]
    assert (obstacles["arm_pct"], obstacles["baseline_pct"], obstacles["kind"]) == (100.0, 0.0, "obstacle")
    turns = by["rgb: fil-median, normal, turn challenges"]
    assert (turns["arm_pct"], turns["baseline_pct"]) == (0.0, 100.0)


def test_a_method_driven_in_normal_weather_alone_has_no_all_weathers_row(monkeypatch):
    cfg = config_for("smoke", robots=(("rgb", "town"),), weathers=("normal", "rain"), weather_check=())
    both = [
        *(_row(s, m, "rgb-1", [True] * 9 + [False], w) for s in (1, 2) for m in ("local",) for w in ("normal", "rain")),
        *(_row(s, "own-family", "rgb-1", [True] * 10) for s in (1, 2)),  # at home, normal weather only
    ]
    monkeypatch.setattr(cr, "collect_finished", lambda cfg, work, split: ([{"seed": 1}, {"seed": 2}], both))
    res = cr.compare_runs((cfg, Path("a")), (cfg, Path("b")), ("local", "own-family"))
    names = [x["name"] for x in res["rows"]]
    assert names == ["rgb: local, normal", "rgb: local, all weathers", "rgb: own-family, normal"]
    assert not any("error" in x for x in res["rows"])


def test_the_cli_takes_kinds_by_name_and_refuses_others():
    assert _kinds("all,obstacle") == (None, "obstacle")
    for bad in ("obstacles", "all,all", ""):
        with pytest.raises(argparse.ArgumentTypeError, match="expected comma-separated kinds"):
            _kinds(bad)
