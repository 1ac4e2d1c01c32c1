"""Fusion that knows what each robot has seen (``fil-experiment ood``): label quality of the ood rules.

From a paper run's robots (their general policies and their own demonstration frames) and its cloud
database (the expert-labelled audit scenes, which only measure), for every seed: each robot's feature
statistics (:mod:`fil.ood`) as its upload would carry them, computed on its own frames only; every
model's score on every audit scene; and the fused labels' error against the expert for the paper's
``median``, ``sensor_median``, ``error_weighted`` and ``ood_weighted`` at each feature layer and power.
By scene family and by weather, with the paired difference to the median per seed (a bootstrap over the
audit's tracks, the unit the scenes were collected in). And whether the scores know: per robot, its
median score on scenes of its home family in normal weather, of its home family in bad weather and of
other families, and the AUROC of the score for "not its home family" (normal weather).

Frames, per seed: from ``--data`` (a folder laid out as the run's work folder, ``seed-N/robots/NAME/data``
and ``seed-N/scenes``) where it has them, else from the run's own work folder if it kept them
(``fil-experiment paper --keep-data``), else recaptured with the run's configuration (the world is
deterministic: the same tracks, frames and labels) into ``OUT/work/frames`` and deleted after the seed.
Nothing here trains or drives; every seed's figures are kept in ``OUT/work`` and reused.

The protocol (stated before seeds 1-2 were recaptured): the rule and its settings are chosen on the seeds
``choose_on`` (the best fused MAE over all audit scenes among the scored rules); the other seeds only
confirm it, paired against the median.
"""

from __future__ import annotations

import json
import shutil
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

BATCH = 256


@dataclass(frozen=True)
class OodConfig:
    run: str = "reports/full"
    data: str | None = None  # default RUN/work
    seeds: tuple[int, ...] | None = None
    layers: tuple[str, ...] = ("penultimate", "pooled")
    powers: tuple[float, ...] = (0.5, 1.0, 2.0, 4.0)
    boot: int = 2000
    choose_on: tuple[int, ...] = (3, 4)
    keep_data: bool = False


def _has_frames(seed_dir: Path) -> bool:
    return (seed_dir / "scenes").is_dir() and any((seed_dir / "robots").glob("*/data/*/meta.json"))


def _frames_for(cfg: OodConfig, paper, seed: int, out: Path, log) -> tuple[Path, bool]:
    """(the folder holding this seed's robots' frames and scenes, whether this study recaptured it);
    ``paper``: the run's configuration, to recapture with."""
    for base in ([Path(cfg.data)] if cfg.data else []) + [Path(cfg.run) / "work"]:
        if _has_frames(base / f"seed-{seed}"):
            return base / f"seed-{seed}", False
    from experiments.pipeline import cloud_scenes, robots_collect  # noqa: PLC0415

    root = out / "work" / "frames" / f"seed-{seed}"
    t = time.perf_counter()
    robots_collect(paper, root, seed, lambda m: log(f"seed {seed}: {m}"))
    cloud_scenes(paper, root, seed)
    log(f"seed {seed}: recaptured the robots' frames and the cloud's scenes in {time.perf_counter() - t:.0f} s")
    return root, True


def _robots(seed_dir: Path, data_dir: Path) -> list[dict]:
    out = []
    for home in sorted((seed_dir / "robots").iterdir()):
        model = home / "models" / "general.safetensors"
        data = data_dir / "robots" / home.name / "data"
        if not model.exists() or not data.is_dir():
            continue
        hist = json.loads((home / "history" / "general.json").read_text())
        folders = sorted(p for p in data.iterdir() if (p / "meta.json").exists())
        family = json.loads((folders[0] / "meta.json").read_text())["config"]["family"]
        out.append(
            {
                "name": home.name,
                "model": str(model),
                "folders": [str(f) for f in folders],
                "family": family,
                "val_mae": hist.get("best_val_mae"),
            }
        )
    return out


