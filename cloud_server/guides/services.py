"""Guide services: training a round's guide for one sensor (formula 5) and storing it."""

from __future__ import annotations

import hashlib
import math
import time
from collections.abc import Callable

import numpy as np
import torch
from django.conf import settings
from django.db import IntegrityError, transaction
from safetensors.numpy import load_file

from cloud_server.federation.files import discard, write_whole
from cloud_server.federation.models import FusionRound
from cloud_server.federation.rounds import round_progress
from cloud_server.federation.selectors import round_dir, scene_folders
from cloud_server.guides.models import Guide
from fil.dataset import DatasetError, ShardDataset
from fil.guide import guide_train, obstacle_repeats
from fil.policy import PolicyNet
from fil.sources import DatasetSource
from fil.train import EpochRecord, TrainConfig, TrainResult, evaluate_errors
from fil.wire import policy_encode


def _finite(v: float) -> float | None:
    """JSON fields take no NaN (PostgreSQL refuses it): a validation error over no frames is None."""
    return float(v) if v is not None and math.isfinite(v) else None


def _obstacle_repeats(folders: list[str]) -> tuple[np.ndarray | None, dict]:
    """The scenes' repeats in a guide's epochs (FIL_GUIDE_OBSTACLE_REPEAT), and what the guide's metrics
    record of them; a database without segmentation captures trains every scene once, and says so."""
    n = settings.FIL_GUIDE_OBSTACLE_REPEAT
    if n == 1:
        return None, {"obstacle_repeat": 1}
    try:
        repeats = obstacle_repeats(folders, n)
    except DatasetError as e:  # scenes captured without segmentation: nothing to select obstacles by
        return None, {"obstacle_repeat": 1, "note": f"no obstacle sampling: {e}"}
    return repeats, {"obstacle_repeat": n, "obstacle_scenes": int((repeats > 1).sum()), "scenes": len(repeats)}


def guide_fit(
    folders: list[str],
    labels: np.ndarray,
    sensor: str,
    preset: str,
    cfg: TrainConfig,
    on_epoch: Callable[[EpochRecord], None] | None = None,
) -> tuple[PolicyNet, TrainResult, dict]:
    """One guide as the cloud trains it (formula 5): ``labels`` on the scenes of ``folders``, the obstacle
    scenes repeated (FIL_GUIDE_OBSTACLE_REPEAT), scored on the audit subset where there is one; returns the
    model, its training record and its metrics. A round's guides and the label oracle both come from here."""
    torch.set_num_threads(settings.FIL_TORCH_THREADS)
    t0 = time.perf_counter()
    repeats, sampling = _obstacle_repeats(folders)
    model, result = guide_train(
        folders, labels, sensor, preset, cfg, progress=False, on_epoch=on_epoch, repeats=repeats
    )
    metrics = {"val_mae_to_fused": _finite(result.best_val_mae), "best_epoch": result.best_epoch, "train_s": 0.0}
    metrics["sampling"] = sampling
    audit = scene_folders(audit=True)
    if audit:
        ds = ShardDataset(audit, [sensor])
        metrics["audit_mae"] = _finite(evaluate_errors(model, DatasetSource(ds.all(), sensor))[0])
    metrics["train_s"] = round(time.perf_counter() - t0, 3)
    return model, result, metrics


def guide_train_for_round(r: FusionRound, sensor: str) -> Guide:
    labels = load_file(str(round_dir(r.id) / "labels.safetensors"))["labels"].astype(np.float32)
    folders = r.stats.get("scene_folders") or scene_folders()
    cfg = TrainConfig(epochs=r.epochs, l2=r.l2, seed=r.id)

    def on_epoch(rec: EpochRecord) -> None:
        progress = {"epoch": rec.epoch, "of": r.epochs, "val_mae": _finite(rec.val_mae)}
        round_progress(r.id, **{f"guide_{sensor}": progress})

    preset = r.preset_of(sensor)
    model, result, metrics = guide_fit(folders, labels, sensor, preset, cfg, on_epoch)
    data = policy_encode(model)
    sha = hashlib.sha256(data).hexdigest()
    guide = Guide(
        round=r,
        sensor=sensor,
        preset=preset,
        num_classes=model.num_classes,
        sha256=sha,
        size=len(data),
        history=result.to_dict(),
        metrics=metrics,
    )
    guide.file.name = write_whole("guides", f"round{r.id}-{sensor}-{sha[:12]}.safetensors", data)
    try:
        with transaction.atomic():
            guide.save()
    except IntegrityError:  # a duplicate task finished first: keep its guide
        discard(guide.file.name)
        return Guide.objects.get(round=r, sensor=sensor)
    except BaseException:
        discard(guide.file.name)
        raise
    return guide
