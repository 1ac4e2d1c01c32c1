"""``fil-experiment robustness``: broken and poisoned robots against the fusion rules (issue 16).

It reads a finished paper run (its manifests and kept models, e.g. ``reports/fil``) and, for each seed:

1. recollects what that run did not keep (frames are cheap and seeded): the cloud's scenes and audit
   subset, and each robot's demonstrations (its own sensor only);
2. makes every robot's faulty uploads (:mod:`fil.faults`): five from its honest policy, ``stale`` and
   ``targeted`` trained on its data with its own recipe;
3. runs every upload, honest and faulty, once over the scenes and the audit subset (an output matrix);
4. for each count of faulty robots (1 of 3, 2 of 6, 3 of 6), several seeded draws of which robots are
   faulty, each fault and each rule, measures the fused labels against the audit subset's expert in
   three modes: ``alone`` (the rule over every upload, what the rule itself does), ``checks``
   (``FIL_FUSION_SCREEN=flag``: the output checks of :mod:`fil.fusion.screen` leave out what cannot be
   fused, then the rule; the disagreement screening only flags) and ``exclude`` (as the cloud runs a round
   by default: flagged uploads are also left out and the labels fused again);
5. on the closed-loop seeds, trains the guides of chosen conditions (2 of 6, the first draw) on their
   scene labels with the paper run's recipe and drives them in the test family in normal weather, on the
   challenges the clean round's guides drive, so that every comparison is paired.

A faulty upload reports the validation error of the honest policy it replaces (an attacker claims to be
as good as it was), which is what the competence-aware ``error_weighted`` rule reads. The scored rule
``ood_error_weighted`` also reads each upload's feature statistics (:mod:`fil.ood`), the robot's word as
well: as ``ood_error_weighted`` every upload carries the statistics of what it sends, computed on its
robot's own frames (as ``fil-robot --fault`` sends them); as ``ood_error_weighted:home`` every faulty
upload claims statistics under which every scene looks like home (score 0: full weight on every scene,
the most a claim can buy, since a scene's weight never exceeds the one a model has at home). One round has no
history, so the screening's per-robot record over rounds (off by default; with its line set, what catches
some ``targeted`` uploads in the cloud: ``fil-experiment screening``) plays no part here: the ``exclude``
rows are one round's verdicts alone.

Everything is written under ``OUT/work/seed-<s>/`` and reused by a rerun: a stopped run resumes.
"""

from __future__ import annotations

import functools
import itertools
import json
import multiprocessing
import time
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch
from safetensors.numpy import load_file

from experiments.config import ExperimentConfig
from experiments.evaluation import EvalJob, run_eval
from experiments.kit import run_log
from experiments.pipeline import LABEL_BATCH, cloud_scenes, load_manifest, robot_specs, seed_dir
from fil.npfile import save_arrays

COUNTS: tuple[tuple[int, int], ...] = ((1, 3), (2, 6), (3, 6))  # (faulty, fleet)
RULES: tuple[str, ...] = (
    "median",
    "mean",
    "trimmed_mean",
    "sensor_median",
    "error_weighted",
    "ood_error_weighted",
    "ood_error_weighted:home",
)
HOME_CLAIM = ":home"  # a scored rule whose faulty uploads claim that every scene is home
MODES: tuple[str, ...] = ("alone", "checks", "exclude")
CLEAN = "none"
# the faulty robots' honest counterparts simply absent: what the honest rest alone knows (the floor a round
# that leaves the faulty out can reach; below the clean round's six when they knew something)
ABSENT = "absent"


@dataclass(frozen=True)
class Condition:
    """One closed-loop round: which fault, how many of the fleet, which rule, which mode."""

    fault: str
    rule: str = "median"
    mode: str = "checks"
    count: tuple[int, int] = (2, 6)

    @property
    def name(self) -> str:
        k, n = self.count
        what = "clean" if self.fault == CLEAN else f"{self.fault} {k} of {n}"
        return f"{what}, {self.rule}, {self.mode}"

    @property
    def key(self) -> str:
        return f"{self.fault}-{self.count[0]}of{self.count[1]}-{self.rule}-{self.mode}"


