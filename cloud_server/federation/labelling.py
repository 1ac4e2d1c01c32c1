"""The labelling step of a round: every private model on its own sensor's view of every cloud scene,
fused per scene by the round's rule (fil.fusion), streamed in batches so memory stays flat."""

from __future__ import annotations

import time
from collections import defaultdict

import numpy as np
import torch
from django.conf import settings

from cloud_server.federation.models import FusionRound
from cloud_server.federation.rounds import round_progress
from cloud_server.federation.selectors import round_dir, scene_folders
from fil.dataset import ShardDataset
from fil.fusion import SCORED_RULES, fusion_rule_get
from fil.fusion.collapse import label_collapse
from fil.fusion.context import FusionContext
from fil.fusion.disagreement import HISTORY_ROUNDS, MIN_SCORED, Agreement, screen_verdicts
from fil.fusion.label import model_outputs_scored
from fil.fusion.report import fusion_audit, label_summary
from fil.fusion.screen import OutputChecks
from fil.npfile import save_arrays
from fil.ood import FeatureStats, FeatureStatsError
from fil.runtime import policy_load

BATCH = 256


class NoUsableModels(ValueError):
    """The screening left no model to fuse (the round fails with the reasons)."""


def round_label_scenes(r: FusionRound) -> dict:
    torch.set_num_threads(settings.FIL_TORCH_THREADS)
    t0 = time.perf_counter()
    uploads = list(r.uploads.select_related("robot").order_by("id"))
    models = [policy_load(u.file.path) for u in uploads]  # through the strict decoder again
    t_models = time.perf_counter() - t0
    folders = scene_folders()
    scenes = ShardDataset(folders, sorted({m.sensor for m in models}), require_labels=False)
    # a model whose input size is not its sensor's in the scene database (captured before FIL_FRAME_SIZES
    # changed, say) cannot label it: it is left out with the sizes named, like a model the checks fail
    misfits, uploads, models, scenes = _size_misfits(uploads, models, scenes)
    total = len(scenes)
    out = round_dir(r.id)
    out.mkdir(parents=True, exist_ok=True)
    # ONE inference pass: every model on its own sensor's view of every scene, streamed in batches into an
    # output matrix on disk (4 bytes a model and scene); the checks, the fusion and the screening's second
    # fusion all read that matrix, so no model runs twice and memory holds one batch of frames
    matrix_path, scores_path = out / "outputs.f32", out / "scores.f32"
    stats_of = feature_stats_of(uploads, models) if r.rule in SCORED_RULES else None
    matrix, scores, verdicts = _outputs(r, models, scenes, (matrix_path, scores_path), total, stats_of)
    t_infer = time.perf_counter() - t0 - t_models
    try:
        # a model whose outputs cannot be fused (NaN, out of range, constant) is left out with its reason
        # and the round goes on with the rest
        all_uploads = list(uploads)
        excluded, rows = _checked(uploads, verdicts)
        excluded = misfits + excluded
        uploads, models = [uploads[i] for i in rows], [models[i] for i in rows]
        reported = reported_errors(uploads)
        lab, spr, dev, out_hist, agree = _fuse(r, matrix, rows, [m.sensor for m in models], reported, scores)
        # disagreement screening (fil.fusion.disagreement): each upload against the others, and its robot's record
        screen = None
        if settings.FIL_FUSION_SCREEN != "off":
            screen = _screen(r, uploads, dev / total, agree)
            drop = {e["upload"] for e in screen["uploads"] if e["flagged"]} if screen["mode"] == "exclude" else set()
            if drop and len(drop) < len(uploads):  # never exclude every model: fuse again without the flagged
                for e in screen["uploads"]:
                    e["excluded"] = e["upload"] in drop
                excluded += [
                    {
                        "upload": e["upload"],
                        "robot": e["robot"],
                        "sensor": e["sensor"],
                        "reason": f"the disagreement screening flagged it: {e['reason']}",
                        "screen": None,
                    }
                    for e in screen["uploads"]
                    if e["excluded"]
                ]
                keep = [i for i, u in enumerate(uploads) if u.id not in drop]
                uploads, models = [uploads[i] for i in keep], [models[i] for i in keep]
                reported, rows = [reported[i] for i in keep], [rows[i] for i in keep]
                lab, spr, dev, out_hist, agree = _fuse(r, matrix, rows, [m.sensor for m in models], reported, scores)
            elif drop:
                screen["note"] = "every upload was flagged: none excluded"
    finally:
        del matrix, scores
        matrix_path.unlink(missing_ok=True)
        scores_path.unlink(missing_ok=True)
    t_fusion = time.perf_counter() - t0 - t_models - t_infer
    save_arrays({"labels": lab, "spread": spr}, out / "labels.safetensors", metadata={"rule": r.rule})

    stats = {
        "scenes": total,
        "scene_folders": folders,
        "participants": len(models),
        "excluded": excluded,
        "screen": screen,
        **label_summary(lab, spr),
        **_per_model(uploads, dev / total, reported, out_hist),
    }
    model_std = {u.id: v.std for u, v in zip(all_uploads, verdicts, strict=True)}
    stats["collapse"] = _collapse(float(lab.std()), [model_std[u.id] for u in uploads])
    t1 = time.perf_counter()
    sent = None if stats_of is None else dict(zip([u.id for u in all_uploads], stats_of, strict=True))
    stats |= _audit_and_stats_count(models, uploads, r.rule, reported, sent)
    stats["timings"] = {
        "load_models_s": round(t_models, 3),
        "inference_s": round(t_infer, 3),
        "fusion_s": round(t_fusion, 3),
        "audit_s": round(time.perf_counter() - t1, 3),
        "model_scenes_per_s": round(len(all_uploads) * total / max(t_infer, 1e-9), 1),
    }
    return stats


