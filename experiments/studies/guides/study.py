"""The guides' study: what a sensor's guide lacks, measured on the validation family.

In the full run (reports/fil, 4 seeds) the depth guide failed 62.6% of the test family's challenges
against its robots' own 2.7%, and it fitted its own fused labels far worse than the other guides (best
validation MAE 0.07-0.12 against rgb's 0.04). Three explanations, each an arm here, all trained with the
run's guide recipe on the cloud's scenes and driven on the validation family beside the robots' own
general policies (the same challenges, so every comparison is paired):

* ``paper``: the run's database (800 scenes a family over 4 tracks, 40% in graded bad weather), median
  labels. The baseline, and a check that this study rebuilds the run's guides.
* ``informative``: each guide trained only on the scenes whose weather its sensor can see through (the
  weather check's cells, chosen on the validation family before the run: depth in rain and snow is not).
  Labels of a rain scene come from the rgb and segmentation models, which see it; a depth guide asked to
  reproduce them from a depth view that shows nothing can only learn noise.
* ``more``: three times the scenes (12 tracks a family, 12,000 scenes), median labels: the database is
  small beside a robot's 24,000 frames.
* ``more-informative``: both.
* ``more6``: six times the scenes (24 tracks a family, 24,000 scenes: a robot's own frame count).
* ``expert``: the run's scenes with the expert's own labels, a diagnostic bound, never a FIL arm (the cloud
  has no expert): how much of the gap is label quality rather than scenes.
* ``ood`` and ``more-ood`` (added 2026-12-17): the run's database and the 3x one, labelled with
  ``ood_error_weighted``, the rule the ood study chose on the audit scenes (``fil-experiment ood``): what
  its better labels do in closed loop, paired with the median's guides on the same database. The rule
  needs each upload's feature statistics, which a robot computes on its own frames; the study recaptures
  those frames with the run's configuration (the world is deterministic), keeps the statistics in the
  seed's ``feature-stats/`` and deletes the frames. The decision, stated before these arms ran: the
  rule becomes the default of the demo and of the next full run if, on the validation family,
  ``more-ood`` against ``more`` is *hurts* for no sensor and its mean difference over the three sensors
  is below zero; the test family is driven only after that, as its confirmation.
* ``more-fine`` (added 2026-12-17): the 3x database and the median's labels, each guide with the `fine`
  preset (fast's layout with a stride-1 stem, 4x the pixels in every block, about 4x the training time):
  the imitation study found it takes rgb's own-family obstacles hit from 41% to 13%, and the ``expert``
  arm shows that perfect labels barely move the rgb guide, so the guide's capacity, not its labels, may be
  what its obstacles lack. Paired with ``more`` (``vs_preset``). The decision, stated before the arm ran:
  a sensor's guide takes `fine` in the next full run if ``more-fine`` against ``more`` is *helps* for that
  sensor on the validation family (within noise keeps `fast`, four times cheaper); the test family is
  driven only after that, as its confirmation.

* ``more-obstacles`` and ``more-expert-obstacles`` (added 2026-12-17, after ``more-fine`` drove within noise of
  ``more``: every guide's failures are obstacles, with the expert's labels too): the 3x database with the
  median's labels, and (a diagnostic) the expert's, each guide trained with the scenes whose own segmentation
  view shows an obstacle ahead entered ``OBSTACLE_REPEAT`` times an epoch (``fil.guide.obstacle_repeats``:
  the cloud's own capture, no labels). Paired with ``more`` (``vs_sampling``), and the expert's with the
  median's (``vs_median``). The decision, stated before the arms ran: the cloud's guides take the
  oversampling (the demo's, compose's and the next full run's) if ``more-obstacles`` against ``more`` is
  *hurts* for no sensor and its mean over the sensors is below zero; the test family confirms after.

* ``more-obstacles-rgb-fine`` (added 2026-12-17, after the table of every rule's labels showed that no rule
  gets the avoidance frames right and that every sensor's uploads alone err more there than the median):
  ``more-obstacles`` with the rgb robots retrained with the `fine` preset on their own recaptured frames,
  with the run's recipe (the imitation study: their own-family obstacles hit 13% against 41%), uploaded in
  place of the run's. Paired with ``more-obstacles`` (``vs_uploads``). The decision, stated before the arm
  ran: the next full run gives rgb's robots `fine` (``sensor_presets``) if ``more-obstacles-rgb-fine``
  against ``more-obstacles`` is *hurts* for no sensor and below zero on average; the test family confirms
  after. (The guides stay `fast`; the run would train rgb's guide with `fine` too, as its robots'.)

Every arm's labels are also scored against the expert on the very scenes the guide trains on (the study
collects its scenes labelled; the labels are only read for that score and for the ``expert`` arm).

    fil-experiment guides [--from reports/fil] [--size SIZE] --out reports/guides [--seeds 1,2,3,4]
                          [--split validation|test] [--arms paper,informative,...] [--smoke]
"""