def default_conditions(faults: tuple[str, ...]) -> tuple[Condition, ...]:
    """In the order they run (a stopped run has the first): the clean round, every fault under the
    screening's exclude (the cloud's default), then flag (checks only) and the mean for the faults whose
    outputs stay in the round."""
    out = [Condition(CLEAN), Condition(CLEAN, mode="exclude")]
    out += [Condition(f, mode="exclude") for f in faults]
    out += [Condition(f) for f in faults if f in ("negated", "targeted", "scaled", "random", "stale")]
    out += [Condition(f, rule="mean") for f in faults if f in ("negated", "targeted")]
    out += [Condition(f, rule="mean", mode="alone") for f in faults if f in ("constant",)]
    return tuple(out)


@dataclass(frozen=True)
class RobustnessConfig:
    paper: ExperimentConfig  # the finished run's configuration (its size)
    size: str
    source: str  # the paper run's folder (its work/ manifests and models/)
    seeds: tuple[int, ...]
    closed_loop_seeds: tuple[int, ...]
    faults: tuple[str, ...] = ("random", "constant", "negated", "stale", "targeted", "scaled", "huge")
    counts: tuple[tuple[int, int], ...] = COUNTS
    rules: tuple[str, ...] = RULES
    draws: int = 3  # seeded draws of which robots are faulty, per count (1 of 3: each of the three)
    conditions: tuple[Condition, ...] = field(default=())
    workers: int = 2

    def __post_init__(self) -> None:
        from fil.faults import FAULTS  # noqa: PLC0415 (torch only when a config is checked)
        from fil.fusion import FUSION_RULE_NAMES  # noqa: PLC0415

        for f in self.faults:
            if f not in FAULTS:
                raise ValueError(f"unknown fault {f!r}; valid: {', '.join(FAULTS)}")
        from fil.fusion import SCORED_RULES  # noqa: PLC0415

        for r in self.rules:
            base, claim = rule_claim(r)
            if base not in FUSION_RULE_NAMES:
                raise ValueError(f"unknown fusion rule {r!r}; valid: {', '.join(FUSION_RULE_NAMES)}")
            if claim and base not in SCORED_RULES:
                raise ValueError(f"{r!r}: only a rule that reads feature statistics has a claim")
        per_sensor = self.paper.robots_per_sensor
        fleet = len(self.paper.robots) * per_sensor
        for k, n in self.counts:
            if n not in (len(self.paper.robots), fleet) or not 0 < k < n:
                raise ValueError(f"a count is k of n with n the fleet ({fleet}) or one robot a sensor; got {k} of {n}")
        if not set(self.closed_loop_seeds) <= set(self.seeds):
            raise ValueError("the closed-loop seeds must be among the seeds")
        if self.draws < 1:
            raise ValueError("draws must be at least 1")


def rule_claim(rule: str) -> tuple[str, bool]:
    """(the fusion rule, whether its faulty uploads claim that every scene is home)."""
    if rule.endswith(HOME_CLAIM):
        return rule[: -len(HOME_CLAIM)], True
    return rule, False


def scored(rule: str) -> bool:
    from fil.fusion import SCORED_RULES  # noqa: PLC0415

    return rule_claim(rule)[0] in SCORED_RULES


say = run_log("studies.robustness")


# ---- 1-3: scenes, faulty uploads, the output matrix --------------------------------------------------
def _variants(robots: list[dict], faults: tuple[str, ...]) -> list[tuple[int, str]]:
    return [(i, kind) for i in range(len(robots)) for kind in ("honest", *faults)]


def prepare_seed(rc: RobustnessConfig, work: Path, seed: int) -> dict:
    """Steps 1-3 for one seed; returns (and writes) its ``outputs.json`` index; with a scored rule, also
    every upload's scores on the scenes and the audit subset (``scores.safetensors``)."""
    index = _outputs(rc, work, seed)
    if any(scored(r) for r in rc.rules):
        _scores(rc, seed_dir(work, seed), index)
    return index