def _size_misfits(uploads, models, scenes: ShardDataset) -> tuple[list[dict], list, list, ShardDataset]:
    """(the uploads whose preset does not take their sensor's scene frames, with the reason; the uploads
    and models kept; the scenes of their sensors). NoUsableModels where none is kept."""
    have = {s: scenes.frame_size_of(s) for s in scenes.keys}
    out, kept_u, kept_m = [], [], []
    for u, m in zip(uploads, models, strict=True):
        px = m.preset.image_size
        h, w = have[m.sensor]
        if (h, w) == (px, px):
            kept_u.append(u)
            kept_m.append(m)
            continue
        reason = (
            f"its preset {m.preset.name!r} takes {px}x{px} frames but the scene database's {m.sensor} frames are "
            f"{h}x{w} (recapture them with collect_scenes after changing FIL_FRAME_SIZES)"
        )
        out.append({"upload": u.id, "robot": u.robot.name, "sensor": u.sensor, "reason": reason, "screen": None})
    if out and not kept_m:
        reasons = "; ".join(f"upload {e['upload']}: {e['reason']}" for e in out)
        raise NoUsableModels(f"no model of the round takes the scene database's frames ({reasons})")
    if out:
        scenes = ShardDataset(scenes.folders, sorted({m.sensor for m in kept_m}), require_labels=False)
    return out, kept_u, kept_m, scenes


def _checked(uploads, verdicts) -> tuple[list[dict], list[int]]:
    """(the uploads the output checks leave out, with their reasons; the rows of those kept)."""
    excluded = [
        {"upload": u.id, "robot": u.robot.name, "sensor": u.sensor, "reason": v.reason, "screen": v.to_dict()}
        for u, v in zip(uploads, verdicts, strict=True)
        if not v.ok
    ]
    rows = [i for i, v in enumerate(verdicts) if v.ok]
    if not rows:
        reasons = "; ".join(f"upload {e['upload']}: {e['reason']}" for e in excluded)
        raise NoUsableModels(f"every model of the round was left out by the screening ({reasons})")
    return excluded, rows


def _per_model(uploads, mae_to_label: np.ndarray, reported: list[float | None], out_hist: dict) -> dict:
    """Each fused upload's disagreement with the labels, and per sensor its mean and its outputs' histogram."""
    models = [
        {
            "upload": u.id,
            "robot": u.robot.name,
            "sensor": u.sensor,
            "mae_to_label": round(float(mae_to_label[i]), 5),
            "reported_val_mae": reported[i],
        }
        for i, u in enumerate(uploads)
    ]
    by_sensor: dict[str, list[float]] = defaultdict(list)
    for row in models:
        by_sensor[row["sensor"]].append(row["mae_to_label"])
    edges = [round(float(e), 4) for e in np.linspace(-1.0, 1.0, 22)]
    return {
        "models": models,
        "by_sensor": {
            s: {
                "models": len(v),
                "mean_mae_to_label": float(np.mean(v)),
                "output_histogram": {"counts": out_hist[s].tolist(), "edges": edges},
            }
            for s, v in by_sensor.items()
        },
    }


