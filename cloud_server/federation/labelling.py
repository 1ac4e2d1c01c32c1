"""The labelling step of a round: every private model on its own sensor's view of every cloud scene,
fused per scene by the round's rule (fil.fusion), streamed in batches so memory stays flat."""

from __future__ import annotations

import time
from collections import defaultdict

import numpy as np
import torch
from django.conf import settings
from safetensors.numpy import save_file

from cloud_server.federation.models import FusionRound, SceneCollection
from cloud_server.federation.rounds import round_dir, round_progress
from fil.dataset import ShardDataset
from fil.fusion.collapse import label_collapse
from fil.fusion.disagreement import HISTORY_ROUNDS, screen_verdicts
from fil.fusion.label import fusion_label_batches
from fil.fusion.screen import screen_models
from fil.runtime import policy_load

BATCH = 256


class NoUsableModels(ValueError):
    """The screening left no model to fuse (the round fails with the reasons)."""


AUDIT_SAMPLE = 500  # pairs of (fused, expert) label kept for the admin's scatter plot


def _histogram(values: np.ndarray, lo: float, hi: float, bins: int) -> dict:
    counts, edges = np.histogram(values, bins=bins, range=(lo, hi))
    return {"counts": counts.tolist(), "edges": [round(float(e), 4) for e in edges]}


def scene_folders(audit: bool = False) -> list[str]:
    return list(SceneCollection.objects.filter(audit=audit).order_by("name").values_list("folder", flat=True))


def round_label_scenes(r: FusionRound) -> dict:
    torch.set_num_threads(settings.FIL_TORCH_THREADS)
    t0 = time.perf_counter()
    uploads = list(r.uploads.select_related("robot").order_by("id"))
    models = [policy_load(u.file.path) for u in uploads]  # through the strict decoder again
    t_models = time.perf_counter() - t0
    folders = scene_folders()
    scenes = ShardDataset(folders, sorted({m.sensor for m in models}), require_labels=False)
    total = len(scenes)
    # one pass to screen every model (finite, in range, not constant); a broken one is left out with its
    # reason and the round goes on with the rest
    round_progress(r.id, stage="screening", fraction=0.0)
    verdicts = screen_models(models, scenes.all().batches(BATCH))
    all_uploads = list(uploads)
    excluded = [
        {"upload": u.id, "robot": u.robot.name, "sensor": u.sensor, "reason": v.reason, "screen": v.to_dict()}
        for u, v in zip(uploads, verdicts, strict=True)
        if not v.ok
    ]
    uploads = [u for u, v in zip(uploads, verdicts, strict=True) if v.ok]
    models = [m for m, v in zip(models, verdicts, strict=True) if v.ok]
    if not models:
        reasons = "; ".join(f"upload {e['upload']}: {e['reason']}" for e in excluded)
        raise NoUsableModels(f"every model of the round was left out by the screening ({reasons})")
    reported = reported_errors(uploads)
    lab, spr, dev, out_hist = _fuse(r, models, scenes, reported, total)
    # disagreement screening (fil.fusion.disagreement): each upload against the others, and its robot's record
    screen = None
    if settings.FIL_FUSION_SCREEN != "off":
        screen = _screen(r, uploads, dev / total)
        drop = {e["upload"] for e in screen["uploads"] if e["flagged"]} if screen["mode"] == "exclude" else set()
        if drop and len(drop) < len(uploads):  # never exclude every model: fuse again without the flagged
            for e in screen["uploads"]:
                e["excluded"] = e["upload"] in drop
            excluded += [
                {"upload": e["upload"], "robot": e["robot"], "sensor": e["sensor"],
                 "reason": f"the disagreement screening flagged it: {e['reason']}", "screen": None}
                for e in screen["uploads"] if e["excluded"]
            ]  # fmt: skip
            keep = [i for i, u in enumerate(uploads) if u.id not in drop]
            uploads, models = [uploads[i] for i in keep], [models[i] for i in keep]
            reported = [reported[i] for i in keep]
            lab, spr, dev, out_hist = _fuse(r, models, scenes, reported, total)
        elif drop:
            screen["note"] = "every upload was flagged: none excluded"
    t_fusion = time.perf_counter() - t0 - t_models
    out = round_dir(r.id)
    out.mkdir(parents=True, exist_ok=True)
    save_file({"labels": lab, "spread": spr}, str(out / "labels.safetensors"), metadata={"rule": r.rule})

    per_model = [
        {
            "upload": u.id,
            "robot": u.robot.name,
            "sensor": u.sensor,
            "mae_to_label": round(float(dev[i] / total), 5),
            "reported_val_mae": reported[i],
        }
        for i, u in enumerate(uploads)
    ]
    by_sensor: dict[str, list[float]] = defaultdict(list)
    for row in per_model:
        by_sensor[row["sensor"]].append(row["mae_to_label"])
    model_std = {u.id: v.std for u, v in zip(all_uploads, verdicts, strict=True)}
    edges = np.linspace(-1.0, 1.0, 22)
    stats = {
        "scenes": total,
        "scene_folders": folders,
        "participants": len(models),
        "excluded": excluded,
        "screen": screen,
        "label": {
            "mean": float(lab.mean()),
            "std": float(lab.std()),
            "abs_mean": float(np.abs(lab).mean()),
            "histogram": _histogram(lab, -1.0, 1.0, 21),
        },
        "spread": {
            "mean": float(spr.mean()),
            "p50": float(np.percentile(spr, 50)),
            "p95": float(np.percentile(spr, 95)),
            "max": float(spr.max()),
            "histogram": _histogram(spr, 0.0, 2.0, 20),
        },
        "models": per_model,
        "by_sensor": {
            s: {
                "models": len(v),
                "mean_mae_to_label": float(np.mean(v)),
                "output_histogram": {"counts": out_hist[s].tolist(), "edges": [round(float(e), 4) for e in edges]},
            }
            for s, v in by_sensor.items()
        },
    }
    stats["collapse"] = _collapse(float(lab.std()), [model_std[u.id] for u in uploads])
    t1 = time.perf_counter()
    audit = _audit(models, uploads, r.rule, reported)
    if audit:
        stats["audit"] = audit
    stats["timings"] = {"load_models_s": round(t_models, 3), "fusion_s": round(t_fusion, 3),
                        "audit_s": round(time.perf_counter() - t1, 3)}  # fmt: skip
    return stats