def _audit_folders(data_dir: Path) -> list[tuple[str, str, str]]:
    rows = []
    for f in sorted((data_dir / "scenes").glob("audit-*")):
        meta = json.loads((f / "meta.json").read_text())["config"]
        rows.append((str(f), meta["family"], meta["weather"]))
    return rows


def _rules(layers, powers) -> list[tuple[str, str | None, float | None]]:
    rules: list[tuple[str, str | None, float | None]] = [("median", None, None)]
    rules += [("sensor_median", None, None), ("error_weighted", None, None)]
    rules += [(rule, layer, p) for rule in ("ood_weighted", "ood_error_weighted") for layer in layers for p in powers]
    return rules


def rule_key(rule: str, layer: str | None, power: float | None) -> str:
    return rule if layer is None else f"{rule}:{layer}:p{power:g}"


def _auroc(inside: np.ndarray, outside: np.ndarray) -> float | None:
    """P(score outside > score inside), ties half: how well the score tells other families from home."""
    if not len(inside) or not len(outside):
        return None
    allv = np.concatenate([inside, outside])
    ranks = np.argsort(np.argsort(allv, kind="stable"), kind="stable").astype(np.float64) + 1
    # average ranks of ties
    _, inv, counts = np.unique(allv, return_inverse=True, return_counts=True)
    sums = np.bincount(inv, weights=ranks)
    ranks = (sums / counts)[inv]
    r_out = ranks[len(inside) :].sum()
    n1, n0 = len(outside), len(inside)
    return float((r_out - n1 * (n1 + 1) / 2) / (n1 * n0))


def study_seed(cfg: OodConfig, seed: int, data: Path, log) -> dict:
    """Every figure of one seed (kept as JSON by the caller); ``data``: its frames."""
    import torch  # noqa: PLC0415

    from fil.dataset import ShardDataset  # noqa: PLC0415
    from fil.fusion import fusion_rule_get  # noqa: PLC0415
    from fil.fusion.context import FusionContext  # noqa: PLC0415
    from fil.fusion.label import model_outputs_scored  # noqa: PLC0415
    from fil.fusion.ood_weighted import fuse_ood_error_weighted, fuse_ood_weighted  # noqa: PLC0415
    from fil.runtime import policy_load  # noqa: PLC0415

    torch.set_num_threads(1)
    run = Path(cfg.run) / "work" / f"seed-{seed}"
    robots = _robots(run, data)
    if not robots:
        raise ValueError(f"{run}: no robot has both its general policy and its frames in {data}")
    audit = _audit_folders(data)
    if not audit:
        raise ValueError(f"{data / 'scenes'}: no audit scenes")
    models = [policy_load(r["model"]) for r in robots]
    stats = _robot_stats(cfg, robots, models, seed, log)
    sensors = sorted({m.sensor for m in models})
    ds = ShardDataset([a[0] for a in audit], sensors)
    rows = ds.all()
    folder_of = ds.folder_of_row[rows.rows]
    family = np.array([a[1] for a in audit])[folder_of]
    weather = np.array([a[2] for a in audit])[folder_of]
    expert = rows.labels().astype(np.float64)
    outputs, scores = None, {}
    for layer in cfg.layers:
        parts = list(model_outputs_scored(models, rows.batches(BATCH), stats[layer]))
        outputs = np.concatenate([o for o, _ in parts], axis=1)
        scores[layer] = np.concatenate([s for _, s in parts], axis=1)
    ctx = FusionContext.of([m.sensor for m in models], [r["val_mae"] for r in robots])
    fused = {}
    for rule, layer, power in _rules(cfg.layers, cfg.powers):
        key = rule_key(rule, layer, power)
        if layer is not None:
            fn = fuse_ood_weighted if rule == "ood_weighted" else fuse_ood_error_weighted
            fused[key] = fn(outputs, ctx.with_scores(scores[layer]), power=power)
        else:
            fused[key] = fusion_rule_get(rule)(outputs, ctx)
    err = {k: np.abs(v - expert) for k, v in fused.items()}
    model_err = np.abs(outputs - expert)
    groups = {"all": np.ones(len(expert), bool)}
    groups |= {f"family:{f}": family == f for f in sorted(set(family))}
    groups |= {"weather:normal": weather == "normal", "weather:bad": weather != "normal"}
    rng = np.random.default_rng([seed, 31337])
    res = {
        "seed": seed,
        "scenes": len(expert),
        "robots": [
            {k: r[k] for k in ("name", "family", "val_mae")} | {"sensor": m.sensor}
            for r, m in zip(robots, models, strict=True)
        ],
        "mae": {k: {g: float(e[mask].mean()) for g, mask in groups.items()} for k, e in err.items()},
        "model_mae": {
            r["name"]: {g: float(model_err[i, mask].mean()) for g, mask in groups.items()} for i, r in enumerate(robots)
        },
        "paired_vs_median": {
            k: _paired(e - err["median"], folder_of, groups, cfg.boot, rng) for k, e in err.items() if k != "median"
        },
        "scores": {layer: _score_figures(scores[layer], robots, family, weather) for layer in cfg.layers},
        "thresholds": {layer: [s and s.threshold for s in stats[layer]] for layer in cfg.layers},
    }
    return res


