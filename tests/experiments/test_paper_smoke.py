"""The smallest real configuration of ``fil-experiment paper``: PyBullet worlds, torch training, the
fusion and guide functions the cloud uses, closed-loop evaluation, in worker processes. It checks the
report's structure and that every number is finite; the claims are the benchmark's business."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

from experiments.config import SIZES, WEATHERS
from experiments.pipeline import robot_specs
from experiments.tables import METHODS, TABLE2_METHODS
from fil.fusion import FUSION_RULE_NAMES

ROOT = Path(__file__).resolve().parents[2]


def _numbers(v, path="$"):
    if isinstance(v, bool):
        return
    if isinstance(v, int | float):
        yield path, v
    elif isinstance(v, dict):
        for k, x in v.items():
            yield from _numbers(x, f"{path}.{k}")
    elif isinstance(v, list):
        for i, x in enumerate(v):
            yield from _numbers(x, f"{path}[{i}]")


def _reject_constant(name: str):
    raise ValueError(f"results.json holds {name}, which is not JSON")


def _run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "experiments.cli", "paper", "--size", "smoke", *args],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=900,
        check=False,
    )


@pytest.mark.slow
def test_smoke_run_in_two_parts_writes_a_complete_report_with_kept_models(tmp_path):
    out = tmp_path / "paper"
    cfg = SIZES["smoke"]
    first = _run("--out", str(out), "--seeds", str(cfg.seeds[0]))  # part 1
    assert first.returncode == 0, first.stderr[-4000:]
    assert "evaluation 1/" in first.stderr and "trained everything" in first.stderr  # progress lines
    res = _run("--out", str(out))  # part 2: every seed of the size; the first one is reused, not retrained
    assert res.returncode == 0, res.stderr[-4000:]
    assert f"[seed {cfg.seeds[0]}" not in res.stderr and f"[seed {cfg.seeds[1]}" in res.stderr
    parts = json.loads((out / "work" / "parts.json").read_text())
    assert [p["seeds"] for p in parts] == [[cfg.seeds[0]], list(cfg.seeds)]

    data = json.loads((out / "results.json").read_text(), parse_constant=_reject_constant)
    for png in ("endpoints.png", "table1.png", "table2.png", "fig10.png"):
        assert (out / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    md = (out / "report.md").read_text()
    headings = [
        "## Primary endpoints",
        "## Table 1",
        "## Table 2",
        "## Fig. 10",
        "## Secondary comparisons",
        "## Informative weathers",
        "## What we found",
        "## Fusion",
        "## Time per seed",
        "## Kept models",
    ]
    assert [md.index(h) for h in headings] == sorted(md.index(h) for h in headings)  # primary endpoints first
    for name in METHODS.values():
        assert name in md
    assert "[paper 3.45]" in md  # the paper's Table 1 beside ours (rgb, local, obstacles)

    sensors = [s for s, _ in cfg.robots]
    assert data["config"]["seeds"] == list(cfg.seeds)
    assert [p["sensor"] for p in data["primary"]] == [s for s in sensors for _ in range(2)]
    for p in data["primary"]:
        if p["defined"]:
            assert p["seeds"] == len(cfg.seeds) and p["t_ci"] is not None and len(p["bootstrap_ci"]) == 2
    assert set(data["table1"]) == set(sensors) == set(data["table2"])
    for s in sensors:
        assert set(data["table1"][s]) == set(METHODS)
        assert set(data["table2"][s]) == set(TABLE2_METHODS)
        for row in data["table1"][s].values():
            for cell in row.values():
                assert cell["n"] == len(cfg.seeds) and cell["total"] > 0
                assert cell["mean"] is not None and cell["ci95"] is not None
        for row in data["table2"][s].values():
            assert set(row["weathers"]) == set(cfg.weathers) and set(cfg.weathers) <= set(WEATHERS)
        for m in ("local", "fil-median"):
            assert data["fig10"][s][m]["epoch"][0] == 0
    # the own family: every evaluated robot's general policy at home, apart from the paired tables
    own = data["own_family"]
    assert set(own["summary"]) == set(sensors)
    assert len(own["evaluations"]) == len(cfg.seeds) * len(sensors) * cfg.eval_robots
    assert {e["family"] for e in own["evaluations"] if e["sensor"] == "rgb"} == {"town"}
    assert "## Own family" in md and not any(e["method"] == "own-family" for e in data["evaluations"])
    # label quality per scene family, and the cloud's database in every weather share it was asked for
    for rule in cfg.rules:
        per_family = data["fusion"][rule]["audit_by_family"]
        assert set(per_family) == set(cfg.scene_families)
        assert all(set(v["model_mae"]) == set(data["fusion"][rule]["audit_model_mae"]) for v in per_family.values())
    assert "Label quality per scene family" in md
    # the targets table: every target met, missed or not defined, never silently absent
    names = {t["target"].split(":")[0] for t in data["targets"]}
    assert {"own family", "Table 1", "Table 2", "best FIL within 1.25x the oracle's error"} <= names
    assert all(t["met"] in (True, False, None) and t["value"] for t in data["targets"])
    assert md.index("## Targets") < md.index("## Own family") < md.index("## Table 1")
    # the references bound every table: the expert completes every challenge
    assert data["table1"]["rgb"]["expert"]["error_rate_pct"]["mean"] == 0.0
    # every policy of a seed drove the same challenges: one table per seed, one outcome string per evaluation
    evals = data["evaluations"]
    for seed in cfg.seeds:
        mine = [e for e in evals if e["seed"] == seed]
        assert mine and {len(e["passed"]) for e in mine} == {len(data["challenges"][str(seed)])}
        for e in mine:
            assert e["passed"].count("0") == e["challenges"]["failed"]
    for key in ("primary", "table1", "table2", "fig10", "fusion", "epochs_to_reach", "relative_reduction"):
        found = list(_numbers(data[key], key))
        assert found
        bad = [(p, v) for p, v in found if not math.isfinite(v)]
        assert not bad, bad[:5]

    # kept models: the index matches the files, and a kept model re-driven gives the reported outcomes
    index = json.loads((out / "models" / "index.json").read_text())["models"]
    assert not (out / "models" / "partial").exists()  # the seeds' mirrors went once their models were kept
    files = {p.relative_to(out / "models").as_posix() for p in (out / "models").rglob("*.safetensors")}
    assert {m["path"] for m in index} == files
    assert len(index) == sum(len(m["policies"]) for m in _manifests(out / "work", cfg.seeds))
    general = next(m for m in index if m["role"] == "general" and m["seed"] == cfg.seeds[0] and m["sensor"] == "rgb")
    assert general["family"] == "town"
    row = next(
        e
        for e in evals
        if e["seed"] == general["seed"]
        and e["robot"] == general["robot"]
        and e["method"] == "local"
        and e["weather"] == "normal"
    )
    tracks = ",".join(str(t) for t in dict.fromkeys(c[0] for c in data["challenges"][str(general["seed"])]))
    drive = subprocess.run(
        [
            sys.executable,
            "-m",
            "sim.cli",
            "evaluate",
            "--policy",
            str(out / "models" / general["path"]),
            "--family",
            "neighborhood",
            "--seeds",
            tracks,
            "--starts",
            str(cfg.eval_starts),
            "--track-length",
            str(cfg.eval_track_length),
            "--weather",
            "normal",
            "--json",
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
        check=True,
    )
    again = json.loads(drive.stdout)["outcomes"]
    assert "".join("1" if o["passed"] else "0" for o in again) == row["passed"]

    rep = _run("--out", str(out), "--report-only")  # a stopped run's finished seeds can be reported
    assert rep.returncode == 0, rep.stderr[-2000:]

    # a seed stopped before its manifest resumes where it stopped: only what is missing is trained again
    from experiments.pipeline import run_seed, seed_dir  # noqa: PLC0415

    root = seed_dir(out / "work", cfg.seeds[0])
    before = json.loads((root / "manifest.json").read_text())
    (root / "manifest.json").unlink()
    victim = next(p for p in before["policies"] if p["method"] == "fil-median")
    Path(victim["path"]).unlink()
    Path(victim["history"]).unlink()
    kept = {p["path"]: Path(p["path"]).stat().st_mtime_ns for p in before["policies"] if p is not victim}
    after = run_seed(cfg, out / "work", cfg.seeds[0])
    assert [p["id"] for p in after["policies"]] == [p["id"] for p in before["policies"]]
    assert Path(victim["path"]).exists()
    assert {p: Path(p).stat().st_mtime_ns for p in kept} == kept  # nothing else was trained again
    assert after["fusion"].keys() == before["fusion"].keys()

    _robustness_smoke(out, tmp_path / "robustness", cfg)
    _guides_smoke(out, tmp_path / "guides", cfg)
    _ood_smoke(out, tmp_path / "ood", cfg)


def _cli(args: list[str], timeout: int) -> subprocess.CompletedProcess:
    """``fil-experiment ARGS`` from the checkout, its output captured."""
    cmd = [sys.executable, "-m", "experiments.cli", *args]
    return subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=timeout, check=False)


def _ood_smoke(paper: Path, out: Path, cfg) -> None:
    """``fil-experiment ood --smoke`` on the finished smoke run (which kept no frames): it recaptures each
    seed's frames, scores the audit scenes, chooses on the first seed and confirms on the second."""
    first = str(cfg.seeds[0])
    args = ["ood", "--from", str(paper), "--out", str(out), "--smoke", "--choose-on", first]
    res = _cli(args, timeout=900)
    assert res.returncode == 0, res.stderr[-4000:]
    data = json.loads((out / "results.json").read_text(), parse_constant=_reject_constant)
    assert [s["seed"] for s in data["seeds"]] == list(cfg.seeds)
    for s in data["seeds"]:
        assert s["frames"] == "recaptured" and not (out / "work" / "frames" / f"seed-{s['seed']}").exists()
        assert {"median", "ood_weighted:pooled:p1", "ood_error_weighted:penultimate:p1"} <= set(s["mae"])
        assert all(0 <= v["all"] < 2 for v in s["mae"].values())
        for robot in s["scores"]["pooled"].values():
            assert robot["auroc_other_family"] is None or 0 <= robot["auroc_other_family"] <= 1
    md = (out / "report.md").read_text()
    assert f"**Chosen on seeds [{first}]**" in md and f"**Confirmation on seeds [{cfg.seeds[1]}]**" in md
    assert (out / "mae.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    again = _cli(args, timeout=300)
    assert again.returncode == 0 and "reused" in again.stdout  # every seed's figures are kept


def _guides_smoke(paper: Path, out: Path, cfg) -> None:
    """``fil-experiment guides --smoke`` on the finished smoke run: the paper's arm, the informative one
    (depth's guide without the rain and snow scenes it cannot see) and the ood one (labels from the
    robots' feature statistics, recaptured from their frames), driven beside the robots' own."""
    res = subprocess.run(
        [
            sys.executable,
            "-m",
            "experiments.cli",
            "guides",
            "--from",
            str(paper),
            "--size",
            "smoke",
            "--out",
            str(out),
            "--smoke",
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=900,
        check=False,
    )
    assert res.returncode == 0, res.stderr[-4000:]
    folder = out / "validation"
    assert (out / "work" / "parts.json").exists()  # one work folder for both splits: guides trained once
    data = json.loads((folder / "results.json").read_text(), parse_constant=_reject_constant)
    assert (folder / "guides-validation.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert {e["family"] for e in data["evaluations"]} == {cfg.validation}
    guides = {(g["seed"], g["arm"], g["sensor"]): g for g in data["guides"]}
    for seed in cfg.seeds:
        paper_g, info = guides[(seed, "paper", "depth")], guides[(seed, "informative", "depth")]
        assert info["scenes"] < paper_g["scenes"] and info["same_as"] == "informative"  # rain and snow left out
        # rgb sees through every weather: its informative guide is the paper's, not trained twice
        assert guides[(seed, "informative", "rgb")]["same_as"] == "paper"
        assert guides[(seed, "informative", "rgb")]["path"] == guides[(seed, "paper", "rgb")]["path"]
        # the ood arm's labels are the rule's, on the same scenes: other labels, another guide
        root = out / "work" / f"seed-{seed}"
        median = json.loads((root / "labels-median-x1.json").read_text())
        ood = json.loads((root / "labels-ood_error_weighted-x1.json").read_text())
        assert ood["scenes"] == median["scenes"] and ood["labels"] != median["labels"]
        stats = sorted(p.stem for p in (root / "feature-stats").glob("*.json"))
        assert stats == sorted(r["name"] for r in robot_specs(cfg, seed))  # one per robot, as uploads carry
        assert not (root / "frames").exists()  # the recaptured frames are deleted
        assert guides[(seed, "ood", "depth")]["path"] != guides[(seed, "paper", "depth")]["path"]
        # every rule's labels tabled on the same scenes: the median's are the paper arm's own
        table = json.loads((root / "rules-x1.json").read_text())
        assert set(table["rules"]) == set(FUSION_RULE_NAMES) and table["scenes"] == median["scenes"]
        assert table["rules"]["median"]["all"] == pytest.approx(median["mae"], abs=1e-6)
        assert table["rules"]["ood_error_weighted"]["all"] == pytest.approx(ood["mae"], abs=1e-6)
        assert sorted(table["uploads"]) == stats and 0 <= table["shares"]["obstacle_scenes"] <= 1
        # the rgb robots retrained with `fine` on their recaptured frames: kept, frames gone, other labels
        retrained = {p.stem: json.loads(p.read_text()) for p in (root / "uploads-rgb-fine").glob("*.json")}
        assert sorted(retrained) == sorted(r["name"] for r in robot_specs(cfg, seed) if r["sensor"] == "rgb")
        assert all(v["preset"] == "fine" and v["val_mae"] > 0 for v in retrained.values())
        assert not (root / "frames-rgb-fine").exists()
        fine = json.loads((root / "labels-median-x3-rgb-fine.json").read_text())
        assert fine["scenes"] > median["scenes"]  # labelled apart, on the 3x database
    assert set(data["rules_labels"]["rules"]) == set(FUSION_RULE_NAMES)
    for sensor in cfg.sensors:
        s = data["summary"][sensor]
        assert s["local"]["n"] == len(cfg.seeds)
        assert s["arms"]["informative"]["vs_paper"]["seeds"] == len(cfg.seeds)
        assert s["arms"]["ood"]["vs_paper"]["seeds"] == len(cfg.seeds)
        assert 0 <= s["arms"]["paper"]["label_mae"]["mean"] < 2
    md = (folder / "report.md").read_text()
    assert "## depth" in md and "## What we found" in md


def _robustness_smoke(paper: Path, out: Path, cfg) -> None:
    """``fil-experiment robustness --smoke`` on the finished smoke run: every fault and rule in label
    error, the clean round and two faults in closed loop, the report's structure and its figure."""
    res = subprocess.run(
        [
            sys.executable,
            "-m",
            "experiments.cli",
            "robustness",
            "--from",
            str(paper),
            "--size",
            "smoke",
            "--out",
            str(out),
            "--smoke",
            "--closed-loop-seeds",
            str(cfg.seeds[0]),
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=900,
        check=False,
    )
    assert res.returncode == 0, res.stderr[-4000:]
    assert "faulty uploads made" in res.stderr and "closed loop 'clean, median, checks'" in res.stderr
    md = (out / "report.md").read_text()
    for h in ("## Targets", "## Label error, the rule alone", "## Who was left out", "## Guides in closed loop"):
        assert h in md, h
    assert (out / "robustness.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    data = json.loads((out / "results.json").read_text(), parse_constant=_reject_constant)
    from fil.faults import FAULTS  # noqa: PLC0415

    cells = {(tuple(c["count"]), c["fault"], c["rule"], c["mode"]): c for c in data["summary"]}
    assert {f for _, f, _, _ in cells} == {"none", "absent", *FAULTS}
    # what the checks are for: huge alone sinks every round; as the cloud runs it, it is always left out
    assert cells[((2, 6), "huge", "median", "alone")]["failed"] == cells[((2, 6), "huge", "median", "alone")]["rounds"]
    for count in ((1, 3), (2, 6), (3, 6)):
        for fault in ("huge", "constant"):
            c = cells[(count, fault, "median", "checks")]
            assert c["failed"] == 0 and c["faulty_left_out"] == 1.0, (count, fault)
    assert {t["target"].split(" ")[0] for t in data["targets"]} >= {"median's", "mean's", "no"}
    # the scored rule, with the statistics each upload computed for what it sends and with faulty uploads
    # that claim home everywhere: the same rounds when no robot is faulty, other labels when some are
    for s in cfg.seeds:
        assert (out / "work" / f"seed-{s}" / "scores.safetensors").exists()
        assert not any((out / "work" / f"seed-{s}" / "robots").glob("*/data"))  # the frames are not kept
    own, home = "ood_error_weighted", "ood_error_weighted:home"
    clean = [cells[((2, 6), "none", r, "alone")]["audit_mae"]["mean"] for r in (own, home)]
    assert clean[0] == clean[1]
    negated = [cells[((3, 6), "negated", r, "alone")]["audit_mae"]["mean"] for r in (own, home)]
    assert negated[0] != negated[1]
    assert len([c for c in data["closed_loop"] if "diff_pp" in c]) == 2 * len(cfg.sensors)


def _manifests(work: Path, seeds) -> list[dict]:
    return [json.loads((work / f"seed-{s}" / "manifest.json").read_text()) for s in seeds]