from __future__ import annotations

import functools
import json
import multiprocessing
import shutil
import time
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import torch

from experiments.config import ExperimentConfig
from experiments.evaluation import EVAL_DIRS, EvalJob, run_eval
from experiments.kit import run_log
from experiments.pipeline import LABEL_BATCH, load_manifest, seed_dir

# a scene with an obstacle ahead enters a guide's epoch this often in the obstacle arms: the database's
# avoidance frames go from about 10% of the scenes to about 22% of the samples, a robot's own share (18%);
# set from that arithmetic on seed 1's scenes before any of these guides was driven, never tuned
OBSTACLE_REPEAT = 4


@dataclass(frozen=True)
class Arm:
    labels: str  # a fusion rule of the robots' uploads ("median": the paper's), or "expert" (diagnostic)
    scale: int  # the run's database (1), or that many times its scenes over as many times its tracks
    weather: str  # "all", or "informative": each sensor's guide only on the weathers it can see through
    diagnostic: bool = False  # not something the cloud can do
    preset: str | None = None  # the guide's preset; None: the run's (its robots' and guides' own)
    # times a scene with an obstacle ahead enters a training epoch (fil.guide.obstacle_repeats); None: the run's
    obstacles: int | None = None
    # (sensor, preset): that sensor's robots retrained with the preset on their own (recaptured) frames,
    # with the run's recipe, and uploaded instead of the run's; () the run's uploads
    uploads: tuple[tuple[str, str], ...] = ()

    @property
    def uploads_tag(self) -> str:
        return "".join(f"-{s}-{p}" for s, p in self.uploads)


ARMS: dict[str, Arm] = {
    "paper": Arm("median", 1, "all"),
    "informative": Arm("median", 1, "informative"),
    "more": Arm("median", 3, "all"),
    "more-informative": Arm("median", 3, "informative"),
    "expert": Arm("expert", 1, "all", diagnostic=True),
    "more6": Arm("median", 6, "all"),  # added after the first four seeds: does the database keep paying?
    # added 2026-12-17, after the ood study chose its rule on audit labels: do the better labels drive better?
    "ood": Arm("ood_error_weighted", 1, "all"),
    "more-ood": Arm("ood_error_weighted", 3, "all"),
    # added 2026-12-17, after the imitation study found rgb's stride-1 `fine` preset avoids obstacles its
    # `fast` one hits (own family 13% vs 41%): is the guide's capacity what its obstacles lack?
    "more-fine": Arm("median", 3, "all", preset="fine"),
    # added 2026-12-17, after more-fine: every guide's failures are obstacles (rgb 85%, depth 51%,
    # segmentation 42% hit; turns and straights about 0%), with the expert's labels too (95%, 51%, 49%)
    "more-obstacles": Arm("median", 3, "all", obstacles=OBSTACLE_REPEAT),
    "more-expert-obstacles": Arm("expert", 3, "all", diagnostic=True, obstacles=OBSTACLE_REPEAT),
    # added 2026-12-17, after the rules' table: no rule gets the obstacles right, the uploads do not know them;
    # do more competent rgb robots (fine: own-family obstacles hit 13% against 41%) make better labels?
    "more-obstacles-rgb-fine": Arm("median", 3, "all", obstacles=OBSTACLE_REPEAT, uploads=(("rgb", "fine"),)),
}