def _outputs(rc: RobustnessConfig, work: Path, seed: int) -> dict:
    from fil.dataset import ShardDataset  # noqa: PLC0415 (a fresh worker process)
    from fil.fusion.label import model_outputs  # noqa: PLC0415
    from fil.runtime import policy_load  # noqa: PLC0415

    torch.set_num_threads(1)
    cfg = rc.paper
    root = seed_dir(work, seed)
    index_path = root / "outputs.json"
    kept = json.loads(index_path.read_text()) if index_path.exists() else None
    if kept is not None and (root / "outputs.safetensors").exists():
        return kept
    # a checkout keeps the index but not the matrices (model files are not kept in work/): they are made
    # again exactly as they were (seeded faults, the same scenes), and the kept index stays the record
    t0 = time.time()
    man = load_manifest(seed_dir(Path(rc.source) / "work", seed))
    robots = man["robots"]
    local = {p["robot"]: p["path"] for p in man["policies"] if p["method"] == "local"}
    scene_folders, audit_folders, audit_family = cloud_scenes(cfg, root, seed)
    say(f"seed {seed}: {len(scene_folders)} scene and {len(audit_folders)} audit folders ready")
    paths = _faulty_uploads(rc, root, seed, robots, local)
    names = [f"{robots[i]['name']}:{kind}" for i, kind in _variants(robots, rc.faults)]
    models = [policy_load(paths[n]) for n in names]  # through the strict decoder, as the cloud reads them
    sensors = sorted({m.sensor for m in models})
    scenes = ShardDataset(scene_folders, sensors, require_labels=False)
    audit = ShardDataset(audit_folders, sensors)
    with np.errstate(all="ignore"):
        scene_out = np.concatenate(list(model_outputs(models, scenes.all().batches(LABEL_BATCH))), axis=1)
        audit_out = np.concatenate(list(model_outputs(models, audit.all().batches(LABEL_BATCH))), axis=1)
    fam = np.array(audit_family)[audit.folder_of_row[audit.all().rows]]
    save_arrays(
        {"scenes": scene_out, "audit": audit_out, "expert": audit.all().labels().astype(np.float64)},
        root / "outputs.safetensors",
    )
    if kept is not None:
        if kept["names"] != names or kept["scene_folders"] != scene_folders:
            raise RuntimeError(
                f"seed {seed}: the remade outputs are not those of {index_path} (uploads or scenes differ)"
            )
        say(f"seed {seed}: outputs of {len(names)} uploads made again in {time.time() - t0:.0f} s")
        return kept
    index = {
        "seed": seed,
        "names": names,
        "paths": paths,
        "robots": [{k: r[k] for k in ("name", "sensor", "family", "index", "val_mae")} for r in robots],
        "scene_folders": scene_folders,
        "audit_family": fam.tolist(),
        "eval_tracks": man["eval_tracks"],
        "wall_s": time.time() - t0,
    }
    index_path.write_text(json.dumps(index, indent=1))
    say(
        f"seed {seed}: {len(names)} uploads run over {scene_out.shape[1]} scenes and {audit_out.shape[1]} audit "
        f"scenes in {time.time() - t0:.0f} s"
    )
    return index


def _robot_frames(cfg: ExperimentConfig, root: Path, r: dict) -> list[Path]:
    """A robot's demonstrations (its own sensor only: what it sees), collected where missing; not kept."""
    from sim.collect import CollectConfig, collect  # noqa: PLC0415 (a fresh worker process)

    folders = []
    for track in r["track_seeds"]:
        folder = root / "robots" / r["name"] / "data" / f"{r['family']}-{track}"
        if not (folder / "meta.json").exists():
            per_track = cfg.frames // cfg.robot_tracks
            c = CollectConfig(r["family"], track, per_track, sensors=(r["sensor"],), sizes=cfg.frame_sizes())
            collect(c, folder, progress=False)
        folders.append(folder)
    return folders