def _fuse(r: FusionRound, models, scenes: ShardDataset, reported: list[float | None], total: int):
    """One labelling pass: fused labels, spread, each model's summed |output - label|, output histograms."""
    sensors = sorted({m.sensor for m in models})
    labels, spread, dev = [], [], np.zeros(len(models))
    edges = np.linspace(-1.0, 1.0, 22)
    out_hist = {s: np.zeros(21, dtype=np.int64) for s in sensors}  # outputs of each sensor's models
    rows_of = {s: [i for i, m in enumerate(models) if m.sensor == s] for s in sensors}
    for fb in fusion_label_batches(models, scenes.all().batches(BATCH), r.rule, reported):
        labels.append(fb.labels.astype(np.float32))
        spread.append(fb.spread.astype(np.float32))
        dev += np.abs(fb.outputs - fb.labels).sum(axis=1)
        for s, rows in rows_of.items():
            out_hist[s] += np.histogram(fb.outputs[rows].ravel(), bins=edges)[0]
        done = sum(len(x) for x in labels)
        if len(labels) % 4 == 0 or done == total:
            round_progress(r.id, stage="labelling", fraction=round(0.5 * done / total, 4), scenes_labelled=done)
    return np.concatenate(labels), np.concatenate(spread), dev, out_hist


def _screen(r: FusionRound, uploads, disagreement: np.ndarray) -> dict:
    """Each upload's disagreement score this round and its robot's record over its earlier rounds."""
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
        settings.FIL_FUSION_SCREEN_Z,
        settings.FIL_FUSION_SCREEN_HISTORY_Z,
    )
    return {
        "mode": settings.FIL_FUSION_SCREEN,
        "z_max": settings.FIL_FUSION_SCREEN_Z,
        "history_z_max": settings.FIL_FUSION_SCREEN_HISTORY_Z,
        "uploads": [
            {"upload": u.id, "robot": u.robot.name, "sensor": u.sensor, "disagreement": round(float(d), 5),
             "score": round(v.score, 3), "history_mean": round(v.history_mean, 3), "rounds": v.rounds,
             "flagged": v.flagged, "excluded": False, "reason": v.reason}
            for u, d, v in zip(uploads, disagreement, verdicts, strict=True)
        ],
    }  # fmt: skip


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


def _audit(models, uploads, rule: str, reported: list[float | None]) -> dict | None:
    """Fused labels against the expert on the audit subset (never used for training)."""
    folders = scene_folders(audit=True)
    if not folders:
        return None
    ds = ShardDataset(folders, sorted({m.sensor for m in models}), require_labels=True)
    fused, expert, err = [], [], np.zeros(len(models))
    for fb, batch in _zip_batches(models, ds, rule, reported):
        fused.append(fb.labels)
        expert.append(batch)
        err += np.abs(fb.outputs - batch).sum(axis=1)
    f, e = np.concatenate(fused), np.concatenate(expert)
    step = max(1, len(f) // AUDIT_SAMPLE)
    return {
        "scenes": len(f),
        "fused_mae": float(np.abs(f - e).mean()),
        "model_mae": [
            {"upload": u.id, "robot": u.robot.name, "sensor": u.sensor, "mae": round(float(err[i] / len(f)), 5)}
            for i, u in enumerate(uploads)
        ],
        "sample": {"fused": f[::step].round(4).tolist(), "expert": e[::step].round(4).tolist()},
    }


def _zip_batches(models, ds: ShardDataset, rule: str, reported: list[float | None]):
    expert: list[np.ndarray] = []

    def batches():
        for b in ds.all().batches(BATCH):
            expert.append(b["steering"])
            yield b

    for fb in fusion_label_batches(models, batches(), rule, reported):
        yield fb, expert.pop(0)