@dataclass(frozen=True)
class GuideStudyConfig:
    paper: ExperimentConfig  # the finished run's configuration
    size: str
    source: str  # the run's folder (its work/ manifests)
    seeds: tuple[int, ...]
    split: str = "validation"
    arms: tuple[str, ...] = tuple(ARMS)
    workers: int = 2

    def __post_init__(self) -> None:
        for a in self.arms:
            if a not in ARMS:
                raise ValueError(f"unknown arm {a!r}; valid: {', '.join(ARMS)}")
        if "paper" not in self.arms:
            raise ValueError("the arms must include 'paper', the baseline every other arm is paired with")
        if self.split not in EVAL_DIRS:
            raise ValueError(f"split must be one of {', '.join(EVAL_DIRS)}")
        if self.paper.frame_sizes():  # its arms relabel 64x64 scenes with uploads of other presets
            sizes = ", ".join(f"{sensor} {px}x{px}" for sensor, px in self.paper.frame_sizes())
            raise ValueError(
                f"the guides' study runs on 64x64 frames; the run's configuration gives {sizes} (not supported yet)"
            )

    def informative(self, sensor: str, weather: str) -> bool:
        """Whether ``sensor`` can see through ``weather``, by the weather check the run declared."""
        if weather == "normal":
            return True
        from experiments.config import WEATHER_CHECK_MAX_PCT  # noqa: PLC0415

        pct = {(s, w): p for s, w, p in self.paper.weather_check}.get((sensor, weather))
        return pct is None or pct <= WEATHER_CHECK_MAX_PCT


say = run_log("studies.guides")


def _retrained(cfg: ExperimentConfig, root: Path, seed: int, robots: list[dict], arm: Arm) -> dict[str, dict]:
    """The robots of ``arm.uploads``' sensors retrained with their preset, as the run's local step trains
    (``experiments.pipeline``: the robot's own frames, recaptured with the run's configuration, the run's
    epochs and seeds): by robot name, its file, reported validation error and feature statistics (JSON),
    kept in ``root/uploads-TAG/``; the recaptured frames are deleted."""
    from experiments.pipeline import robots_collect, train_general  # noqa: PLC0415 (a fresh worker process)
    from fil.runtime import policy_save  # noqa: PLC0415

    want = dict(arm.uploads)
    folder = root / f"uploads{arm.uploads_tag}"
    mine = [r for r in robots if r["sensor"] in want]
    todo = [r for r in mine if not all((folder / f"{r['name']}{x}").exists() for x in (".json", ".safetensors"))]
    if todo:
        frames = root / f"frames{arm.uploads_tag}"
        pcfg = replace(cfg, sensor_presets=arm.uploads)
        by_name = {
            s["name"]: s["robot"]
            for s in robots_collect(pcfg, frames, seed, lambda m: say(f"seed {seed}: {m}"), sensors=tuple(want))
        }
        folder.mkdir(parents=True, exist_ok=True)
        for r in todo:
            t = time.perf_counter()
            robot = by_name[r["name"]]
            model, res, _ = train_general(cfg, seed, r, robot, want[r["sensor"]], progress=False)
            policy_save(model, folder / f"{r['name']}.safetensors")
            try:
                stats = robot.feature_stats(model).to_json()
            except ValueError:  # every unit constant: its upload would carry none
                stats = None
            rec = {"preset": want[r["sensor"]], "val_mae": res.best_val_mae, "train_s": time.perf_counter() - t}
            (folder / f"{r['name']}.json").write_text(json.dumps(rec | {"history": res.to_dict(), "stats": stats}))
            say(f"seed {seed}: {r['name']} retrained with {rec['preset']}, val MAE {res.best_val_mae:.4f}")
        shutil.rmtree(frames)
    kept = {r["name"]: json.loads((folder / f"{r['name']}.json").read_text()) for r in mine}
    return {name: rec | {"path": str(folder / f"{name}.safetensors")} for name, rec in kept.items()}


def _with_uploads(cfg: ExperimentConfig, root: Path, seed: int, robots, arm: Arm, uploads, reported, stats):
    """The uploads and what the cloud knows of them, (reported errors, statistics callable), with
    ``arm.uploads``' robots retrained (``_retrained``) in place of the run's."""
    from fil.ood import FeatureStats  # noqa: PLC0415 (a fresh worker process)
    from fil.runtime import policy_load  # noqa: PLC0415

    new = _retrained(cfg, root, seed, robots, arm)
    ups = [policy_load(new[r["name"]]["path"]) if r["name"] in new else m for r, m in zip(robots, uploads, strict=True)]
    rep = [new[r["name"]]["val_mae"] if r["name"] in new else v for r, v in zip(robots, reported, strict=True)]

    def feats() -> list:
        old = stats()
        out = []
        for i, (r, m) in enumerate(zip(robots, ups, strict=True)):
            if r["name"] not in new:
                out.append(old[i])
            else:
                obj = new[r["name"]]["stats"]
                out.append(None if obj is None else FeatureStats.from_json(obj, m))
        return out

    return ups, (rep, feats)