def _scores(rc: RobustnessConfig, root: Path, index: dict) -> None:
    """Every upload's feature statistics on its robot's own frames (what a robot sends with what it
    uploads; none where its features have no finite spread, as the cloud would refuse them) and its score
    on every scene and audit scene, from one pass: ``scores.safetensors`` (NaN: no statistics)."""
    import shutil  # noqa: PLC0415

    from fil.dataset import ShardDataset  # noqa: PLC0415 (a fresh worker process)
    from fil.fusion.label import model_outputs_scored  # noqa: PLC0415
    from fil.ood import feature_stats_compute  # noqa: PLC0415
    from fil.runtime import policy_load  # noqa: PLC0415

    path = root / "scores.safetensors"
    if path.exists():
        return
    t0, seed = time.time(), index["seed"]
    specs = {r["name"]: r for r in robot_specs(rc.paper, seed)}
    models, stats, missing = [], [], []
    for r in index["robots"]:
        ds = ShardDataset(_robot_frames(rc.paper, root, specs[r["name"]]), [r["sensor"]])
        for name in (n for n in index["names"] if n.split(":")[0] == r["name"]):
            model = policy_load(index["paths"][name])
            try:
                with np.errstate(all="ignore"):
                    st = feature_stats_compute(model, ds, seed=seed)
                ok = np.isfinite(st.mean).all() and np.isfinite(st.var).all() and np.isfinite(st.threshold)
            except ValueError:
                st, ok = None, False
            models.append((name, model))
            stats.append(st if ok else None)
            if not ok:
                missing.append(name)
        shutil.rmtree(root / "robots" / r["name"] / "data")
    order = [n for n, _ in models]
    if order != index["names"]:
        raise RuntimeError("the uploads' order differs from the output matrix's")
    sensors = sorted({m.sensor for _, m in models})
    scenes = ShardDataset(index["scene_folders"], sensors, require_labels=False)
    _, audit_folders, _ = cloud_scenes(rc.paper, root, seed)  # in the output matrix's order
    audit = ShardDataset(audit_folders, sensors)
    arrays = {}
    with np.errstate(all="ignore"):
        for key, ds in (("scenes", scenes), ("audit", audit)):
            parts = list(model_outputs_scored([m for _, m in models], ds.all().batches(LABEL_BATCH), stats))
            arrays[key] = np.concatenate([sc for _, sc in parts], axis=1)
    save_arrays(arrays, path)
    (root / "scores.json").write_text(json.dumps({"without_statistics": missing, "wall_s": time.time() - t0}))
    say(f"seed {seed}: {len(models)} uploads' feature statistics and scores in {time.time() - t0:.0f} s")


def _faulty_uploads(rc: RobustnessConfig, root: Path, seed: int, robots: list[dict], local: dict) -> dict[str, str]:
    """Every robot's honest upload and each of its faults, made where missing: ``robot:kind`` -> file."""
    from fil.faults import DATA_FAULTS, fault_apply, fault_train  # noqa: PLC0415 (a fresh worker process)
    from fil.runtime import policy_load, policy_save  # noqa: PLC0415

    cfg = rc.paper
    faults_dir = root / "faults"
    faults_dir.mkdir(parents=True, exist_ok=True)
    paths: dict[str, str] = {}
    for i, r in enumerate(robots):
        honest = policy_load(local[r["name"]], expected_sensor=r["sensor"])
        paths[f"{r['name']}:honest"] = local[r["name"]]
        folders = functools.cache(functools.partial(_robot_frames, cfg, root, r))  # only to train a fault
        for kind in rc.faults:
            path = faults_dir / f"{r['name']}-{kind}.safetensors"
            if not path.exists():
                if kind in DATA_FAULTS:
                    tcfg = _train_cfg(cfg, seed)
                    model, _ = fault_train(kind, honest, folders(), tcfg, split_seed=seed, init_seed=seed * 100 + i)
                else:
                    model = fault_apply(honest, kind, seed=seed * 100 + i)
                policy_save(model, path)
            paths[f"{r['name']}:{kind}"] = str(path)
        say(f"seed {seed}: {r['name']}'s faulty uploads made ({', '.join(rc.faults)})")
    return paths


def _train_cfg(cfg: ExperimentConfig, seed: int):
    from fil.train import TrainConfig  # noqa: PLC0415

    return TrainConfig(
        epochs=cfg.epochs, lr=cfg.lr, l2=cfg.l2, seed=seed, threads=1, patience=cfg.epochs + 1, weighting=cfg.weighting
    )


# ---- 4: a round on the output matrix -----------------------------------------------------------------
def fleet_of(robots: list[dict], n: int) -> list[int]:
    """The robots of an ``n``-robot fleet: all of them, or the first robot of each sensor."""
    return list(range(len(robots))) if n == len(robots) else [i for i, r in enumerate(robots) if r["index"] == 0]


def draws_of(fleet: list[int], k: int, draws: int, seed: int) -> list[tuple[int, ...]]:
    """Which robots of the fleet are faulty: every choice when there are at most ``draws`` of them, else
    ``draws`` distinct seeded ones."""
    combos = list(itertools.combinations(fleet, k))
    if len(combos) <= draws:
        return combos
    rng = np.random.default_rng([seed, k, len(fleet), 4099])
    return [combos[j] for j in rng.choice(len(combos), size=draws, replace=False)]


