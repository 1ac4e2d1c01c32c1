"""The labelling step of a round: every private model on its own sensor's view of every cloud scene,
fused per scene by the round's rule (fil.fusion), streamed in batches so memory stays flat."""

from __future__ import annotations

import secrets
import time
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from django.conf import settings

from cloud_server.federation.models import FusionRound
from cloud_server.federation.rounds import round_progress
from cloud_server.federation.selectors import round_dir, scene_folders
from fil.dataset import DatasetView, ShardDataset
from fil.fusion import SCORED_RULES
from fil.fusion.collapse import label_collapse
from fil.fusion.disagreement import HISTORY_ROUNDS, MIN_SCORED
from fil.fusion.label import model_outputs_scored
from fil.fusion.report import fusion_audit, label_summary
from fil.fusion.screen import OutputChecks
from fil.fusion.strategy import NoUsableRows, RoundOutcome, ScreenLines, round_fuse
from fil.npfile import save_arrays
from fil.ood import FeatureStats, FeatureStatsError
from fil.runtime import policy_load

BATCH = 256


class NoUsableModels(ValueError):
    """The screening left no model to fuse (the round fails with the reasons)."""


@dataclass
class LabelInputs:
    """What a round labels with, the same for whichever task computes it: the uploads and models kept (in
    upload order), the scenes of their sensors, the uploads left out for their frame size, and each kept
    upload's feature statistics (a scored rule; else None)."""

    uploads: list
    models: list
    scenes: ShardDataset
    misfits: list[dict]
    folders: list[str]
    stats_of: list | None
    load_s: float

    @property
    def total(self) -> int:
        return len(self.scenes)


def label_inputs(r: FusionRound) -> LabelInputs:
    torch.set_num_threads(settings.FIL_TORCH_THREADS)
    t0 = time.perf_counter()
    uploads = list(r.uploads.select_related("robot").order_by("id"))
    models = [policy_load(u.file.path) for u in uploads]  # through the strict decoder again
    folders = scene_folders()
    scenes = ShardDataset(folders, sorted({m.sensor for m in models}), require_labels=False)
    # a model whose input size is not its sensor's in the scene database (captured before FIL_FRAME_SIZES
    # changed, say) cannot label it: it is left out with the sizes named, like a model the checks fail
    misfits, uploads, models, scenes = _size_misfits(uploads, models, scenes)
    stats_of = feature_stats_of(uploads, models) if r.rule in SCORED_RULES else None
    return LabelInputs(uploads, models, scenes, misfits, folders, stats_of, time.perf_counter() - t0)


def round_label_scenes(r: FusionRound, inp: LabelInputs | None = None) -> dict:
    """The labelling in one task: the inference pass and the fusion (what the chunks and their merge do
    between several tasks, byte for byte)."""
    inp = inp or label_inputs(r)
    t0 = time.perf_counter()
    out = round_dir(r.id)
    out.mkdir(parents=True, exist_ok=True)
    # ONE inference pass: every model on its own sensor's view of every scene, streamed in batches into an
    # output matrix on disk (4 bytes a model and scene); the checks, the fusion and the screening's second
    # fusion all read that matrix, so no model runs twice and memory holds one batch of frames
    paths = (out / "outputs.f32", out / "scores.f32")
    matrix, scores, verdicts = _outputs(r, inp.models, inp.scenes, paths, inp.total, inp.stats_of)
    timings = {"load_models_s": round(inp.load_s, 3), "inference_s": round(time.perf_counter() - t0, 3)}
    return _fuse_and_report(r, inp, matrix, scores, verdicts, paths, timings)