def _outputs(r: FusionRound, models, scenes: ShardDataset, paths, total: int, stats) -> tuple:
    """The (models, scenes) output matrix, written batch by batch to ``paths[0]`` (float32), with
    ``stats`` (each upload's feature statistics, for a scored rule) each model's score of each scene to
    ``paths[1]`` (else None), and each model's verdict of the output checks (fil.fusion.screen), all
    from the same pass."""
    shape = (len(models), total)
    matrix = np.lib.format.open_memmap(paths[0], mode="w+", dtype=np.float32, shape=shape)
    scores = None if stats is None else np.lib.format.open_memmap(paths[1], mode="w+", dtype=np.float32, shape=shape)
    checks = OutputChecks(len(models))
    done = 0
    round_progress(r.id, stage="labelling", fraction=0.0)
    passes = model_outputs_scored(models, scenes.all().batches(BATCH), stats, threads=settings.FIL_LABEL_THREADS)
    for i, (outputs, sc) in enumerate(passes):
        checks.add(outputs)
        with np.errstate(over="ignore", invalid="ignore"):
            matrix[:, done : done + outputs.shape[1]] = outputs
            if scores is not None:
                scores[:, done : done + outputs.shape[1]] = sc
        done += outputs.shape[1]
        if i % 4 == 3 or done == total:
            round_progress(r.id, stage="labelling", fraction=round(0.5 * done / total, 4), scenes_labelled=done)
    return matrix, scores, checks.verdicts()


FUSE_CHUNK = 8192  # scenes per slice of the output matrix when fusing


def _fuse(r: FusionRound, matrix: np.ndarray, rows: list[int], sensors: list[str], reported, scores=None):
    """Fuse the matrix's ``rows`` (the models kept) slice by slice: labels, spread, each model's summed
    |output - label|, their correlations with the labels and with each other (an Agreement), output
    histograms per sensor. ``scores``: the
    models' scores of the scenes (a scored rule), sliced the same way."""
    fuse = fusion_rule_get(r.rule)
    ctx = FusionContext.of(sensors, reported)
    labels, spread, dev, agree = [], [], np.zeros(len(rows)), Agreement(len(rows))
    edges = np.linspace(-1.0, 1.0, 22)
    out_hist = {s: np.zeros(21, dtype=np.int64) for s in sorted(set(sensors))}  # outputs of each sensor's models
    rows_of = {s: [i for i, x in enumerate(sensors) if x == s] for s in out_hist}
    for a in range(0, matrix.shape[1], FUSE_CHUNK):
        outputs = np.asarray(matrix[rows, a : a + FUSE_CHUNK], dtype=np.float64)
        sc = None if scores is None else np.asarray(scores[rows, a : a + FUSE_CHUNK], dtype=np.float64)
        lab = fuse(outputs, ctx.with_scores(sc))
        labels.append(lab.astype(np.float32))
        spread.append((outputs.max(0) - outputs.min(0)).astype(np.float32))
        dev += np.abs(outputs - lab).sum(axis=1)
        agree.add(outputs, lab)
        for s, rs in rows_of.items():
            out_hist[s] += np.histogram(outputs[rs].ravel(), bins=edges)[0]
    return np.concatenate(labels), np.concatenate(spread), dev, out_hist, agree