def _robot_stats(cfg: OodConfig, robots: list[dict], models: list, seed: int, log) -> dict:
    """Each robot's feature statistics at each layer, from its own frames only (as its upload carries)."""
    from fil.dataset import ShardDataset  # noqa: PLC0415
    from fil.ood import feature_stats_compute  # noqa: PLC0415

    t = time.perf_counter()
    stats = {}
    for layer in cfg.layers:
        stats[layer] = []
        for r, m in zip(robots, models, strict=True):
            ds = ShardDataset(r["folders"], [m.sensor])
            try:
                stats[layer].append(feature_stats_compute(m, ds, layer, seed=seed))
            except ValueError as e:  # every unit constant (dead ReLUs): this upload would carry none
                log(f"seed {seed}: {r['name']} has no {layer} statistics ({e})")
                stats[layer].append(None)
    took = time.perf_counter() - t
    log(f"seed {seed}: feature statistics of {len(models)} robots x {len(cfg.layers)} layers in {took:.0f} s")
    return stats


def _paired(diff: np.ndarray, clusters: np.ndarray, groups: dict, boot: int, rng) -> dict:
    """Mean per-scene difference of absolute errors (rule minus median) per group, with a 95% bootstrap
    interval that resamples the audit's tracks (folders) within the group."""
    out = {}
    for g, mask in groups.items():
        d, c = diff[mask], clusters[mask]
        ids = np.unique(c)
        sums = np.array([d[c == i].sum() for i in ids])
        counts = np.array([(c == i).sum() for i in ids])
        pick = rng.integers(0, len(ids), size=(boot, len(ids)))
        means = sums[pick].sum(axis=1) / counts[pick].sum(axis=1)
        lo, hi = np.quantile(means, [0.025, 0.975])
        out[g] = {"mean": float(d.mean()), "lo": float(lo), "hi": float(hi)}
    return out


SCORE_FIGURES = (
    "home_normal",
    "home_bad",
    "other_normal",
    "other_bad",
    "auroc_other_family",
    "auroc_bad_weather_home",
)


def _median(v: np.ndarray) -> float | None:
    return float(np.median(v)) if len(v) else None


def _score_figures(scores: np.ndarray, robots: list[dict], family: np.ndarray, weather: np.ndarray) -> dict:
    out = {}
    for i, r in enumerate(robots):
        s = scores[i]
        if not np.isfinite(s).all():  # no statistics
            out[r["name"]] = dict.fromkeys(SCORE_FIGURES)
            continue
        home, normal = family == r["family"], weather == "normal"
        out[r["name"]] = {
            "home_normal": _median(s[home & normal]),
            "home_bad": _median(s[home & ~normal]),
            "other_normal": _median(s[~home & normal]),
            "other_bad": _median(s[~home & ~normal]),
            "auroc_other_family": _auroc(s[home & normal], s[~home & normal]),
            "auroc_bad_weather_home": _auroc(s[home & normal], s[home & ~normal]),
        }
    return out


