"""Labelling the cloud's scenes with the fused outputs of the private models (formulas 3-4).

Every scene was captured with all sensors at once. Each private model sees the view of its own sensor
(l_in = f_θi(scene_in)); the outputs of all models for a scene are fused by a rule (the median by
default). Several models of the same sensor type are allowed; each sensor's view is preprocessed once per
batch and shared by its models. Scenes stream in batches, so memory holds one batch of frames plus a
few floats per scene (the label and the spread between models), however many scenes there are.
"""

from __future__ import annotations

import functools
from collections.abc import Iterable, Iterator, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

import numpy as np
import torch

from fil.fusion import SCORED_RULES, fusion_rule_get
from fil.fusion.context import FusionContext
from fil.fusion.summary import label_summary
from fil.ood import FeatureStats, outputs_and_features
from fil.policy import PolicyNet, inference_copy
from fil.sensors import preprocess


@dataclass(frozen=True)
class FusionBatch:
    outputs: np.ndarray  # (models, scenes) steering of each model on its own sensor's view
    labels: np.ndarray  # (scenes,) fused
    spread: np.ndarray  # (scenes,) max - min over models
    std: np.ndarray  # (scenes,) standard deviation over models


@dataclass
class FusionResult:
    labels: np.ndarray
    spread: np.ndarray
    std: np.ndarray
    rule: str
    sensors: list[str]  # sensor of each model, in the order given
    model_mae_to_label: list[float]  # mean |model output - fused label| per model: who disagrees
    model_mean_output: list[float]
    stats: dict[str, float] = field(default_factory=dict)

    @property
    def scenes(self) -> int:
        return len(self.labels)


def fusion_label_batches(
    models: Sequence[PolicyNet],
    scene_batches: Iterable[dict[str, np.ndarray]],
    rule: str = "median",
    val_mae: Sequence[float | None] | None = None,
    stats: Sequence[FeatureStats | None] | None = None,
) -> Iterator[FusionBatch]:
    """Fuse scene batch by scene batch; each batch is a dict of raw arrays keyed by sensor name.
    ``val_mae``: the validation error each model's upload reported; ``stats``: the feature statistics
    each upload carried (None where one sent none), scored on every scene for the rules that read them."""
    if not models:
        raise ValueError("fusion needs at least one private model")
    fuse = fusion_rule_get(rule)
    ctx = FusionContext.of([m.sensor for m in models], val_mae)
    ctx.check(len(models))
    scored = stats if rule in SCORED_RULES else None
    for outputs, scores in model_outputs_scored(models, scene_batches, scored):
        fb_ctx = ctx.with_scores(scores)
        yield FusionBatch(outputs, fuse(outputs, fb_ctx), outputs.max(0) - outputs.min(0), outputs.std(0))


def model_outputs(
    models: Sequence[PolicyNet],
    scene_batches: Iterable[dict[str, np.ndarray]],
    channels_last: bool = True,
    threads: int = 1,
) -> Iterator[np.ndarray]:
    """Per batch, the (models, scenes) steering of each model on its own sensor's view (float64).

    ``channels_last``: run eval-mode copies laid out channels-last (:func:`fil.policy.inference_copy`),
    about 2.5x the batched rate on CPU for the same outputs to float rounding; the models given are left
    as they are. False runs the models themselves (the benchmark's baseline).
    ``threads``: how many models run at once, each in its own thread (torch releases the GIL inside its
    kernels, so with one torch thread each two threads give about 1.97x; intra-op threads give 1.72x).
    Each sensor's view of a batch is preprocessed once and shared, read-only, by its models."""
    for outputs, _ in model_outputs_scored(models, scene_batches, None, channels_last, threads):
        yield outputs