# ---- the labelling across workers: a plan, chunks of scenes x models, a merge -----------------------------
#
# A round with more scenes than FIL_LABEL_CHUNK_SCENES, or more uploads than FIL_LABEL_CHUNK_MODELS, is
# labelled in chunks: the plan (the label task) cuts the scenes into ranges of that many (a multiple of
# BATCH, so every chunk's batches are the one-task pass's batches and its outputs the same bits) and the
# models into groups of that many; each chunk task (any worker) loads only its group's models, runs them on
# its range and writes its own block file, so a chunk's memory does not grow with the fleet; the merge task,
# sent when the last chunk is done, assembles the blocks into the output matrix, runs the output checks
# over it in the one-task pass's batch order and fuses exactly as the one-task path does. Each file is
# written by one task only, so a shared volume needs no locking (several hosts included); a chunk sent twice
# writes the same bytes.


def models_per_chunk(models: int) -> int:
    """Models a chunk for a round of ``models`` uploads (FIL_LABEL_CHUNK_MODELS; every model where 0)."""
    group = int(settings.FIL_LABEL_CHUNK_MODELS)
    return models if group <= 0 else max(1, min(group, models))


def chunk_size(total: int, models: int = 0) -> int:
    """Scenes a chunk for a round of ``total`` scenes and ``models`` uploads (FIL_LABEL_CHUNK_SCENES rounded
    up to a multiple of BATCH); 0 where the round is one task (the setting 0, or no more scenes than one
    chunk and no more models than one group)."""
    size = int(settings.FIL_LABEL_CHUNK_SCENES)
    if size <= 0:
        return 0
    size = -(-size // BATCH) * BATCH
    return size if total > size or models_per_chunk(models) < models else 0


def chunk_cell(plan: dict, index: int) -> tuple[int, int, int, int]:
    """Chunk ``index``'s rows of the output matrix (its models, ``g0:g1`` of the plan's) and columns (its
    scenes, ``start:stop``): the chunks run range by range within a group, group after group. A plan made
    before model groups (no ``ranges``) is one group."""
    ranges = plan.get("ranges", plan["chunks"])
    group = plan.get("group", len(plan["models"]))
    g, k = divmod(index, ranges)
    start = k * plan["size"]
    return g * group, min(len(plan["models"]), (g + 1) * group), start, min(plan["total"], start + plan["size"])


def _block_paths(round_id: int, attempt: int, index: int) -> tuple[Path, Path]:
    out = round_dir(round_id)
    return out / f"block-{attempt}-{index}.f32", out / f"block-{attempt}-{index}.scores.f32"


def label_plan(r: FusionRound, inp: LabelInputs) -> dict | None:
    """The round's chunks (None: label in one task), for this attempt of its labelling; earlier attempts'
    blocks are removed."""
    size = chunk_size(inp.total, len(inp.models))
    if not size:
        return None
    out = round_dir(r.id)
    out.mkdir(parents=True, exist_ok=True)
    for old in out.glob("block-*.f32"):
        old.unlink(missing_ok=True)  # a late chunk of an earlier attempt keeps its open file; nothing reads it
    ranges, group = -(-inp.total // size), models_per_chunk(len(inp.models))
    groups = -(-len(inp.models) // group)
    return {
        "attempt": r.attempts,
        "size": size,
        "ranges": ranges,
        "group": group,
        "groups": groups,
        "chunks": ranges * groups,
        "total": inp.total,
        "models": [u.id for u in inp.uploads],
        "done": [],
        "seconds": {},
    }


def _check_plan(inp: LabelInputs, plan: dict) -> None:
    if inp.total != plan["total"] or [u.id for u in inp.uploads] != plan["models"]:
        raise ValueError(
            f"the round's inputs changed since its labelling was planned: {inp.total} scenes and uploads "
            f"{[u.id for u in inp.uploads]}, planned {plan['total']} and {plan['models']}"
        )


def chunk_inputs(r: FusionRound, plan: dict, ids: list[int]) -> LabelInputs:
    """What one chunk labels with: only its group's uploads (``ids``, in the plan's order) and models,
    through the strict decoder again, and the scenes of their sensors. The plan left out the misfits."""
    torch.set_num_threads(settings.FIL_TORCH_THREADS)
    t0 = time.perf_counter()
    by_id = {u.id: u for u in r.uploads.select_related("robot").filter(id__in=ids)}
    if set(by_id) != set(ids):
        gone = sorted(set(ids) - set(by_id))
        raise ValueError(f"the round's inputs changed since its labelling was planned: uploads {gone} are gone")
    uploads = [by_id[i] for i in ids]
    models = [policy_load(u.file.path) for u in uploads]
    folders = scene_folders()
    scenes = ShardDataset(folders, sorted({m.sensor for m in models}), require_labels=False)
    if len(scenes) != plan["total"]:
        raise ValueError(
            f"the round's inputs changed since its labelling was planned: {len(scenes)} scenes, planned {plan['total']}"
        )
    stats_of = feature_stats_of(uploads, models) if r.rule in SCORED_RULES else None
    return LabelInputs(uploads, models, scenes, [], folders, stats_of, time.perf_counter() - t0)


def round_label_chunk(r: FusionRound, plan: dict, index: int) -> float:
    """Chunk ``index`` of the plan: its group's models on its scenes, into the chunk's block files; the
    seconds (loading its models included)."""
    t0 = time.perf_counter()
    g0, g1, start, stop = chunk_cell(plan, index)
    inp = chunk_inputs(r, plan, plan["models"][g0:g1])
    shape = (g1 - g0, stop - start)
    paths = _block_paths(r.id, plan["attempt"], index)
    # temporary names of this task's own: a chunk sent again while its first message still ran (a restarted
    # worker's round_resume_unheld) writes beside it, and whichever finishes second replaces the same values
    token = secrets.token_hex(4)
    tmp = [p.with_name(f"{p.name}.{token}.part") for p in paths]
    block = np.lib.format.open_memmap(tmp[0], mode="w+", dtype=np.float32, shape=shape)
    scored = inp.stats_of is not None
    scores = np.lib.format.open_memmap(tmp[1], mode="w+", dtype=np.float32, shape=shape) if scored else None
    view = DatasetView(inp.scenes, np.arange(start, stop))
    done = 0
    passes = model_outputs_scored(inp.models, view.batches(BATCH), inp.stats_of, threads=settings.FIL_LABEL_THREADS)
    for outputs, sc in passes:
        with np.errstate(over="ignore", invalid="ignore"):
            block[:, done : done + outputs.shape[1]] = outputs
            if scores is not None:
                scores[:, done : done + outputs.shape[1]] = sc
        done += outputs.shape[1]
    for arr, part, final in ((block, tmp[0], paths[0]), (scores, tmp[1], paths[1])):
        if arr is not None:
            arr.flush()
            del arr
            part.replace(final)  # whole or absent: the merge never reads half a block
    return time.perf_counter() - t0


def chunks_by(plan: dict) -> dict[str, int]:
    """How many of the plan's chunks each worker host labelled (the holder's host, ``host#instance``)."""
    out: dict[str, int] = {}
    for holder in plan.get("by", {}).values():
        host = holder.split("#", 1)[0] or "unknown"
        out[host] = out.get(host, 0) + 1
    return dict(sorted(out.items()))


def round_label_merge(r: FusionRound, plan: dict) -> dict:
    """The chunks' blocks assembled into the output matrix, then the one-task path's checks and fusion."""
    inp = label_inputs(r)
    _check_plan(inp, plan)
    t0 = time.perf_counter()
    out = round_dir(r.id)
    paths = (out / f"outputs-{plan['attempt']}.f32", out / f"scores-{plan['attempt']}.f32")
    shape = (len(inp.models), inp.total)
    matrix = np.lib.format.open_memmap(paths[0], mode="w+", dtype=np.float32, shape=shape)
    scored = inp.stats_of is not None
    scores = np.lib.format.open_memmap(paths[1], mode="w+", dtype=np.float32, shape=shape) if scored else None
    blocks = []
    for i in range(plan["chunks"]):
        g0, g1, start, stop = chunk_cell(plan, i)
        block_path, score_path = _block_paths(r.id, plan["attempt"], i)
        block = np.load(block_path, mmap_mode="r")
        if block.shape != (g1 - g0, stop - start):
            raise ValueError(f"chunk {i}'s block is {block.shape}, planned {(g1 - g0, stop - start)}")
        matrix[g0:g1, start:stop] = block
        if scores is not None:
            scores[g0:g1, start:stop] = np.load(score_path, mmap_mode="r")
        blocks += [block_path, score_path]
    # the output checks in the one-task pass's order (its batches, as float64): the same sums, bit for bit
    checks = OutputChecks(len(inp.models))
    for b in range(0, inp.total, BATCH):
        checks.add(matrix[:, b : b + BATCH].astype(np.float64))
    seconds = plan.get("seconds", {})
    timings = {
        "load_models_s": round(inp.load_s, 3),
        "inference_s": round(sum(seconds.values()), 3),  # the chunks' own, summed over workers
        "chunks": plan["chunks"],
        "chunk_scenes": plan["size"],
        "chunk_models": plan.get("group", len(plan["models"])),
        "assemble_s": round(time.perf_counter() - t0, 3),  # the blocks into one matrix, and its output checks
        "chunks_by": chunks_by(plan),
    }
    try:
        return _fuse_and_report(r, inp, matrix, scores, checks.verdicts(), paths, timings)
    finally:
        for p in blocks:
            p.unlink(missing_ok=True)


def _fuse_and_report(r: FusionRound, inp: LabelInputs, matrix, scores, verdicts, paths, timings: dict) -> dict:
    """The round's procedure on its output matrix (which it removes), the fused labels saved, the stats."""
    t0 = time.perf_counter()
    uploads, models, total = inp.uploads, inp.models, inp.total
    out = round_dir(r.id)
    try:
        # the round's procedure (fil.fusion.strategy, the same the studies replay): a model whose outputs
        # cannot be fused (NaN, out of range, constant) is left out with its reason, the rest fused, the
        # disagreement screening run and, with exclude, the labels fused again without the flagged
        all_uploads = list(uploads)
        reported = reported_errors(uploads)
        try:
            outcome = round_fuse(
                matrix,
                [m.sensor for m in models],
                r.rule,
                screen_lines(),
                reported,
                history=_history(r, uploads),
                scores=scores,
                checks=verdicts,
            )
        except NoUsableRows:
            excluded = [_left_out(uploads[i], verdicts[i]) for i in range(len(uploads))]
            reasons = "; ".join(f"upload {e['upload']}: {e['reason']}" for e in excluded)
            raise NoUsableModels(f"every model of the round was left out by the screening ({reasons})") from None
        screen = _screen(uploads, outcome)
        excluded = inp.misfits + [
            _left_out(uploads[i], verdicts[i]) for i, why in outcome.left_out.items() if why == "checks"
        ]
        if screen is not None:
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
        fused = outcome.fused
        uploads, models = [uploads[i] for i in fused.rows], [models[i] for i in fused.rows]
        reported = [reported[i] for i in fused.rows]
        lab, spr = fused.labels.astype(np.float32), fused.spread.astype(np.float32)
        dis, out_hist = fused.disagreement, fused.out_hist
    finally:
        del matrix, scores
        for p in paths:
            p.unlink(missing_ok=True)
    t_fusion = time.perf_counter() - t0
    save_arrays({"labels": lab, "spread": spr}, out / "labels.safetensors", metadata={"rule": r.rule})

    stats = {
        "scenes": total,
        "scene_folders": inp.folders,
        "participants": len(models),
        "excluded": excluded,
        "screen": screen,
        **label_summary(lab, spr),
        **_per_model(uploads, dis, reported, out_hist),
    }
    model_std = {u.id: v.std for u, v in zip(all_uploads, verdicts, strict=True)}
    stats["collapse"] = _collapse(float(lab.std()), [model_std[u.id] for u in uploads])
    t1 = time.perf_counter()
    stats_of = inp.stats_of
    sent = None if stats_of is None else dict(zip([u.id for u in all_uploads], stats_of, strict=True))
    stats |= _audit_and_stats_count(models, uploads, r.rule, reported, sent)
    n_models = len(all_uploads)
    stats["timings"] = {
        **timings,
        "fusion_s": round(t_fusion, 3),
        "audit_s": round(time.perf_counter() - t1, 3),
        "model_scenes_per_s": round(n_models * total / max(timings["inference_s"], 1e-9), 1),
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


def _left_out(upload, verdict) -> dict:
    """An upload the output checks leave out, with its reason."""
    return {
        "upload": upload.id,
        "robot": upload.robot.name,
        "sensor": upload.sensor,
        "reason": verdict.reason,
        "screen": verdict.to_dict(),
    }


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


def screen_lines() -> ScreenLines:
    """The disagreement screening's mode and lines, from the settings (0: a line off)."""
    return ScreenLines(
        mode=settings.FIL_FUSION_SCREEN,
        z_max=settings.FIL_FUSION_SCREEN_Z or None,
        history_z_max=settings.FIL_FUSION_SCREEN_HISTORY_Z or None,
        corr_min=settings.FIL_FUSION_SCREEN_CORR,
        majority=settings.FIL_FUSION_SCREEN_MAJORITY,
        spread_min_ratio=settings.FIL_FUSION_SCREEN_SPREAD,
    )


def _history(r: FusionRound, uploads) -> list[list[float]]:
    """Each upload's robot's disagreement scores in its earlier rounds, oldest first (the record)."""
    names = [u.robot.name for u in uploads]
    history: dict[str, list[float]] = {n: [] for n in names}
    earlier = FusionRound.objects.filter(id__lt=r.id, uploads__robot__name__in=names).distinct().order_by("-id")
    for past in earlier.only("id", "stats")[: 10 * HISTORY_ROUNDS]:
        for e in ((past.stats or {}).get("screen") or {}).get("uploads", []):
            if e["robot"] in history and len(history[e["robot"]]) < HISTORY_ROUNDS:
                history[e["robot"]].insert(0, e["score"])
    return [history[n] for n in names]


def _screen(uploads, outcome: RoundOutcome) -> dict | None:
    """The screening's record for staff and the round's statistics: each judged upload's disagreement and
    score, its robot's record, its correlation with the fused labels, with how many of the other uploads it
    steers the opposite way, how much its outputs vary, and the verdict (fil.fusion.disagreement)."""
    if outcome.screen is None:
        return None
    lines = screen_lines()
    out = {
        "mode": lines.mode,
        "z_max": lines.z_max,
        "history_z_max": lines.history_z_max,
        "min_scored": MIN_SCORED,
        "corr_min": lines.corr_min,
        "majority": lines.majority,
        "spread_min_ratio": lines.spread_min_ratio,
        "uploads": [
            {
                "upload": uploads[i].id,
                "robot": uploads[i].robot.name,
                "sensor": uploads[i].sensor,
                "disagreement": round(float(d), 5),
                "score": round(v.score, 3),
                "history_mean": round(v.history_mean, 3),
                "rounds": v.rounds,
                "correlation": None if v.correlation is None else round(v.correlation, 3),
                "opposed": v.opposed,  # [other uploads it correlates negatively with, others compared]
                "spread": None if v.spread is None else round(v.spread, 6),
                "flagged": v.flagged,
                "excluded": outcome.left_out.get(i) == "screen",
                "reason": v.reason,
            }
            for i, d, v in zip(outcome.screened, outcome.first.disagreement, outcome.screen, strict=True)
        ],
    }
    if outcome.note:
        out["note"] = outcome.note
    return out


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