def _database(cfg: ExperimentConfig, root: Path, seed: int, scale: int, collect_missing: bool = True):
    """The seed's cloud scenes (as the run's ``cloud_scenes`` plans them, ``scale`` times the scenes and
    tracks): (folders, weather of each folder), collected labelled where missing if ``collect_missing``."""
    from sim.collect import CollectConfig, collect  # noqa: PLC0415 (a fresh worker process)
    from sim.scenes import scene_plan  # noqa: PLC0415

    plan = scene_plan(
        cfg.scene_families,
        cfg.scene_frames * scale,
        cfg.scene_tracks * scale,
        cfg.scene_weather_share,
        first_seed=1000 + 10 * seed,
    )
    folders, weathers = [], []
    for spec in plan:
        name = f"{spec.family}-{spec.seed}" if spec.weather == "normal" else spec.name
        folder = root / ("scenes" if scale == 1 else f"scenes-x{scale}") / name
        if collect_missing and not (folder / "meta.json").exists():
            c = CollectConfig(spec.family, spec.seed, spec.frames, weather=spec.weather, severity=spec.severity)
            collect(c, folder, progress=False)
        folders.append(str(folder))
        weathers.append(spec.weather)
    return folders, weathers


def _feature_stats(cfg: ExperimentConfig, root: Path, seed: int, robots: list[dict], uploads) -> list:
    """Each robot's feature statistics as its upload carries them (``Robot.feature_stats``: the robot's
    layer, computed on its own frames; None where its features have none), kept in ``root/feature-stats``.
    Where missing, the robots' demonstrations are recaptured with the run's configuration into
    ``root/frames`` (the world is deterministic: the frames the policies were trained on) and deleted."""
    from experiments.pipeline import robots_collect  # noqa: PLC0415 (a fresh worker process)
    from fil.ood import FeatureStats  # noqa: PLC0415

    folder = root / "feature-stats"
    paths = [folder / f"{r['name']}.json" for r in robots]
    if not all(p.exists() for p in paths):
        frames = root / "frames"
        t = time.perf_counter()
        by_name = {s["name"]: s["robot"] for s in robots_collect(cfg, frames, seed, lambda m: say(f"seed {seed}: {m}"))}
        folder.mkdir(parents=True, exist_ok=True)
        for r, model, path in zip(robots, uploads, paths, strict=True):
            try:
                obj = by_name[r["name"]].feature_stats(model).to_json()
            except ValueError as e:  # every unit constant: this robot's upload would carry none
                say(f"seed {seed}: {r['name']} has no feature statistics ({e})")
                obj = None
            path.write_text(json.dumps(obj))
        shutil.rmtree(frames)
        say(f"seed {seed}: the robots' feature statistics from recaptured frames in {time.perf_counter() - t:.0f} s")
    objs = [json.loads(p.read_text()) for p in paths]
    return [None if o is None else FeatureStats.from_json(o, m) for o, m in zip(objs, uploads, strict=True)]


# a frame where the expert's steering departs from what keeping its lane would steer by more than this is
# an avoidance frame: the decisive moments of an obstacle, a minority of the scenes (10-17% here)
AVOID_MIN = 0.1


def _avoidance(folders: list[str], sensors: list[str], expert: np.ndarray, lab: np.ndarray) -> dict:
    """The labels' error on the avoidance frames and on the rest (``lane_steering``, recorded with every
    labelled frame): an average over all scenes hides how a rule does where driving is decided."""
    from fil.dataset import ShardDataset  # noqa: PLC0415 (a fresh worker process)

    lane = ShardDataset(folders, sensors).row_values("lane_steering").astype(np.float64)
    avoid = np.abs(expert - lane) > AVOID_MIN
    err = np.abs(lab - expert)
    return {
        "avoid_share": float(avoid.mean()),
        "mae_avoid": float(err[avoid].mean()) if avoid.any() else None,
        "mae_rest": float(err[~avoid].mean()) if (~avoid).any() else None,
    }


def _with_avoidance(path: Path, res: dict, folders: list[str], sensors: list[str]) -> dict:
    """A kept labels file made before the avoidance figures existed gains them where its scenes are at
    hand (never collected again for a diagnostic)."""
    if "mae_avoid" in res or not all((Path(f) / "meta.json").exists() for f in folders):
        return res
    from fil.dataset import ShardDataset  # noqa: PLC0415

    expert = ShardDataset(folders, sensors).all().labels().astype(np.float64)
    res |= _avoidance(folders, sensors, expert, np.asarray(res["labels"], dtype=np.float64))
    path.write_text(json.dumps(res))
    return res


