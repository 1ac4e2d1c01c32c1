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
    sensors = sorted({m.sensor for m in models})
    labels, spread, dev = [], [], np.zeros(len(models))
    edges = np.linspace(-1.0, 1.0, 22)
    out_hist = {s: np.zeros(21, dtype=np.int64) for s in sensors}  # outputs of each sensor's models
    rows_of = {s: [i for i, m in enumerate(models) if m.sensor == s] for s in sensors}
    reported = reported_errors(uploads)
    for fb in fusion_label_batches(models, scenes.all().batches(BATCH), r.rule, reported):
        labels.append(fb.labels.astype(np.float32))
        spread.append(fb.spread.astype(np.float32))
        dev += np.abs(fb.outputs - fb.labels).sum(axis=1)
        for s, rows in rows_of.items():
            out_hist[s] += np.histogram(fb.outputs[rows].ravel(), bins=edges)[0]
        done = sum(len(x) for x in labels)
        if len(labels) % 4 == 0 or done == total:
            round_progress(r.id, stage="labelling", fraction=round(0.5 * done / total, 4), scenes_labelled=done)
    t_fusion = time.perf_counter() - t0 - t_models
    lab = np.concatenate(labels)
    spr = np.concatenate(spread)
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
    stats = {
        "scenes": total,
        "scene_folders": folders,
        "participants": len(models),
        "excluded": excluded,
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
    stats["collapse"] = _collapse(float(lab.std()), [v.std for v in verdicts if v.ok])
    t1 = time.perf_counter()
    audit = _audit(models, uploads, r.rule, reported)
    if audit:
        stats["audit"] = audit
    stats["timings"] = {"load_models_s": round(t_models, 3), "fusion_s": round(t_fusion, 3),
                        "audit_s": round(time.perf_counter() - t1, 3)}  # fmt: skip
    return stats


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