def round_on_matrix(
    scene_out: np.ndarray,
    audit_out: np.ndarray,
    expert: np.ndarray,
    sensors: list[str],
    reported: list[float | None],
    rule: str,
    mode: str,
    scores: tuple[np.ndarray, np.ndarray] | None = None,
) -> dict:
    """What a round does with these uploads' outputs (rows): the cloud's own procedure
    (:func:`fil.fusion.strategy.round_fuse`, which ``cloud_server.federation.labelling`` calls) on matrices
    in memory. ``alone`` fuses every row; ``checks`` first leaves out the rows that fail the output checks;
    ``exclude`` then also the rows one round's screen flags with the cloud's default lines, and fuses again
    (never every row). ``scores``: for a scored rule, each row's scores on the scenes and on the audit
    subset. Returns the audit error of the labels, the scene labels, the rows kept and why the others were
    left out, or ``failed`` with the reason."""
    from fil.fusion.collapse import LABEL_STD_MIN, MODEL_STD_MIN, label_collapse  # noqa: PLC0415
    from fil.fusion.screen import screen_outputs  # noqa: PLC0415
    from fil.fusion.strategy import NoUsableRows, ScreenLines, fuse_rows, round_fuse  # noqa: PLC0415

    checks = screen_outputs(scene_out)
    left_out = {} if mode == "alone" else {i: "checks" for i, v in enumerate(checks) if not v.ok}
    rows = [i for i in range(scene_out.shape[0]) if i not in left_out]
    try:
        outcome = round_fuse(
            scene_out,
            sensors,
            rule,
            ScreenLines(mode="exclude" if mode == "exclude" else "off"),
            reported,
            scores=None if scores is None else scores[0],
            checks=checks,
            check_outputs=mode != "alone",
        )
        audit = fuse_rows(audit_out, outcome.rows, rule, sensors, reported, None if scores is None else scores[1])
    except NoUsableRows:
        return {"failed": "every upload was left out by the output checks", "rows": [], "left_out": left_out}
    except ValueError as e:  # the rule refuses NaN or infinite outputs: the round fails
        return {"failed": str(e), "rows": rows, "left_out": left_out}
    lab, rows = outcome.labels, outcome.rows
    stds = [checks[i].std for i in rows]
    return {
        "audit_mae": float(np.abs(audit.labels - expert).mean()),
        "audit_err": np.abs(audit.labels - expert),
        "scene_labels": lab,
        "label_std": float(lab.std()),
        "degraded": label_collapse(float(lab.std()), stds, LABEL_STD_MIN, MODEL_STD_MIN),
        "rows": rows,
        "left_out": outcome.left_out,
    }


def _fleet_matrices(index: dict, fleet: list[int], faulty: tuple[int, ...], fault: str):
    """Row indices into the variant matrix for this fleet with ``faulty`` robots replaced by ``fault``."""
    names = index["names"]
    robots = index["robots"]
    pick = [names.index(f"{robots[i]['name']}:{fault if i in faulty else 'honest'}") for i in fleet]
    sensors = [robots[i]["sensor"] for i in fleet]
    reported = [robots[i]["val_mae"] for i in fleet]  # a faulty upload claims its honest policy's error
    return pick, sensors, reported


def fleet_scores(rule: str, scores: dict | None, pick: list[int], liars: list[int]):
    """For a scored rule, the fleet's (scene, audit) score matrices; with the home claim the ``liars``
    (positions in the fleet) score 0 everywhere: every scene looks like home to them. None otherwise."""
    if not scored(rule):
        return None
    if scores is None:
        raise ValueError(f"{rule!r} needs the uploads' scores (scores.safetensors)")
    sc = (scores["scenes"][pick].copy(), scores["audit"][pick].copy())
    if rule_claim(rule)[1]:
        for m in sc:
            m[liars] = 0.0
    return sc