def _labels(path: Path, arm: Arm, folders: list[str], weathers: list[str], uploads, known, sensors, ensure) -> dict:
    """The arm's labels of every scene (in dataset row order), with their error against the expert;
    ``known``: what the cloud knows of each upload, (its reported validation error, a callable giving its
    feature statistics); ``ensure()`` collects the scenes, called only when the labels must be made."""
    from fil.dataset import ShardDataset  # noqa: PLC0415 (a fresh worker process)
    from fil.fusion import SCORED_RULES, fusion_rule_get  # noqa: PLC0415
    from fil.fusion.context import FusionContext  # noqa: PLC0415
    from fil.fusion.label import model_outputs, model_outputs_scored  # noqa: PLC0415

    if path.exists():
        return _with_avoidance(path, json.loads(path.read_text()), folders, sensors)
    reported, stats = known
    feats = stats() if arm.labels in SCORED_RULES else None  # before the scenes: the frames go first
    ensure()
    t = time.perf_counter()
    ds = ShardDataset(folders, sensors)
    expert = ds.all().labels().astype(np.float64)
    ctx = FusionContext.of([m.sensor for m in uploads], reported)
    if arm.labels == "expert":
        lab = expert
    elif feats is not None:  # outputs and each model's score on each scene from the same pass
        parts = list(model_outputs_scored(uploads, ds.all().batches(LABEL_BATCH), feats))
        out = np.concatenate([o for o, _ in parts], axis=1)
        lab = fusion_rule_get(arm.labels)(out, ctx.with_scores(np.concatenate([s for _, s in parts], axis=1)))
    else:  # one inference pass of the robots' uploads, fused by the rule as the cloud does
        out = np.concatenate(list(model_outputs(uploads, ds.all().batches(LABEL_BATCH))), axis=1)
        lab = fusion_rule_get(arm.labels)(out, ctx)
    w = np.array(weathers)[ds.folder_of_row]
    err = np.abs(lab - expert)
    res = {
        "labels": lab.astype(np.float32).tolist(),
        "mae": float(err.mean()),
        "mae_by_weather": {x: float(err[w == x].mean()) for x in sorted(set(weathers))},
        **_avoidance(folders, sensors, expert, lab),
        "scenes": len(lab),
        "folder_rows": np.bincount(ds.folder_of_row, minlength=len(folders)).tolist(),
        "label_s": time.perf_counter() - t,
    }
    path.write_text(json.dumps(res))
    return res


def _rules_table(path: Path, folders: list[str], uploads, robots, known, sensors, ensure) -> dict:
    """Every fusion rule's labels of the database against the expert's, on all scenes, on the avoidance
    frames and the rest, and on the scenes the cloud's own segmentation shows an obstacle ahead of
    (``fil.guide.obstacle_repeats``); beside them each upload's own outputs, and the per-scene best upload
    (the most any choice among the uploads could reach: a bound, it reads the expert's labels). Kept in
    ``path``; the scenes are collected (``ensure()``) only when it is missing."""
    from fil.dataset import ShardDataset  # noqa: PLC0415 (a fresh worker process)
    from fil.fusion import FUSION_RULE_NAMES, fusion_rule_get  # noqa: PLC0415
    from fil.fusion.context import FusionContext  # noqa: PLC0415
    from fil.fusion.label import model_outputs_scored  # noqa: PLC0415
    from fil.guide import obstacle_repeats  # noqa: PLC0415

    if path.exists():
        return json.loads(path.read_text())
    reported, stats = known
    feats = stats()  # before the scenes: the robots' recaptured frames go first
    ensure()
    ds = ShardDataset(folders, sensors)
    parts = list(model_outputs_scored(uploads, ds.all().batches(LABEL_BATCH), feats))
    out = np.concatenate([o for o, _ in parts], axis=1)
    ctx = FusionContext.of([m.sensor for m in uploads], reported).with_scores(
        np.concatenate([sc for _, sc in parts], axis=1)
    )
    expert = ds.all().labels().astype(np.float64)
    lane = ds.row_values("lane_steering").astype(np.float64)
    where = {"avoid": np.abs(expert - lane) > AVOID_MIN, "obstacle_scenes": obstacle_repeats(folders, 2) > 1}
    where["rest"] = ~where["avoid"]

    def figures(lab: np.ndarray) -> dict:
        err = np.abs(lab - expert)
        return {"all": float(err.mean())} | {k: float(err[m].mean()) if m.any() else None for k, m in where.items()}

    res = {
        "scenes": len(expert),
        "shares": {k: float(m.mean()) for k, m in where.items()},
        "rules": {rule: figures(fusion_rule_get(rule)(out, ctx)) for rule in FUSION_RULE_NAMES},
        "uploads": {r["name"]: figures(out[i]) for i, r in enumerate(robots)},
        "best_upload_bound": figures(out[np.argmin(np.abs(out - expert), axis=0), np.arange(out.shape[1])]),
    }
    path.write_text(json.dumps(res, indent=1))
    return res