def model_outputs_scored(
    models: Sequence[PolicyNet],
    scene_batches: Iterable[dict[str, np.ndarray]],
    stats: Sequence[FeatureStats | None] | None,
    channels_last: bool = True,
    threads: int = 1,
) -> Iterator[tuple[np.ndarray, np.ndarray | None]]:
    """As :func:`model_outputs`, with each model's out-of-distribution score on each scene
    (:mod:`fil.ood`) from the same forward pass: a (models, scenes) matrix, NaN for a model whose
    statistics are None; None for all when ``stats`` is None."""
    if threads < 1:
        raise ValueError(f"threads must be at least 1; got {threads}")
    if stats is not None and len(stats) != len(models):
        raise ValueError(f"{len(stats)} feature statistics for {len(models)} models")
    models = [inference_copy(m) for m in models] if channels_last else [m.eval() for m in models]
    layout = torch.channels_last if channels_last else torch.contiguous_format  # False: the benchmark's baseline
    slices = [list(range(k, len(models), threads)) for k in range(min(threads, len(models)))]  # sensors mixed
    pool = ThreadPoolExecutor(len(slices), thread_name_prefix="fil-label") if len(slices) > 1 else None
    try:
        for batch in scene_batches:
            missing = sorted({m.sensor for m in models} - batch.keys())
            if missing:
                raise ValueError(f"the scenes have no {', '.join(missing)} view for the models of that sensor")
            inputs: dict[tuple[str, int], torch.Tensor] = {}
            for m in models:
                key = (m.sensor, m.num_classes)
                if key not in inputs:
                    x = preprocess(m.sensor, batch[m.sensor], m.num_classes)
                    inputs[key] = x.contiguous(memory_format=layout)
            run = functools.partial(_run, models, inputs, stats)
            rows: list[tuple[np.ndarray, np.ndarray | None]] = [(np.zeros(0), None)] * len(models)
            for idx, outs in zip(slices, pool.map(run, slices) if pool else map(run, slices), strict=True):
                for i, o in zip(idx, outs, strict=True):
                    rows[i] = o
            outputs = np.stack([o for o, _ in rows]).astype(np.float64)
            if stats is None:
                yield outputs, None
            else:
                nan = np.full(outputs.shape[1], np.nan)
                yield outputs, np.stack([nan if sc is None else sc for _, sc in rows])
    finally:
        if pool is not None:
            pool.shutdown()


def _run(
    models: list[PolicyNet],
    inputs: dict[tuple[str, int], torch.Tensor],
    stats: Sequence[FeatureStats | None] | None,
    idx: list[int],
) -> list[tuple[np.ndarray, np.ndarray | None]]:
    """Models ``idx`` on their sensors' inputs (in the calling thread), with their scores if they have
    statistics."""
    out = []
    with torch.no_grad():  # per thread: autograd's mode is thread-local
        for i in idx:
            m, st = models[i], None if stats is None else stats[i]
            x = inputs[(m.sensor, m.num_classes)]
            if st is None:
                out.append((m(x).reshape(-1).numpy(), None))
            else:
                y, f = outputs_and_features(m, x, st.layer)
                out.append((y.reshape(-1).numpy(), st.score(f.double().numpy())))
    return out


def _cat(parts: list[np.ndarray]) -> np.ndarray:
    return np.concatenate(parts) if parts else np.zeros(0, np.float32)


def fusion_label(
    models: Sequence[PolicyNet],
    scene_batches: Iterable[dict[str, np.ndarray]],
    rule: str = "median",
    val_mae: Sequence[float | None] | None = None,
    stats: Sequence[FeatureStats | None] | None = None,
) -> FusionResult:
    """Labels for every scene, in the order the batches came, with the spread and per-model agreement."""
    labels, spread, std = [], [], []
    dev_sum = np.zeros(len(models))
    out_sum = np.zeros(len(models))
    for fb in fusion_label_batches(models, scene_batches, rule, val_mae, stats):
        labels.append(fb.labels.astype(np.float32))
        spread.append(fb.spread.astype(np.float32))
        std.append(fb.std.astype(np.float32))
        dev_sum += np.abs(fb.outputs - fb.labels).sum(axis=1)
        out_sum += fb.outputs.sum(axis=1)
    result = FusionResult(
        labels=_cat(labels),
        spread=_cat(spread),
        std=_cat(std),
        rule=rule,
        sensors=[m.sensor for m in models],
        model_mae_to_label=[],
        model_mean_output=[],
    )
    n = result.scenes
    if n:
        result.model_mae_to_label = (dev_sum / n).tolist()
        result.model_mean_output = (out_sum / n).tolist()
        summary = label_summary(result.labels, result.spread)
        result.stats = {
            f"{part}_{k}": v for part in ("label", "spread") for k, v in summary[part].items() if k != "histogram"
        }
    return result