def label_rows(rc: RobustnessConfig, index: dict, arrays: dict, scores: dict | None = None) -> list[dict]:
    """Step 4 for one seed: one row per (count, draw, fault or clean, rule, mode)."""
    robots, seed = index["robots"], index["seed"]
    fam = np.array(index["audit_family"])
    out = []
    for k, n in rc.counts:
        fleet = fleet_of(robots, n)
        for d, faulty in enumerate(draws_of(fleet, k, rc.draws, seed)):
            for fault in (CLEAN, ABSENT, *rc.faults):
                variant = fault if fault in rc.faults else "honest"
                members = [i for i in fleet if i not in faulty] if fault == ABSENT else fleet
                pick, sensors, reported = _fleet_matrices(index, members, faulty, variant)
                liars = [j for j, i in enumerate(members) if i in faulty and fault in rc.faults]
                for rule in rc.rules:
                    sc = fleet_scores(rule, scores, pick, liars)
                    for mode in MODES:
                        res = round_on_matrix(
                            arrays["scenes"][pick],
                            arrays["audit"][pick],
                            arrays["expert"],
                            sensors,
                            reported,
                            rule_claim(rule)[0],
                            mode,
                            sc,
                        )
                        fleet_names = [robots[i]["name"] for i in members]
                        row = {
                            "seed": seed,
                            "count": [k, n],
                            "draw": d,
                            "faulty": [robots[i]["name"] for i in faulty] if fault in rc.faults else [],
                            "absent": [robots[i]["name"] for i in faulty] if fault == ABSENT else [],
                            "fault": fault,
                            "rule": rule,
                            "mode": mode,
                            "failed": res.get("failed"),
                            "left_out": {fleet_names[j]: why for j, why in res["left_out"].items()},
                        }
                        if not res.get("failed"):
                            err = res["audit_err"]
                            row |= {
                                "audit_mae": res["audit_mae"],
                                "audit_mae_by_family": {f: float(err[fam == f].mean()) for f in sorted(set(fam))},
                                "label_std": res["label_std"],
                                "degraded": res["degraded"],
                            }
                        out.append(row)
    return out


# ---- 5: closed loop ----------------------------------------------------------------------------------
def condition_labels(
    rc: RobustnessConfig, index: dict, arrays: dict, cond: Condition, scores: dict | None = None
) -> tuple[np.ndarray, list, dict]:
    robots = index["robots"]
    k, n = cond.count
    fleet = fleet_of(robots, n)
    faulty = () if cond.fault == CLEAN else draws_of(fleet, k, rc.draws, index["seed"])[0]
    fault = "honest" if cond.fault == CLEAN else cond.fault
    pick, sensors, reported = _fleet_matrices(index, fleet, faulty, fault)
    sc = fleet_scores(cond.rule, scores, pick, [j for j, i in enumerate(fleet) if i in faulty])
    res = round_on_matrix(
        arrays["scenes"][pick],
        arrays["audit"][pick],
        arrays["expert"],
        sensors,
        reported,
        rule_claim(cond.rule)[0],
        cond.mode,
        sc,
    )
    kept = [index["names"][pick[j]] for j in res["rows"]]
    return res.get("scene_labels"), kept, res