def _guide_done(path: Path, driven: Path) -> bool:
    """Whether a guide needs no training: its history is kept, and its file is at hand or its evaluation on
    the split is kept (guides' files are not kept in the repository; their histories and evaluations are)."""
    return path.with_suffix(".json").exists() and (path.exists() or driven.exists())


def _eval_path(root: Path, split: str, policy_id: str) -> Path:
    return root / EVAL_DIRS[split] / f"{policy_id.replace('/', '_')}.json"


def _guide(
    path: Path,
    folders: list[str],
    labels: np.ndarray | None,
    sensor: str,
    cfg: ExperimentConfig,
    seed: int,
    ensure,
    arm: Arm | None = None,
    driven: Path | None = None,
) -> dict:
    """A guide trained with the run's guide recipe, the arm's preset (the run's if None) and its obstacle
    repeats; reused when done (``_guide_done``, with ``driven`` its evaluation's file); ``ensure()``
    collects the scenes first."""
    from fil.guide import guide_train, obstacle_repeats  # noqa: PLC0415
    from fil.runtime import policy_save  # noqa: PLC0415
    from fil.train import TrainConfig  # noqa: PLC0415

    hist = path.with_suffix(".json")
    if not _guide_done(path, driven if driven is not None else path):
        if labels is None:
            raise ValueError(f"{path.name} must be trained but its labels were not made")
        ensure()
        t = time.perf_counter()
        gcfg = TrainConfig(
            epochs=cfg.guide_epochs, lr=cfg.lr, l2=cfg.l2, seed=seed, threads=1, patience=cfg.guide_epochs + 1
        )
        preset = (arm.preset if arm else None) or cfg.preset_of(sensor)
        extra, repeats = {}, None
        n = (arm.obstacles if arm else None) or cfg.guide_obstacle_repeat
        if n > 1:
            repeats = obstacle_repeats(folders, n)
            extra = {"obstacle_scenes": int((repeats > 1).sum()), "train_samples_repeated": int(repeats.sum())}
        model, res = guide_train(folders, labels, sensor, preset, gcfg, progress=False, repeats=repeats)
        path.parent.mkdir(parents=True, exist_ok=True)
        policy_save(model, path)
        took = time.perf_counter() - t
        hist.write_text(json.dumps({**res.to_dict(), "scenes": len(labels), "preset": preset, "train_s": took} | extra))
    return json.loads(hist.read_text())


def _labels_key(arm: Arm) -> str:
    """What an arm's labels depend on: the rule, the database and the uploads."""
    return f"{arm.labels}-x{arm.scale}{arm.uploads_tag}"


def _label_summary(root: Path, key: str, lab: dict | None = None) -> dict | None:
    """The figures of a seed's labels by one rule on one database, without the labels themselves: kept
    (``label-summary-KEY.json``) when ``lab`` is given, else read back, else taken from an earlier part's
    guide rows (made before this file existed); None where none is at hand."""
    path = root / f"label-summary-{key}.json"
    if lab is not None:
        summary = {k: v for k, v in lab.items() if k != "labels"}
        path.write_text(json.dumps(summary))
        return summary
    if path.exists():
        return json.loads(path.read_text())
    for split in EVAL_DIRS:
        f = root / f"guides-{split}.json"
        rows = json.loads(f.read_text())["guides"] if f.exists() else []
        mine = [g for g in rows if g["arm"] in ARMS and _labels_key(ARMS[g["arm"]]) == key]
        if mine:
            g = max(mine, key=lambda g: g["scenes"])
            return {
                "mae": g["label_mae"],
                "mae_by_weather": g["label_mae_by_weather"],
                "mae_avoid": g.get("label_mae_avoid"),
                "mae_rest": g.get("label_mae_rest"),
                "scenes": g["scenes"],
            }
    return None