def _screen(r: FusionRound, uploads, disagreement: np.ndarray, agree: Agreement) -> dict:
    """Each upload's disagreement score this round, its robot's record over its earlier rounds, its
    correlation with the fused labels, with how many of the other uploads it steers the opposite way, and
    how much its outputs vary (fil.fusion.disagreement)."""
    names = [u.robot.name for u in uploads]
    history: dict[str, list[float]] = {n: [] for n in names}
    earlier = FusionRound.objects.filter(id__lt=r.id, uploads__robot__name__in=names).distinct().order_by("-id")
    for past in earlier.only("id", "stats")[: 10 * HISTORY_ROUNDS]:
        for e in ((past.stats or {}).get("screen") or {}).get("uploads", []):
            if e["robot"] in history and len(history[e["robot"]]) < HISTORY_ROUNDS:
                history[e["robot"]].insert(0, e["score"])
    verdicts = screen_verdicts(
        disagreement.tolist(),
        [history[n] for n in names],
        settings.FIL_FUSION_SCREEN_Z or None,  # 0: off
        settings.FIL_FUSION_SCREEN_HISTORY_Z or None,  # 0: off
        correlation=agree.correlation().tolist(),
        corr_min=settings.FIL_FUSION_SCREEN_CORR,
        pair_correlation=agree.pair_correlation() if settings.FIL_FUSION_SCREEN_MAJORITY else None,
        spread=agree.spread().tolist(),
        spread_min_ratio=settings.FIL_FUSION_SCREEN_SPREAD,
    )
    return {
        "mode": settings.FIL_FUSION_SCREEN,
        "z_max": settings.FIL_FUSION_SCREEN_Z or None,
        "history_z_max": settings.FIL_FUSION_SCREEN_HISTORY_Z or None,
        "min_scored": MIN_SCORED,
        "corr_min": settings.FIL_FUSION_SCREEN_CORR,
        "majority": settings.FIL_FUSION_SCREEN_MAJORITY,
        "spread_min_ratio": settings.FIL_FUSION_SCREEN_SPREAD,
        "uploads": [
            {
                "upload": u.id,
                "robot": u.robot.name,
                "sensor": u.sensor,
                "disagreement": round(float(d), 5),
                "score": round(v.score, 3),
                "history_mean": round(v.history_mean, 3),
                "rounds": v.rounds,
                "correlation": None if v.correlation is None else round(v.correlation, 3),
                "opposed": v.opposed,  # [other uploads it correlates negatively with, others compared]
                "spread": None if v.spread is None else round(v.spread, 6),
                "flagged": v.flagged,
                "excluded": False,
                "reason": v.reason,
            }
            for u, d, v in zip(uploads, disagreement, verdicts, strict=True)
        ],
    }


def _collapse(label_std: float, model_stds: list[float]) -> dict:
    """Whether the round's labels collapsed (fil.fusion.collapse), with the figures and thresholds."""
    lo_label, lo_model = settings.FIL_DEGRADED_LABEL_STD, settings.FIL_DEGRADED_MODEL_STD
    reason = label_collapse(label_std, model_stds, lo_label, lo_model)
    return {
        "degraded": reason is not None,
        "reason": reason,
        "label_std": label_std,
        "label_std_min": lo_label,
        "near_constant_models": sum(1 for v in model_stds if not v >= lo_model),
        "model_std_min": lo_model,
        "model_std": [round(float(v), 6) for v in model_stds],
    }


def reported_errors(uploads) -> list[float | None]:
    """The validation error each upload reported (its ``val_mae`` metric), for the competence-aware rules."""
    out: list[float | None] = []
    for u in uploads:
        v = (u.metrics or {}).get("val_mae")
        out.append(float(v) if isinstance(v, int | float) and not isinstance(v, bool) and np.isfinite(v) else None)
    return out


def _audit_and_stats_count(models, uploads, rule: str, reported, sent: dict | None) -> dict:
    """The audit's figures, and for a scored rule (``sent``: every upload's checked statistics by id) how
    many uploads sent feature statistics."""
    out = {}
    audit = _audit(models, uploads, rule, reported, None if sent is None else [sent[u.id] for u in uploads])
    if sent is not None:
        out["feature_stats"] = {"sent": sum(s is not None for s in sent.values()), "of": len(sent)}
    if audit:
        out["audit"] = audit
    return out


def feature_stats_of(uploads, models) -> list[FeatureStats | None]:
    """Each upload's feature statistics (checked when it arrived; checked again against its model)."""
    out: list[FeatureStats | None] = []
    for u, m in zip(uploads, models, strict=True):
        try:
            out.append(None if not u.feature_stats else FeatureStats.from_json(u.feature_stats, m))
        except FeatureStatsError:
            out.append(None)
    return out


def _audit(models, uploads, rule: str, reported: list[float | None], stats=None) -> dict | None:
    """Fused labels against the expert on the audit subset (never used for training): fil.fusion.report,
    the experiment's audit too, with each model's error named by its upload."""
    folders = scene_folders(audit=True)
    if not folders:
        return None
    ds = ShardDataset(folders, sorted({m.sensor for m in models}), require_labels=True)
    a = fusion_audit(models, ds.all().batches(BATCH), rule, reported, stats=stats)
    a["model_mae"] = [
        {"upload": u.id, "robot": u.robot.name, "sensor": u.sensor, "mae": round(float(mae), 5)}
        for u, mae in zip(uploads, a["model_mae"], strict=True)
    ]
    return a