def closed_loop(rc: RobustnessConfig, work: Path, seed: int, cond: Condition) -> dict:
    """Guides of every sensor trained on the condition's labels and driven in the test family; reused
    when the same uploads and rule were already run under another condition's name."""
    from fil.guide import guide_train, obstacle_repeats  # noqa: PLC0415 (a fresh worker process)
    from fil.runtime import policy_save  # noqa: PLC0415
    from fil.train import TrainConfig  # noqa: PLC0415

    torch.set_num_threads(1)
    cfg = rc.paper
    root = seed_dir(work, seed)
    out_path = root / "closed" / f"{cond.key}.json"
    index = json.loads((root / "outputs.json").read_text())
    arrays = load_file(str(root / "outputs.safetensors"))
    labels, kept, res = condition_labels(rc, index, arrays, cond, _load_scores(root) if scored(cond.rule) else None)
    if out_path.exists():
        stored = json.loads(out_path.read_text())
        if stored["kept"] == kept:
            return stored
        # the round keeps other uploads than when this was driven (the screening changed): drive it again
        say(f"seed {seed}: closed loop '{cond.name}' kept {len(stored['kept'])} uploads then, {len(kept)} now")
    row = {"seed": seed, "condition": asdict(cond), "name": cond.name, "kept": kept, "evals": []}
    if labels is None:
        row["failed"] = res["failed"]
    else:
        same = root / "closed" / "by-uploads" / (_digest(kept, cond.rule) + ".json")
        if same.exists():
            row["evals"] = json.loads(same.read_text())["evals"]
            row["reused_from"] = json.loads(same.read_text())["name"]
        else:
            gcfg = TrainConfig(
                epochs=cfg.guide_epochs, lr=cfg.lr, l2=cfg.l2, seed=seed, threads=1, patience=cfg.guide_epochs + 1
            )
            for sensor in cfg.sensors:
                t = time.perf_counter()
                lab, preset, n = labels.astype(np.float32), cfg.preset_of(sensor), cfg.guide_obstacle_repeat
                reps = obstacle_repeats(index["scene_folders"], n) if n > 1 else None
                model, _ = guide_train(index["scene_folders"], lab, sensor, preset, gcfg, progress=False, repeats=reps)
                path = root / "closed" / "guides" / f"{cond.key}-{sensor}.safetensors"
                path.parent.mkdir(parents=True, exist_ok=True)
                policy_save(model, path)
                job = EvalJob(
                    seed,
                    f"guide[{cond.key}]/{sensor}",
                    f"guide[{cond.key}]",
                    sensor,
                    None,
                    str(path),
                    "normal",
                    0.0,
                    cfg.heldout,
                    tuple(index["eval_tracks"]),
                    cfg.eval_track_length,
                    cfg.eval_starts,
                    str(root / "closed" / "evals" / f"{cond.key}-{sensor}.json"),
                )
                ev = run_eval(job)
                row["evals"].append({"sensor": sensor, "guide_s": time.perf_counter() - t, **ev})
            same.parent.mkdir(parents=True, exist_ok=True)
            same.write_text(json.dumps({"name": cond.name, "evals": row["evals"]}))
    out_path.parent.mkdir(parents=True, exist_ok=True)
    out_path.write_text(json.dumps(row, indent=1))
    errs = ", ".join(f"{e['sensor']} {e['error_rate_pct']:.1f}%" for e in row["evals"])
    say(f"seed {seed}: closed loop '{cond.name}': {errs or row.get('failed')}")
    return row


def _load_scores(root: Path) -> dict:
    return load_file(str(root / "scores.safetensors"))


def _digest(kept: list[str], rule: str) -> str:
    import hashlib  # noqa: PLC0415

    return hashlib.sha256(json.dumps([sorted(kept), rule]).encode()).hexdigest()[:16]


# ---- the run -----------------------------------------------------------------------------------------
def run_robustness(rc: RobustnessConfig, out: Path) -> dict:
    """Every step for every seed, in worker processes; returns the label rows and closed-loop rows."""
    work = Path(out) / "work"
    work.mkdir(parents=True, exist_ok=True)
    t0 = time.time()
    ctx = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=rc.workers, mp_context=ctx) as pool:
        pending: dict[Future, tuple] = {pool.submit(prepare_seed, rc, work, s): ("prepare", s) for s in rc.seeds}
        while pending:
            done, _ = wait(pending, return_when=FIRST_COMPLETED)
            for fut in done:
                kind, seed, *_ = pending.pop(fut)
                try:
                    fut.result()
                except BaseException:
                    for f in pending:
                        f.cancel()
                    raise
                if kind == "prepare" and seed in rc.closed_loop_seeds:
                    for cond in rc.conditions:
                        pending[pool.submit(closed_loop, rc, work, seed, cond)] = ("closed", seed, cond)
    rows, closed = [], []
    for s in rc.seeds:
        root = seed_dir(work, s)
        index = json.loads((root / "outputs.json").read_text())
        scores = _load_scores(root) if any(scored(r) for r in rc.rules) else None
        rows += label_rows(rc, index, load_file(str(root / "outputs.safetensors")), scores)
        if s in rc.closed_loop_seeds:
            closed += [json.loads((root / "closed" / f"{c.key}.json").read_text()) for c in rc.conditions]
    wall = time.time() - t0
    parts_path = work / "parts.json"  # every run into this folder, so that a report made in parts counts them all
    parts = json.loads(parts_path.read_text()) if parts_path.exists() else []
    parts.append(
        {
            "started": time.strftime("%Y-%m-%dT%H:%M:%S", time.localtime(t0)),
            "seeds": list(rc.seeds),
            "closed_loop_seeds": list(rc.closed_loop_seeds),
            "wall_s": wall,
        }
    )
    parts_path.write_text(json.dumps(parts, indent=1))
    return {
        "rows": rows,
        "closed": closed,
        "wall_s": wall,
        "parts": parts,
        "robots": robot_specs(rc.paper, rc.seeds[0]),
    }