def _all_weather_arm(scale: int) -> str:
    return next(
        n
        for n, a in ARMS.items()
        if (a.scale, a.weather, a.labels, a.preset, a.obstacles, a.uploads) == (scale, "all", "median", None, None, ())
    )


def rules_scale(gc: GuideStudyConfig) -> int:
    """The database every rule's labels are tabled on: ``more``'s (the one the full run adopted) where
    the study has that arm, else ``paper``'s."""
    return ARMS["more" if "more" in gc.arms else "paper"].scale


def study_seed(gc: GuideStudyConfig, work: Path, seed: int) -> list[dict]:
    """Every arm's guides for one seed, then their evaluations and the robots' own; returns the rows."""
    from fil.runtime import policy_load  # noqa: PLC0415 (a fresh worker process)

    torch.set_num_threads(1)
    cfg = gc.paper
    root = seed_dir(work, seed)
    man = load_manifest(seed_dir(Path(gc.source) / "work", seed))
    robots = man["robots"]
    local = {p["robot"]: p["path"] for p in man["policies"] if p["method"] == "local"}
    uploads = [policy_load(local[r["name"]], expected_sensor=r["sensor"]) for r in robots]  # as the cloud reads
    reported = [r["val_mae"] for r in robots]
    stats = functools.cache(functools.partial(_feature_stats, cfg, root, seed, robots, uploads))
    guides: list[dict] = []
    for name in gc.arms:
        arm = ARMS[name]
        scale = arm.scale
        # the scenes are collected only if labels or a guide must be made (a finished study reports again
        # without its scenes, labels or guides' files, none of which the repository keeps)
        folders, weathers = _database(cfg, root, seed, scale, collect_missing=False)
        ensure = functools.cache(functools.partial(_database, cfg, root, seed, scale))
        key = _labels_key(arm)
        plan = []
        for sensor in cfg.sensors:
            keep = [i for i, w in enumerate(weathers) if arm.weather == "all" or gc.informative(sensor, w)]
            # a sensor that sees through every weather has the all-weather arm's guide
            src = name if len(keep) < len(folders) or arm.weather == "all" else _all_weather_arm(scale)
            path = root / "guides" / f"{src}-{sensor}.safetensors"
            plan.append((sensor, keep, src, path, _eval_path(root, gc.split, f"guide-{name}/{sensor}")))
        done = all(_guide_done(path, driven) for *_, path, driven in plan)
        lab = _label_summary(root, key) if done else None
        labels = None
        if lab is None:
            ups, known = (
                (uploads, (reported, stats))
                if not arm.uploads
                else _with_uploads(cfg, root, seed, robots, arm, uploads, reported, stats)
            )
            path = root / f"labels-{key}.json"
            lab = _labels(path, arm, folders, weathers, ups, known, list(cfg.sensors), ensure)
            labels = np.asarray(lab["labels"], dtype=np.float32)
            _label_summary(root, key, lab)
        say(f"seed {seed}: {key} labels on {lab['scenes']} scenes, MAE against the expert {lab['mae']:.4f}")
        for sensor, keep, src, path, driven in plan:
            sub = None
            if labels is not None:
                starts = np.concatenate([[0], np.cumsum(lab["folder_rows"])])  # folder-major row order
                sub = labels[np.concatenate([np.arange(starts[i], starts[i + 1]) for i in keep])]
            h = _guide(path, [folders[i] for i in keep], sub, sensor, cfg, seed, ensure, arm, driven)
            say(f"seed {seed}: guide {name}/{sensor} on {h['scenes']} scenes, best val MAE {h['best_val_mae']:.4f}")
            guides.append(
                {
                    "arm": name,
                    "sensor": sensor,
                    "path": str(path),
                    "scenes": h["scenes"],
                    "same_as": src,
                    "preset": h.get("preset", arm.preset or cfg.preset_of(sensor)),
                    "best_val_mae": h["best_val_mae"],
                    "train_s": h.get("train_s"),
                    "label_mae": lab["mae"],
                    "label_mae_by_weather": lab["mae_by_weather"],
                    "label_mae_avoid": lab.get("mae_avoid"),
                    "label_mae_rest": lab.get("mae_rest"),
                }
            )
    # every rule's labels on the largest database the study's median arms train on
    scale = rules_scale(gc)
    folders, _ = _database(cfg, root, seed, scale, collect_missing=False)
    ensure = functools.cache(functools.partial(_database, cfg, root, seed, scale))
    path = root / f"rules-x{scale}.json"
    table = _rules_table(path, folders, uploads, robots, (reported, stats), list(cfg.sensors), ensure)
    avoid = ", ".join(f"{k} {v['avoid']:.4f}" for k, v in table["rules"].items() if v["avoid"] is not None)
    say(f"seed {seed}: the rules' labels on the x{scale} database, MAE on the avoidance frames: {avoid or 'none'}")
    rows = _drive(gc, root, man, robots, local, guides)
    (root / f"guides-{gc.split}.json").write_text(json.dumps({"seed": seed, "guides": guides}, indent=1))
    return rows


