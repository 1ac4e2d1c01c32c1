"""Which teacher knows which scene (``fil-experiment teachers``): per-scene weights for the fusion (issue 35,
item 6), measured on a test-bed run's seeds (validation: the cloud's own scenes, never a test draw).

The median's labels are wrong where it matters: on the scenes with an obstacle ahead, most of the six
teachers come from homes that never showed that kind of obstacle, and the median follows them. A
per-scene weight that tells each teacher's home from the cloud's database could give those scenes to the
teachers that know them. The anchor is FedGO (Jang et al., ICML 2025): each client trains a discriminator
between its own data and the server's unlabelled set and sends only its parameters; ``D/(1-D)`` estimates
how much more likely a scene is under the client's data than under the server's, and those ratios,
normalised over the clients, weight the ensemble per scene.

Here, for each seed of the run (its robots' general policies, their own frames and the cloud's scenes,
recaptured with the run's configuration where the run did not keep them; the world is deterministic):

- every teacher's steering on every cloud scene and its error against the expert by scene kind
  (obstacle ahead, turn, straight; and the obstacle's class: vehicle, pedestrian, box or cone), and the
  best-teacher-per-scene bound (the expert picks: what no weighting can beat);
- each robot's discriminator, trained on its own frames against ``reference`` of the cloud's scenes, in
  two forms: ``disc``, a small CNN of its own on the sensor's frames (FedGO's form), and ``disc-head``, a
  logistic read-out of the robot's own policy's pooled features (frozen), which an upload could carry as
  the feature statistics are carried today;
- the fused labels' error by scene kind for the median, the mean, the trimmed mean, ``ood_weighted`` and
  the discriminator-weighted mean and median (weights ``softmax(power * logit)`` over the teachers, for
  each power), on the scenes the discriminators trained on and, apart, on the ones they never saw.

The expert's labels only measure; nothing here is a training input for a rule. Each seed's figures are
kept in ``OUT/work/seed-N.json`` and reused.
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from experiments.kit import run_log

BATCH = 256
KINDS = (
    "all",
    "obstacle",
    "vehicle",
    "pedestrian",
    "box-or-cone",
    "evade",
    "turn",
    "straight",
    "normal",
    "bad weather",
)
EVADE = 0.1  # an obstacle scene where the expert's steer differs from lane keeping by more than this


@dataclass(frozen=True)
class TeachersConfig:
    run: str = "reports/testbed-gate-4"
    size: str = "testbed"
    data: str | None = None  # a folder laid out as the run's work (seed-N/robots/NAME/data, seed-N/scenes)
    seeds: tuple[int, ...] = (1, 2)
    reference: int = 8000  # cloud scenes each robot's discriminator sees as the other class
    epochs: int = 4
    powers: tuple[float, ...] = (0.5, 1.0, 2.0)
    seed: int = 0
    guide_weathers: tuple[str, ...] | None = None  # with --drive: the weathers a guide's scenes may have (None: all)
    fleets: tuple[int, ...] = ()  # other seeds of the run whose robots also label each seed's scenes (more robots)


def _frames(cfg: TeachersConfig, seed: int, out: Path, log) -> tuple[Path, list[str]]:
    """(the folder with the seed's frames, the cloud's scene folders in the run's order), recaptured with
    the run's configuration where missing."""
    from experiments.config import config_for  # noqa: PLC0415
    from experiments.pipeline import cloud_scenes, robots_collect  # noqa: PLC0415

    root = Path(cfg.data) / f"seed-{seed}" if cfg.data else out / "work" / "frames" / f"seed-{seed}"
    run_cfg = config_for(cfg.size, seeds=(seed,))
    t = time.perf_counter()
    robots_collect(run_cfg, root, seed, lambda m: log(f"seed {seed}: {m}"))  # skips what is there
    scene_folders = cloud_scenes(run_cfg, root, seed)[0]
    log(f"seed {seed}: the robots' frames and the cloud's scenes ready in {time.perf_counter() - t:.0f} s")
    return root, scene_folders


def scene_classes(scene_folders: list[str]) -> dict[str, np.ndarray]:
    """Per scene, whether its segmentation shows each obstacle class in the lower half of the frame."""
    from fil.dataset import ShardDataset  # noqa: PLC0415

    ds = ShardDataset(scene_folders, ["segmentation"], require_labels=False)
    out = {c: np.zeros(len(ds), bool) for c in ("vehicle", "pedestrian", "obstacle")}
    ids = {c: ds.class_names.index(c) for c in out if c in ds.class_names}
    for b in ds.all().batches(1024):
        low = b["segmentation"][:, b["segmentation"].shape[1] // 2 :, :]
        for c, i in ids.items():
            out[c][b["index"]] = (low == i).reshape(len(low), -1).any(axis=1)
    return out


def _weather(folder: str | Path) -> str:
    return json.loads((Path(folder) / "meta.json").read_text())["config"]["weather"]


def kind_masks(scene_folders: list[str]) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    from experiments.pipeline import scene_kinds  # noqa: PLC0415
    from fil.dataset import ShardDataset  # noqa: PLC0415

    expert, masks = scene_kinds(scene_folders)
    lane = ShardDataset(scene_folders, ["segmentation"]).row_values("lane_steering").astype(np.float64)
    cls = scene_classes(scene_folders)
    ds = ShardDataset(scene_folders, ["segmentation"], require_labels=False)
    weather = [_weather(f) for f in ds.folders]
    bad = np.array([w != "normal" for w in weather])[ds.folder_of_row[ds.all().rows]]
    ob = masks["obstacle"]
    masks = {
        "all": masks["all"],
        "obstacle": ob,
        "vehicle": ob & cls["vehicle"],
        "pedestrian": ob & cls["pedestrian"],
        "box-or-cone": ob & cls["obstacle"],
        "evade": ob & (np.abs(expert - lane) > EVADE),
        "turn": masks["turn"],
        "straight": masks["straight"],
        "normal": ~bad,
        "bad weather": bad,
    }
    return expert, masks


def disc_build(channels: int, seed: int):
    """FedGO's discriminator in small: a CNN on one sensor's preprocessed frames, one logit (home vs cloud)."""
    import torch  # noqa: PLC0415
    from torch import nn  # noqa: PLC0415

    torch.manual_seed(seed)
    return nn.Sequential(
        nn.Conv2d(channels, 16, 5, stride=2, padding=2),
        nn.ReLU(),
        nn.Conv2d(16, 32, 3, stride=2, padding=1),
        nn.ReLU(),
        nn.Conv2d(32, 32, 3, stride=2, padding=1),
        nn.ReLU(),
        nn.AdaptiveAvgPool2d(4),
        nn.Flatten(),
        nn.Linear(512, 32),
        nn.ReLU(),
        nn.Linear(32, 1),
    )


def head_build(mu, sd, seed: int):
    """The read-out form: a logistic regression on a policy's pooled features, standardised."""
    import torch  # noqa: PLC0415
    from torch import nn  # noqa: PLC0415

    class Head(nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.register_buffer("mu", mu)
            self.register_buffer("sd", sd)
            self.lin = nn.Linear(len(mu), 1)

        def forward(self, x):
            return self.lin((x - self.mu) / self.sd)

    torch.manual_seed(seed)
    return Head()


def view_inputs(view, model, features: bool):
    """A view's frames in the model's sensor as the discriminator reads them: preprocessed frames, or
    (``features``) the policy's pooled features of them."""
    import torch  # noqa: PLC0415

    from fil.ood import outputs_and_features  # noqa: PLC0415
    from fil.sensors import preprocess  # noqa: PLC0415

    parts = []
    with torch.no_grad():
        for b in view.batches(BATCH):
            x = preprocess(model.sensor, b[model.sensor], model.num_classes)
            parts.append(outputs_and_features(model, x, "pooled")[1] if features else x)
    return torch.cat(parts)


def disc_fit(net, own, ref, epochs: int, lr: float, seed: int, log=None):
    """Own frames (1) against the reference (0), the two classes weighted equally; eval mode after."""
    import torch  # noqa: PLC0415
    from torch.nn import functional as F  # noqa: PLC0415

    x = torch.cat([own, ref])
    y = torch.cat([torch.ones(len(own)), torch.zeros(len(ref))])
    w = torch.cat([torch.full((len(own),), 0.5 / len(own)), torch.full((len(ref),), 0.5 / len(ref))]) * len(x)
    opt = torch.optim.Adam(net.parameters(), lr=lr, weight_decay=1e-4)
    g = torch.Generator().manual_seed(seed)
    for epoch in range(epochs):
        net.train()
        perm, total = torch.randperm(len(x), generator=g), 0.0
        for i in range(0, len(x), 128):
            idx = perm[i : i + 128]
            loss = (
                F.binary_cross_entropy_with_logits(net(x[idx]).squeeze(-1), y[idx], reduction="none") * w[idx]
            ).mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
            total += float(loss.detach()) * len(idx)
        if log:
            log(f"epoch {epoch + 1}/{epochs}: loss {total / len(x):.4f}")
    return net.eval()


def logits_of(net, inputs, batch: int = 1024) -> np.ndarray:
    import torch  # noqa: PLC0415

    with torch.no_grad():
        return np.concatenate([net(inputs[i : i + batch]).reshape(-1).numpy() for i in range(0, len(inputs), batch)])


def softmax_weights(logits: np.ndarray, power: float) -> np.ndarray:
    """(models, scenes) logits to per-scene weights over the models, ``softmax(power * logit)``: with the
    two classes balanced in training, ``exp(logit)`` estimates p_home(x) / p_cloud(x)."""
    z = power * logits
    z = z - z.max(axis=0, keepdims=True)
    w = np.exp(z)
    return w / w.sum(axis=0, keepdims=True)


def errors_by_kind(labels: np.ndarray, expert: np.ndarray, masks: dict[str, np.ndarray], among=None) -> dict:
    err = np.abs(np.asarray(labels, np.float64) - expert)
    out = {}
    for k in KINDS:
        m = masks[k] if among is None else masks[k] & among
        out[k] = {"scenes": int(m.sum()), "mae": float(err[m].mean()) if m.any() else None}
    return out


def logits_view(net, view, model, features: bool) -> np.ndarray:
    """The discriminator's logit on every row of a view, a batch at a time."""
    import torch  # noqa: PLC0415

    from fil.ood import outputs_and_features  # noqa: PLC0415
    from fil.sensors import preprocess  # noqa: PLC0415

    parts = []
    with torch.no_grad():
        for b in view.batches(BATCH):
            x = preprocess(model.sensor, b[model.sensor], model.num_classes)
            parts.append(net(outputs_and_features(model, x, "pooled")[1] if features else x).reshape(-1).numpy())
    return np.concatenate(parts)


@dataclass
class SeedData:
    """One seed's teachers and scenes: what every measurement of the seed reads."""

    seed: int
    robots: list[dict]
    models: list
    data: Path
    scene_folders: list[str]
    scenes: object  # fil.dataset.ShardDataset of the cloud's scenes in every sensor
    expert: np.ndarray
    masks: dict[str, np.ndarray]


def seed_data(cfg: TeachersConfig, seed: int, out: Path, log) -> SeedData:
    from fil.dataset import ShardDataset  # noqa: PLC0415
    from fil.runtime import policy_load  # noqa: PLC0415

    data, scene_folders = _frames(cfg, seed, out, log)
    run = Path(cfg.run) / "work" / f"seed-{seed}"
    robots = json.loads((run / "manifest.json").read_text())["robots"]
    models = [policy_load(run / "robots" / r["name"] / "models" / "general.safetensors") for r in robots]
    scenes = ShardDataset(scene_folders, sorted({m.sensor for m in models}), require_labels=False)
    expert, masks = kind_masks(scene_folders)
    return SeedData(seed, robots, models, data, scene_folders, scenes, expert, masks)


def teacher_outputs(sd: SeedData, log) -> tuple[np.ndarray, np.ndarray]:
    """(models, scenes) steering of every teacher and its ood score (fil.ood, from the feature statistics
    its upload would carry, computed on its own frames)."""
    from fil.dataset import ShardDataset  # noqa: PLC0415
    from fil.fusion.label import model_outputs_scored  # noqa: PLC0415
    from fil.ood import feature_stats_compute  # noqa: PLC0415

    t = time.perf_counter()
    stats = [
        feature_stats_compute(m, ShardDataset(_own_folders(sd.data, r["name"]), [m.sensor]), seed=sd.seed)
        for r, m in zip(sd.robots, sd.models, strict=True)
    ]
    outs, scores = [], []
    for o, sc in model_outputs_scored(sd.models, sd.scenes.all().batches(BATCH), stats):
        outs.append(o)
        scores.append(sc)
    log(f"seed {sd.seed}: {len(sd.models)} teachers on {len(sd.scenes)} scenes in {time.perf_counter() - t:.0f} s")
    return np.concatenate(outs, axis=1), np.concatenate(scores, axis=1)


def _median(values: np.ndarray) -> float | None:
    """The median of ``values``, or None for none (NumPy would warn and give NaN)."""
    return float(np.median(values)) if values.size else None


def discriminators(cfg: TeachersConfig, sd: SeedData, ref_rows: np.ndarray, log) -> tuple[dict, dict]:
    """Each robot's two discriminators (its own frames against the reference scenes): the (models, scenes)
    logits of each form, and what they say by scene kind."""
    import torch  # noqa: PLC0415

    from fil.dataset import DatasetView, ShardDataset  # noqa: PLC0415

    in_ref = np.zeros(len(sd.scenes), bool)
    in_ref[ref_rows] = True
    logits: dict[str, list[np.ndarray]] = {"disc": [], "disc-head": []}
    said: dict[str, dict] = {}
    for r, m in zip(sd.robots, sd.models, strict=True):
        own_view = ShardDataset(_own_folders(sd.data, r["name"]), [m.sensor]).all()
        ref_view = DatasetView(sd.scenes, ref_rows)
        for form in ("disc", "disc-head"):
            t = time.perf_counter()
            feats = form == "disc-head"
            own_x, ref_x = view_inputs(own_view, m, feats), view_inputs(ref_view, m, feats)
            if feats:
                both = torch.cat([own_x, ref_x])
                net = disc_fit(
                    head_build(both.mean(0), both.std(0) + 1e-6, cfg.seed), own_x, ref_x, 4 * cfg.epochs, 1e-2, cfg.seed
                )
            else:
                say = lambda msg, n=r["name"]: log(f"seed {sd.seed}: {n} disc {msg}")  # noqa: E731
                net = disc_fit(disc_build(own_x.shape[1], cfg.seed), own_x, ref_x, cfg.epochs, 1e-3, cfg.seed, say)
            own_logit = logits_of(net, own_x)
            del own_x, ref_x
            lg = logits_view(net, sd.scenes.all(), m, feats)
            logits[form].append(lg)
            said.setdefault(form, {})[r["name"]] = {
                "own_logit_median": _median(own_logit),
                "reference_logit_median": _median(lg[in_ref]),
                # None where every scene is a reference one (a small run) or no scene is of a kind
                "unseen_logit_median": _median(lg[~in_ref]),
                "by_kind_logit_median": {k: _median(lg[sd.masks[k]]) for k in KINDS if sd.masks[k].any()},
                "seconds": time.perf_counter() - t,
            }
            ob = _median(lg[sd.masks["obstacle"]])
            obstacle = "no obstacle scene" if ob is None else f"obstacle {ob:+.2f}"
            log(
                f"seed {sd.seed}: {r['name']} {form}: logit own {np.median(own_logit):+.2f}, cloud "
                f"{np.median(lg):+.2f} ({obstacle}) in {time.perf_counter() - t:.0f} s"
            )
    return {f: np.stack(v) for f, v in logits.items()}, said


def rule_labels(cfg: TeachersConfig, sd: SeedData, outputs, scores, logits: dict, fleets=None) -> dict[str, np.ndarray]:
    """Every rule's labels of the seed's scenes (and the best teacher per scene: a bound, the expert picks)."""
    from fil.fusion import fusion_rule_get  # noqa: PLC0415
    from fil.fusion.context import FusionContext  # noqa: PLC0415
    from fil.fusion.ood_weighted import weighted_median_columns  # noqa: PLC0415

    cols = np.arange(outputs.shape[1])
    rules = {"best-teacher (bound)": outputs[np.argmin(np.abs(outputs - sd.expert), axis=0), cols]}
    ctx = FusionContext.of([m.sensor for m in sd.models], [r.get("val_mae") for r in sd.robots]).with_scores(scores)
    for rule in ("median", "mean", "trimmed_mean", "sensor_median", "ood_weighted"):
        rules[rule] = fusion_rule_get(rule)(outputs, ctx)
    if fleets:  # the seed's teachers and the other seeds' fleets': more robots, with homes of their own
        both = np.concatenate([outputs, *fleets.values()])
        rules["median+fleets"] = np.median(both, axis=0)
        rules["trimmed_mean+fleets"] = fusion_rule_get("trimmed_mean")(both, None)
    for form, raw in logits.items():
        for scale, L in (("", raw), ("-z", standardised(raw))):
            for p in cfg.powers:
                w = softmax_weights(L, p)
                rules[f"{form}{scale}-mean:p{p:g}"] = (w * outputs).sum(axis=0)
                rules[f"{form}{scale}-median:p{p:g}"] = weighted_median_columns(outputs, w)
    return rules


def standardised(logits: np.ndarray) -> np.ndarray:
    """Each model's logits over the cloud's scenes in units of their own spread (median 0, interquartile
    range 1.349, a standard normal's): which of the cloud's scenes are most like *this* robot's home,
    whatever the scale its discriminator found. A discriminator that separates its home from every cloud
    scene by a wide margin (rgb, whose look alone tells a home) otherwise gives its robot no say anywhere."""
    med = np.median(logits, axis=1, keepdims=True)
    q75, q25 = np.percentile(logits, [75, 25], axis=1, keepdims=True)
    return (logits - med) / np.maximum((q75 - q25) / 1.349, 1e-6)


def fleet_outputs(cfg: TeachersConfig, sd: SeedData, out: Path, log) -> dict[int, np.ndarray]:
    """The general policies of the run's other seeds in ``cfg.fleets`` on this seed's scenes (kept in
    ``OUT/work/seed-N-fleet-M.npz``): each another fleet of six robots with homes of their own."""
    from fil.fusion.label import model_outputs  # noqa: PLC0415
    from fil.runtime import policy_load  # noqa: PLC0415

    res = {}
    for other in cfg.fleets:
        if other == sd.seed:
            continue
        path = out / "work" / f"seed-{sd.seed}-fleet-{other}.npz"
        if not path.exists():
            t = time.perf_counter()
            run = Path(cfg.run) / "work" / f"seed-{other}"
            robots = json.loads((run / "manifest.json").read_text())["robots"]
            models = [policy_load(run / "robots" / r["name"] / "models" / "general.safetensors") for r in robots]
            outs = np.concatenate(list(model_outputs(models, sd.scenes.all().batches(BATCH))), axis=1)
            np.savez(path, outputs=outs)
            log(f"seed {sd.seed}: seed {other}'s {len(models)} robots on its scenes in {time.perf_counter() - t:.0f} s")
        res[other] = np.load(path)["outputs"]
    return res


def score_rules(rules: dict[str, np.ndarray], sd: SeedData, in_ref: np.ndarray) -> dict:
    """Each rule's labels scored by kind: on every scene, on the discriminators' reference, on the rest."""
    return {
        name: {
            "all_scenes": errors_by_kind(lab, sd.expert, sd.masks),
            "reference": errors_by_kind(lab, sd.expert, sd.masks, in_ref),
            "unseen": errors_by_kind(lab, sd.expert, sd.masks, ~in_ref),
        }
        for name, lab in rules.items()
    }


def study_seed(cfg: TeachersConfig, seed: int, out: Path, log) -> dict:
    import torch  # noqa: PLC0415

    torch.set_num_threads(1)
    sd = seed_data(cfg, seed, out, log)
    outputs, scores = teacher_outputs(sd, log)
    rng = np.random.default_rng(cfg.seed + seed)
    ref_rows = np.sort(rng.choice(len(sd.scenes), size=min(cfg.reference, len(sd.scenes)), replace=False))
    in_ref = np.zeros(len(sd.scenes), bool)
    in_ref[ref_rows] = True
    logits, said = discriminators(cfg, sd, ref_rows, log)
    work = out / "work"
    np.savez(
        work / f"seed-{seed}-arrays.npz",
        outputs=outputs,
        scores=scores,
        expert=sd.expert,
        in_ref=in_ref,
        **{f"logits_{f}": v for f, v in logits.items()},
    )
    rules = rule_labels(cfg, sd, outputs, scores, logits, fleet_outputs(cfg, sd, out, log))
    return {
        "seed": seed,
        "robots": {r["name"]: r["family"] for r in sd.robots},
        "scene_folders": sd.scene_folders,
        "kinds": {k: int(sd.masks[k].sum()) for k in KINDS},
        "teachers": {
            r["name"]: errors_by_kind(o, sd.expert, sd.masks) for r, o in zip(sd.robots, outputs, strict=True)
        },
        "disc": said,
        "rules": score_rules(rules, sd, in_ref),
    }


def rescore(cfg: TeachersConfig, res: dict, out: Path, log) -> dict:
    """A finished seed's rules and teachers scored again from its kept arrays (the teachers' outputs, the
    scores and the logits; seconds): rules and kinds of scene added since it ran enter the report without
    training anything again."""
    seed = res["seed"]
    arrays = out / "work" / f"seed-{seed}-arrays.npz"
    if not arrays.exists():
        log(f"seed {seed}: reused as it was (no arrays to score rules again from)")
        return res
    sd = seed_data(cfg, seed, out, log)
    a = dict(np.load(arrays))
    logits = {f: a[f"logits_{f}"] for f in ("disc", "disc-head")}
    rules = rule_labels(cfg, sd, a["outputs"], a["scores"], logits, fleet_outputs(cfg, sd, out, log))
    in_ref = a["in_ref"]
    res["rules"] = score_rules(rules, sd, in_ref)
    res["teachers"] = {
        r["name"]: errors_by_kind(o, sd.expert, sd.masks) for r, o in zip(sd.robots, a["outputs"], strict=True)
    }
    res["kinds"] = {k: int(sd.masks[k].sum()) for k in KINDS}
    log(f"seed {seed}: reused, its {len(rules)} rules scored again")
    return res


def _own_folders(data: Path, name: str) -> list[str]:
    d = data / "robots" / name / "data"
    return sorted(str(p) for p in d.iterdir() if (p / "meta.json").exists())


def run_study(cfg: TeachersConfig, out: Path) -> dict:
    log = run_log("teachers")
    (out / "work").mkdir(parents=True, exist_ok=True)
    (out / "config.json").write_text(json.dumps(asdict(cfg), indent=1))
    seeds = {}
    for seed in cfg.seeds:
        path = out / "work" / f"seed-{seed}.json"
        if path.exists():
            seeds[seed] = rescore(cfg, json.loads(path.read_text()), out, log)
            path.write_text(json.dumps(seeds[seed], indent=1))
            continue
        seeds[seed] = study_seed(cfg, seed, out, log)
        path.write_text(json.dumps(seeds[seed], indent=1))
    return seeds


def guide_and_drive(cfg: TeachersConfig, sd: SeedData, rule: str, labels: np.ndarray, sensors, out: Path, log):
    """A guide per sensor trained on ``rule``'s labels exactly as the test bed trains the median's (the same
    scenes in the same order, the same obstacle repeats, epochs and seed), driven on the run's validation
    challenges in normal weather (the same worlds and starts as every policy of the run). Returns the
    evaluation rows; each guide and row is kept under ``OUT/work/seed-N/`` and reused."""
    import dataclasses  # noqa: PLC0415

    from experiments.config import config_for  # noqa: PLC0415
    from experiments.evaluation import eval_jobs, run_eval  # noqa: PLC0415
    from fil.guide import guide_train, obstacle_repeats  # noqa: PLC0415
    from fil.runtime import policy_save  # noqa: PLC0415
    from fil.train import TrainConfig  # noqa: PLC0415

    run_cfg = config_for(cfg.size, seeds=(sd.seed,))
    run = Path(cfg.run) / "work" / f"seed-{sd.seed}"
    manifest = json.loads((run / "manifest.json").read_text())
    jobs = {j.policy_id: j for j in eval_jobs(run_cfg, manifest, run, "validation") if j.weather == "normal"}
    folder = out / "work" / f"seed-{sd.seed}"
    folder.mkdir(parents=True, exist_ok=True)
    slug = rule.replace(":", "-").replace(" ", "")
    scene_folders = sd.scene_folders
    if cfg.guide_weathers:  # the same labels of fewer scenes: those of the folders in these weathers
        slug += "-in-" + "-".join(cfg.guide_weathers)
        keep = [i for i, f in enumerate(sd.scene_folders) if _weather(f) in cfg.guide_weathers]
        labels = labels[np.isin(sd.scenes.folder_of_row[sd.scenes.all().rows], keep)]
        scene_folders = [sd.scene_folders[i] for i in keep]
    rows = []
    for sensor in sensors:
        path = folder / f"guide-{slug}-{sensor}.safetensors"
        if not path.exists():
            t = time.perf_counter()
            e = run_cfg.guide_epochs
            gcfg = TrainConfig(epochs=e, lr=run_cfg.lr, l2=run_cfg.l2, seed=sd.seed, threads=1, patience=e + 1)
            n = run_cfg.guide_obstacle_repeat
            repeats = obstacle_repeats(scene_folders, n) if n > 1 else None
            model, _ = guide_train(
                scene_folders, labels, sensor, run_cfg.preset_of(sensor), gcfg, progress=False, repeats=repeats
            )
            policy_save(model, path)
            log(f"seed {sd.seed}: guide ({rule}) for {sensor} trained in {time.perf_counter() - t:.0f} s")
        base = jobs[f"guide-median/{sensor}"]
        job = dataclasses.replace(
            base,
            policy_id=f"guide-{slug}/{sensor}",
            method=f"guide-{slug}",
            path=str(path),
            out=str(folder / f"eval-guide-{slug}-{sensor}.json"),
        )
        rows.append(run_eval(job))
        log(f"seed {sd.seed}: guide ({rule}) for {sensor} fails {rows[-1]['error_rate_pct']:.1f}% of the challenges")
    return rows


def _mean(vals) -> float | None:
    vals = [v for v in vals if v is not None]
    return float(np.mean(vals)) if vals else None


def _f(v: float | None, digits: int = 3) -> str:
    return "-" if v is None else f"{v:.{digits}f}"


def rules_table(seeds: dict, part: str = "unseen") -> list[str]:
    """Markdown: each rule's label MAE by scene kind, mean over seeds (``part``: the scenes no
    discriminator trained on, or all of them)."""
    first = next(iter(seeds.values()))
    lines = ["| rule | " + " | ".join(KINDS) + " |", "|---" * (len(KINDS) + 1) + "|"]
    for rule in first["rules"]:
        cells = [_f(_mean(s["rules"][rule][part][k]["mae"] for s in seeds.values())) for k in KINDS]
        lines.append(f"| {rule} | " + " | ".join(cells) + " |")
    counts = [
        str(sum(s["rules"][next(iter(first["rules"]))][part][k]["scenes"] for s in seeds.values())) for k in KINDS
    ]
    lines.append("| *scenes (all seeds)* | " + " | ".join(counts) + " |")
    return lines


def teachers_table(seeds: dict) -> list[str]:
    lines = ["| seed | teacher | home | " + " | ".join(KINDS) + " |", "|---" * (len(KINDS) + 3) + "|"]
    for seed, s in seeds.items():
        for name, kinds in s["teachers"].items():
            cells = [_f(kinds[k]["mae"]) for k in KINDS]
            lines.append(f"| {seed} | {name} | {s['robots'][name]} | " + " | ".join(cells) + " |")
    return lines


def best_single_table(seeds: dict) -> list[str]:
    """Markdown: per seed and scene kind, the one teacher best there (the expert chooses, once per kind)
    against the median: what a weighting that hands a kind to the teacher that knows it could reach."""
    kinds = ("vehicle", "pedestrian", "box-or-cone", "evade", "turn", "straight")
    lines = ["| seed | " + " | ".join(kinds) + " |", "|---" * (len(kinds) + 1) + "|"]
    for seed, s in seeds.items():
        cells = []
        for k in kinds:
            name, t = min(s["teachers"].items(), key=lambda kv: kv[1][k]["mae"] if kv[1][k]["mae"] is not None else 9)
            med = s["rules"]["median"]["all_scenes"][k]["mae"]
            cells.append(f"{name} {_f(t[k]['mae'])} (median {_f(med)})")
        lines.append(f"| {seed} | " + " | ".join(cells) + " |")
    return lines


def _logit(value: float | None) -> str:
    return "-" if value is None else f"{value:+.2f}"


def disc_table(seeds: dict, form: str) -> list[str]:
    kinds = ("obstacle", "vehicle", "pedestrian", "box-or-cone", "turn", "straight")
    head = "| seed | robot | own frames | reference | unseen | " + " | ".join(kinds) + " |"
    lines = [head, "|---" * (len(kinds) + 5) + "|"]
    for seed, s in seeds.items():
        for name, d in s["disc"][form].items():
            by = d["by_kind_logit_median"]
            cells = [_logit(by.get(k)) for k in kinds]
            lines.append(
                f"| {seed} | {name} | {_logit(d['own_logit_median'])} | {_logit(d['reference_logit_median'])} | "
                f"{_logit(d['unseen_logit_median'])} | " + " | ".join(cells) + " |"
            )
    return lines


def drive_table(drives: dict) -> list[str]:
    """Markdown: per seed and sensor, the share of challenges failed (obstacles hit) by each policy."""
    lines = ["| seed | sensor | policy | failed | obstacles hit | turns missed |", "|---|---|---|---|---|---|"]
    for key, rows in drives.items():
        for r in rows:
            lines.append(
                f"| {key} | {r['sensor']} | {r['policy_id']} | {r['error_rate_pct']:.1f}% | "
                f"{r['hit_obstacle_pct']:.1f}% | {r['missed_turns_pct']:.1f}% |"
            )
    return lines


def run_drives(cfg: TeachersConfig, rules: tuple[str, ...], sensors: tuple[str, ...], out: Path) -> None:
    """Guides on each of ``rules``' labels (of the scenes in ``cfg.guide_weathers``, if given), trained and
    driven for each seed; each is kept under ``OUT/work/seed-N/`` with its evaluation."""
    log = run_log("teachers")
    for seed in cfg.seeds:
        arrays = out / "work" / f"seed-{seed}-arrays.npz"
        if not arrays.exists():
            raise ValueError(f"{arrays}: run the labels part first (without --drive)")
        sd = seed_data(cfg, seed, out, log)
        a = dict(np.load(arrays))
        logits = {f: a[f"logits_{f}"] for f in ("disc", "disc-head")}
        labels = rule_labels(cfg, sd, a["outputs"], a["scores"], logits, fleet_outputs(cfg, sd, out, log))
        for rule in rules:
            if rule not in labels:
                raise ValueError(f"no rule {rule!r}; the rules: {', '.join(labels)}")
            guide_and_drive(cfg, sd, rule, labels[rule].astype(np.float32), sensors, out, log)


def collect_drives(cfg: TeachersConfig, out: Path) -> dict | None:
    """Every guide this folder has driven, per seed, beside the run's own rows of the same challenges for
    its sensor (local, the median's guide, the label oracle): ``{"seed S": rows}``, or None if none."""
    drives: dict[str, list[dict]] = {}
    for seed in cfg.seeds:
        driven = [json.loads(p.read_text()) for p in sorted((out / "work" / f"seed-{seed}").glob("eval-guide-*.json"))]
        if not driven:
            continue
        run = Path(cfg.run) / "work" / f"seed-{seed}" / "evals-validation"
        rows = []
        for sensor in sorted({r["sensor"] for r in driven}):
            for method in ("local", "guide-median", "label-oracle"):
                for p in sorted(run.glob(f"{method}_{sensor}*-normal.json")):
                    rows.append(json.loads(p.read_text()))
        drives[f"seed {seed}"] = rows + driven
    return drives or None


def drive_comparisons(drives: dict) -> list[dict]:
    """Each driven rule's guide against the median's and against local, per sensor, paired on the same
    challenges over the seeds (experiments.paired: the hierarchical bootstrap, the paired t over seeds);
    the median's guide against local beside them."""
    from experiments.paired import compare  # noqa: PLC0415

    rows = [r for seed_rows in drives.values() for r in seed_rows]
    out = []
    for sensor in sorted({r["sensor"] for r in rows}):
        arms = sorted({r["method"] for r in rows if r["sensor"] == sensor and r["method"].startswith("guide-")})
        for arm in arms:
            for base in ("guide-median", "local", "label-oracle"):
                if arm != base:
                    out.append(compare(rows, arm, base, sensor, ("normal",), f"{arm} vs {base}"))
    return out


def comparisons_table(comps: list[dict]) -> list[str]:
    from experiments.paired import intervals_text  # noqa: PLC0415

    lines = ["| sensor | comparison | failed | difference, pp | bootstrap | paired t | discordant | verdict |"]
    lines.append("|---|---|---|---|---|---|---|---|")
    for c in comps:
        b, t = intervals_text(c)
        lines.append(
            f"| {c['sensor']} | {c['name']} | {c['arm_pct']:.1f}% vs {c['baseline_pct']:.1f}% | {c['diff_pp']:+.1f} | "
            f"{b} | {t} | {c['discordant'][0]} / {c['discordant'][1]} | {c['verdict']} |"
        )
    return lines


def _brief(drives: dict | None) -> dict | None:
    """The drives without their per-challenge outcomes (each guide's are in its own evaluation file, the
    run's policies' in the run's)."""
    if drives is None:
        return None
    return {k: [{f: v for f, v in r.items() if f != "outcomes"} for r in rows] for k, rows in drives.items()}


def write_report(cfg: TeachersConfig, seeds: dict, drives: dict | None, out: Path, command: str) -> Path:
    lines = [
        "# Which teacher knows which scene: per-scene weights for the fusion",
        "",
        f"`{command}`; the run `{cfg.run}` (size `{cfg.size}`), seeds {', '.join(map(str, cfg.seeds))}: the "
        "cloud's own scenes of validation seeds, scored against the expert (a measurement only). Each "
        f"robot's discriminators saw its own frames against {cfg.reference} of the cloud's scenes "
        f"(the CNN {cfg.epochs} epochs, the feature read-out {4 * cfg.epochs}).",
        "",
        "## The labels' error by scene kind, on the scenes no discriminator saw (MAE, mean over seeds)",
        "",
        *rules_table(seeds, "unseen"),
        "",
        "## The same on every scene",
        "",
        *rules_table(seeds, "all_scenes"),
        "",
        "## Each teacher alone",
        "",
        *teachers_table(seeds),
        "",
        "The best single teacher of each kind of scene (chosen by the expert, once per kind) against the median:",
        "",
        *best_single_table(seeds),
        "",
        "## What the discriminators say (median logit; above 0: more like the robot's home than the cloud)",
        "",
        "The CNN (`disc`):",
        "",
        *disc_table(seeds, "disc"),
        "",
        "The read-out of the policy's pooled features (`disc-head`):",
        "",
        *disc_table(seeds, "disc-head"),
        "",
    ]
    comps = drive_comparisons(drives) if drives else None
    if drives:
        lines += [
            "## Driven: guides on the chosen labels (validation draws, normal weather)",
            "",
            *drive_table(drives),
            "",
            "Paired on the same challenges (discordant: the arm failed alone / the baseline failed alone):",
            "",
            *comparisons_table(comps),
            "",
        ]
    path = out / "report.md"
    path.write_text("\n".join(lines))
    (out / "results.json").write_text(
        json.dumps({"config": asdict(cfg), "seeds": seeds, "drives": _brief(drives), "comparisons": comps}, indent=1)
    )
    return path