def run_ood(cfg: OodConfig, paper, out: Path, log=print) -> dict:
    """Every seed's figures (kept in ``out/work`` and reused); ``paper``: the run's configuration."""
    work = out / "work"
    work.mkdir(parents=True, exist_ok=True)
    seeds = cfg.seeds
    if seeds is None:
        seeds = tuple(sorted(int(p.name.split("-")[1]) for p in (Path(cfg.run) / "work").glob("seed-*")))
    per_seed = []
    for seed in seeds:
        path = work / f"seed-{seed}.json"
        if path.exists():
            log(f"seed {seed}: reused {path}")
            per_seed.append(json.loads(path.read_text()))
            continue
        t = time.perf_counter()
        data, recaptured = _frames_for(cfg, paper, seed, out, log)
        res = study_seed(cfg, seed, data, log)
        res["wall_s"] = round(time.perf_counter() - t, 1)
        res["frames"] = "recaptured" if recaptured else str(data)
        path.write_text(json.dumps(res, indent=1))
        if recaptured and not cfg.keep_data:
            shutil.rmtree(data, ignore_errors=True)
        log(f"seed {seed}: done in {res['wall_s']:.0f} s")
        per_seed.append(res)
    return {"config": asdict(cfg) | {"seeds": list(seeds)}, "seeds": per_seed}


def write_ood(res: dict, out: Path, command: str) -> Path:
    """report.md and mae.png from the per-seed figures."""
    out.mkdir(parents=True, exist_ok=True)
    (out / "results.json").write_text(json.dumps(res, indent=1))
    seeds = res["seeds"]
    keys = list(seeds[0]["mae"])
    groups = list(seeds[0]["mae"]["median"])
    heads = " | ".join(g.replace("family:", "").replace("weather:", "") for g in groups)
    md = [
        "# Fusion that knows what each robot has seen: label quality on the audit scenes "
        f"(seeds {res['config']['seeds']})",
        "",
        f"Command: `{command}`. Fused labels against the expert on the cloud database's audit scenes "
        f"({seeds[0]['scenes']} a seed, every family of the database, 40% in bad weather), which only measure. "
        "Feature statistics from each robot's own frames (normal weather, its home family). MAE of steering; "
        "Δ: rule minus median, mean over seeds of the per-scene difference, with each seed's 95% bootstrap "
        "interval over the audit's tracks.",
        "",
        f"| rule | {heads} | Δ all (seed by seed, in the title's order) |",
        "|---|" + "---|" * (len(groups) + 1),
    ]
    for k in keys:
        cells = [f"{np.mean([s['mae'][k][g] for s in seeds]):.4f}" for g in groups]
        if k == "median":
            delta = ""
        else:
            delta = "; ".join(
                f"{s['paired_vs_median'][k]['all']['mean']:+.4f} [{s['paired_vs_median'][k]['all']['lo']:+.4f}, "
                f"{s['paired_vs_median'][k]['all']['hi']:+.4f}]"
                for s in seeds
            )
        md.append(f"| {k} | " + " | ".join(cells) + f" | {delta} |")
    md += ["", "Each robot's own policy on the same scenes (MAE, mean over seeds):", ""]
    md += [f"| robot | {heads} |"]
    md += ["|---|" + "---|" * len(groups)]
    for name in seeds[0]["model_mae"]:
        cells = " | ".join(f"{np.mean([s['model_mae'][name][g] for s in seeds]):.4f}" for g in groups)
        md.append(f"| {name} | {cells} |")
    for layer in res["config"]["layers"]:
        md += [
            "",
            f"Scores at the `{layer}` layer (median score; 1 = the median of the robot's own held-out frames; "
            "AUROC: how well the score tells the scene's kind, mean over seeds):",
            "",
            "| robot | home, normal | home, bad weather | other families, normal | other, bad | "
            "AUROC other family | AUROC bad weather at home |",
            "|---|---|---|---|---|---|---|",
        ]
        for name in seeds[0]["scores"][layer]:
            v = [s["scores"][layer][name] for s in seeds]

            def m(key, v=v):
                xs = [x[key] for x in v if x[key] is not None]
                return f"{np.mean(xs):.2f}" if xs else "n/a"

            md.append(
                f"| {name} | {m('home_normal')} | {m('home_bad')} | {m('other_normal')} | {m('other_bad')} | "
                f"{m('auroc_other_family')} | {m('auroc_bad_weather_home')} |"
            )
    md += ["", *_choice(res)]
    _plot(res, out / "mae.png")
    md += ["", "![fused label error by scene family](mae.png)", ""]
    path = out / "report.md"
    path.write_text("\n".join(md) + "\n")
    return path