def _drive(gc: GuideStudyConfig, root: Path, man: dict, robots: list[dict], local: dict, guides: list[dict]):
    """The robots' own general policies and every guide on the split's family, normal weather, the same
    challenges (the run's evaluation tracks of the seed)."""
    cfg, seed = gc.paper, man["seed"]
    jobs = [
        (f"local/{r['name']}", "local", r["sensor"], r["name"], local[r["name"]])
        for r in robots
        if r["index"] < cfg.eval_robots
    ]
    jobs += [(f"guide-{g['arm']}/{g['sensor']}", f"guide-{g['arm']}", g["sensor"], None, g["path"]) for g in guides]
    family = cfg.eval_family(gc.split)
    rows = []
    for pid, method, sensor, robot, path in jobs:
        out = _eval_path(root, gc.split, pid)
        job = EvalJob(
            seed,
            pid,
            method,
            sensor,
            robot,
            path,
            "normal",
            0.0,
            family,
            tuple(man["eval_tracks"]),
            cfg.eval_track_length,
            cfg.eval_starts,
            str(out),
        )
        rows.append(run_eval(job))
    say(f"seed {seed}: driven in {family}: " + ", ".join(f"{r['policy_id']} {r['error_rate_pct']:.1f}%" for r in rows))
    return rows


def run_guide_study(gc: GuideStudyConfig, out: Path) -> dict:
    """Every seed in worker processes (finished steps are reused); returns the evaluation rows and guides."""
    work = Path(out) / "work"
    work.mkdir(parents=True, exist_ok=True)
    t0 = time.time()
    ctx = multiprocessing.get_context("spawn")
    rows: list[dict] = []
    with ProcessPoolExecutor(max_workers=gc.workers, mp_context=ctx) as pool:
        pending: dict[Future, int] = {pool.submit(study_seed, gc, work, s): s for s in gc.seeds}
        while pending:
            done, _ = wait(pending, return_when=FIRST_COMPLETED)
            for fut in done:
                seed = pending.pop(fut)
                try:
                    rows += fut.result()
                except BaseException:
                    for f in pending:
                        f.cancel()
                    raise
                say(f"seed {seed} done ({len(gc.seeds) - len(pending)} of {len(gc.seeds)})")
    guides = []
    for s in gc.seeds:
        guides += [
            {"seed": s, **g} for g in json.loads((seed_dir(work, s) / f"guides-{gc.split}.json").read_text())["guides"]
        ]
    wall = time.time() - t0
    parts_path = work / "parts.json"
    parts = json.loads(parts_path.read_text()) if parts_path.exists() else []
    parts.append(
        {
            "started": time.strftime("%Y-%m-%dT%H:%M:%S", time.localtime(t0)),
            "seeds": list(gc.seeds),
            "split": gc.split,
            "wall_s": wall,
        }
    )
    parts_path.write_text(json.dumps(parts, indent=1))
    scale = rules_scale(gc)
    return {
        "rows": sorted(rows, key=lambda r: (r["seed"], r["policy_id"])),
        "guides": guides,
        "rules": {s: json.loads((seed_dir(work, s) / f"rules-x{scale}.json").read_text()) for s in gc.seeds},
        "rules_scale": scale,
        "wall_s": wall,
        "parts": parts,
    }


def smoke_config(gc: GuideStudyConfig) -> GuideStudyConfig:
    """The smallest real form (CI): four arms (the ood one recaptures the robots' frames for their
    feature statistics; the last retrains rgb's robots with `fine` as its uploads)."""
    return replace(gc, arms=("paper", "informative", "ood", "more-obstacles-rgb-fine"))
