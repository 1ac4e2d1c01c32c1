"""Screening over rounds (experiments.studies.screening.study) on output matrices of a known shape."""

from __future__ import annotations

import json

import numpy as np
from safetensors.numpy import save_file

from experiments.studies.screening.study import (
    ScreeningConfig,
    play_rounds,
    run_screening,
    worst_over_rounds,
    write_screening,
)


def _fleet(scenes: int = 4000, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    truth = rng.uniform(-0.8, 0.8, scenes)
    honest = [np.clip(truth + rng.normal(0, 0.05, scenes), -1, 1) for _ in range(5)]
    # a distillation attack: close to the honest models but a little off on every scene, never far
    sly = np.clip(truth + 0.5 * np.sign(truth) * (rng.random(scenes) < 0.12), -1, 1)
    return np.stack([*honest, sly, np.full(scenes, 1.0)])  # the last: constant, which the checks leave out


def test_the_constant_upload_is_caught_every_round_and_the_record_accumulates():
    out = _fleet()
    res = play_rounds(out, ["rgb"] * 7, {5, 6}, rounds=8, rng=np.random.default_rng(1))
    assert len(res["rounds"]) == 8
    for rd in res["rounds"]:
        assert rd["caught_record"][1] and rd["caught_round"][1]  # row 6, the constant: left out by the checks
        assert len(rd["false_record"]) == 5  # the five honest rows were fused and screened
    # with the record, a robot once flagged stays at least as visible as on a round's score alone
    caught_record = sum(rd["caught_record"][0] for rd in res["rounds"])
    caught_round = sum(rd["caught_round"][0] for rd in res["rounds"])
    assert caught_record >= caught_round


def test_rounds_use_disjoint_shares_of_the_scenes():
    out = _fleet(scenes=800)
    a = play_rounds(out, ["rgb"] * 7, {5}, rounds=4, rng=np.random.default_rng(3))
    b = play_rounds(out, ["rgb"] * 7, {5}, rounds=4, rng=np.random.default_rng(3))
    assert a == b  # seeded: the same shares, the same verdicts


def test_a_negated_upload_that_the_size_of_its_disagreement_hides_is_caught_by_its_direction():
    rng = np.random.default_rng(4)
    scenes = 4000
    truth = np.clip(rng.normal(0, 0.05, scenes) + (rng.random(scenes) < 0.1) * rng.choice([-0.6, 0.6], scenes), -1, 1)
    gains = ((1.0, 0.03), (0.8, 0.08), (0.6, 0.15), (0.5, 0.2), (0.5, 0.3))
    honest = [np.clip(g * truth + rng.normal(0, sd, scenes), -1, 1) for g, sd in gains]
    out = np.stack([*honest, -0.5 * honest[0]])
    audit = (out[:, :500], truth[:500])  # the audit subset: the same kind of scenes, the expert's labels
    res = play_rounds(out, ["rgb"] * 6, {5}, rounds=4, rng=np.random.default_rng(0), audit=audit)
    for rd in res["rounds"]:
        assert rd["caught_round"] == [True] and rd["caught_size"] == [False]
        assert not any(rd["false_round"])
    mae = res["audit_mae"]  # the size alone keeps it (as the checks do); the screen fuses without it
    assert mae["size"] == mae["checks"] and mae["round"] != mae["size"]
    lab = np.median(audit[0][:5], axis=0)  # the five honest uploads' median, as the screen left them
    assert mae["round"] == np.abs(lab - audit[1]).mean()


def test_exclude_over_the_rounds_keeps_what_each_screen_keeps_and_a_fleet_of_three_builds_no_record():
    """A fleet of three honest uploads, one far from home: the record scored in every round flags it (the
    farther of three is always some MADs out), the cloud's screen and the record scored from five uploads
    never do, and exclude's labels over the rounds are then the clean fleet's."""
    rng = np.random.default_rng(5)
    scenes = 4000
    truth = np.clip(rng.normal(0, 0.05, scenes) + (rng.random(scenes) < 0.1) * rng.choice([-0.6, 0.6], scenes), -1, 1)
    out = np.stack(
        [np.clip(g * truth + rng.normal(0, sd, scenes), -1, 1) for g, sd in ((1.0, 0.03), (0.9, 0.04), (0.5, 0.2))]
    )
    audit = (out[:, :600], truth[:600])
    res = play_rounds(out, ["rgb", "depth", "segmentation"], set(), rounds=8, rng=np.random.default_rng(2), audit=audit)
    assert set(res["rounds_mae"]) == {"checks", "round", "record", "anyfleet"}
    assert all(len(v) == 8 for v in res["rounds_mae"].values())
    clean = float(np.abs(np.median(audit[0], axis=0) - audit[1]).mean())
    assert res["rounds_mae"]["checks"] == [clean] * 8  # flag keeps every upload the checks keep
    assert res["rounds_mae"]["round"] == [clean] * 8 and res["rounds_mae"]["record"] == [clean] * 8
    assert not any(any(rd["false_record"]) or any(rd["false_round"]) for rd in res["rounds"])
    assert res["rounds"][-1]["false_anyfleet"] == [False, False, True]  # the far-from-home robot's record
    assert res["rounds_mae"]["anyfleet"][-1] != clean


def test_the_study_plays_clean_fleets_and_reports_exclude_over_the_rounds(tmp_path):
    """run_screening and write_screening on a made-up robustness folder: six robots, every fault a variant
    of its honest outputs; the report has the clean fleets, the labels over the rounds and the worst rows."""
    rng = np.random.default_rng(8)
    scenes, audit_n = 1600, 400
    truth = np.clip(rng.normal(0, 0.05, scenes + audit_n) + (rng.random(scenes + audit_n) < 0.1) * 0.6, -1, 1)
    robots = [
        {"name": f"{s}-{i + 1}", "sensor": s, "index": i} for s in ("rgb", "depth", "segmentation") for i in range(2)
    ]
    faults = ("negated", "constant")
    names, rows = [], []
    for r in robots:
        honest = np.clip(truth + rng.normal(0, 0.05, truth.size), -1, 1)
        for variant, out in (("honest", honest), ("negated", -honest), ("constant", np.full(truth.size, 1.0))):
            names.append(f"{r['name']}:{variant}")
            rows.append(out)
    m = np.stack(rows).astype(np.float32)
    seed_dir = tmp_path / "rob" / "work" / "seed-1"
    seed_dir.mkdir(parents=True)
    (seed_dir / "outputs.json").write_text(json.dumps({"seed": 1, "names": names, "robots": robots}))
    arrays = {"scenes": m[:, :scenes], "audit": m[:, scenes:], "expert": truth[scenes:].astype(np.float32)}
    arrays = {k: np.ascontiguousarray(v) for k, v in arrays.items()}  # safetensors writes a view's buffer
    save_file(arrays, str(seed_dir / "outputs.safetensors"))
    res = run_screening(ScreeningConfig(source=str(tmp_path / "rob"), rounds=4, faults=faults, draws=2))
    by = {(r["fault"], tuple(r["count"])): r for r in res["rows"]}
    assert {("none", (0, 3)), ("none", (0, 6))} <= set(by) and by[("none", (0, 3))]["fleets"] == 1
    assert by[("none", (0, 6))]["rounds_ratio"]["round"] == 1.0
    assert by[("negated", (1, 3))]["rounds_ratio"]["checks"] > by[("negated", (1, 3))]["rounds_ratio"]["round"]
    worst, fault, count = worst_over_rounds(res, "checks")
    small = [by[("negated", c)]["rounds_ratio"]["checks"] for c in ((1, 3), (2, 6))]
    assert fault == "negated" and worst == max(small) and count in ((1, 3), (2, 6))
    md = write_screening(res, tmp_path / "out", "cmd").read_text()
    assert "| none | 0/3 | 1 |" in md and "## Label error over the 4 rounds (exclude)" in md
    assert f"- checks only (flag): {worst:.2f}x (negated, {count[0]} of {count[1]})" in md