def choose(res: dict) -> tuple[str | None, list[int], list[int]]:
    """(the scored rule chosen on the ``choose_on`` seeds present, those seeds, the confirming seeds)."""
    pick = [s for s in res["seeds"] if s["seed"] in res["config"]["choose_on"]]
    rest = [s["seed"] for s in res["seeds"] if s["seed"] not in res["config"]["choose_on"]]
    if not pick:
        return None, [], rest
    scored = [k for k in pick[0]["mae"] if k.startswith("ood")]
    best = min(scored, key=lambda k: np.mean([s["mae"][k]["all"] for s in pick]))
    return best, [s["seed"] for s in pick], rest


def _choice(res: dict) -> list[str]:
    best, chose_on, rest = choose(res)
    if best is None:
        return [f"No seed of `choose_on` {res['config']['choose_on']} is here: nothing chosen."]
    by_seed = {s["seed"]: s for s in res["seeds"]}
    lines = [
        f"**Chosen on seeds {chose_on}** (lowest fused MAE over all audit scenes among the scored rules): "
        f"`{best}`, {np.mean([by_seed[x]['mae'][best]['all'] for x in chose_on]):.4f} against the median's "
        f"{np.mean([by_seed[x]['mae']['median']['all'] for x in chose_on]):.4f}.",
        "",
    ]
    if not rest:
        return [*lines, "No other seed confirms it yet."]
    lines += [f"**Confirmation on seeds {rest}** (not used for the choice), rule minus median:", ""]
    lines += ["| seed | scenes | median | chosen | Δ all [95% track bootstrap] | Δ normal | Δ bad weather |"]
    lines += ["|---|---|---|---|---|---|---|"]
    for x in rest:
        s, d = by_seed[x], by_seed[x]["paired_vs_median"][best]

        def iv(g, d=d):
            return f"{d[g]['mean']:+.4f} [{d[g]['lo']:+.4f}, {d[g]['hi']:+.4f}]"

        lines.append(
            f"| {x} | {s['scenes']} | {s['mae']['median']['all']:.4f} | {s['mae'][best]['all']:.4f} | {iv('all')} | "
            f"{iv('weather:normal')} | {iv('weather:bad')} |"
        )
    return lines


def _plot(res: dict, path: Path) -> None:
    import matplotlib  # noqa: PLC0415

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    seeds = res["seeds"]
    groups = [g for g in seeds[0]["mae"]["median"] if g != "all"]
    keys = ["median", "sensor_median", "error_weighted"]
    best, _, _ = choose(res)
    if best is not None:  # the chosen rule, and the scores' weights alone at its layer and power
        alone = "ood_weighted" + best[best.index(":") :]
        keys += [k for k in (alone, best) if k not in keys]
    fig, ax = plt.subplots(figsize=(10, 4.5))
    width = 0.8 / len(keys)
    for j, k in enumerate(keys):
        ys = [np.mean([s["mae"][k][g] for s in seeds]) for g in groups]
        ax.bar(np.arange(len(groups)) + j * width, ys, width, label=k)
    ax.set_xticks(np.arange(len(groups)) + 0.4 - width / 2)
    ax.set_xticklabels([g.split(":")[1] for g in groups])
    ax.set_ylabel("fused label MAE vs expert (audit)")
    ax.set_title(f"fused labels on the audit scenes, mean over seeds {res['config']['seeds']}", fontsize=10)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
