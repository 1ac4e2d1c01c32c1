"""What a fusion produced, in one place for the cloud's rounds and the experiment: the labels' and the
models' spread (``label_summary``) and label quality against the expert on an audit subset
(``fusion_audit``), overall, per model and per group of scenes (for example each scene family).

The audit's expert labels only measure; nothing trains on them.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

import numpy as np

from fil.fusion.label import fusion_label_batches
from fil.fusion.summary import histogram, label_summary
from fil.ood import FeatureStats
from fil.policy import PolicyNet

AUDIT_SAMPLE = 500  # pairs of (fused, expert) label kept for a scatter plot
__all__ = ["AUDIT_SAMPLE", "fusion_audit", "histogram", "label_summary"]


def fusion_audit(
    models: Sequence[PolicyNet],
    batches: Iterable[dict[str, np.ndarray]],
    rule: str,
    val_mae: Sequence[float | None] | None = None,
    groups: np.ndarray | None = None,
    sample: int = AUDIT_SAMPLE,
    stats: Sequence[FeatureStats | None] | None = None,
) -> dict:
    """Fuse the audit scenes as the round fuses its own, and score against the expert's ``steering`` that
    each batch carries: ``fused_mae``, ``model_mae`` (one per model, in order), with ``groups`` (a label per
    scene, in batch order) the same per group in ``by_group``, and a thinned ``sample`` of (fused, expert).
    ``stats``: the uploads' feature statistics, for the rules that score scenes (:mod:`fil.ood`)."""
    fused, expert, outputs = [], [], []

    def with_expert():
        for b in batches:
            expert.append(np.asarray(b["steering"], dtype=np.float64))
            yield b

    for fb in fusion_label_batches(models, with_expert(), rule, val_mae, stats):
        fused.append(fb.labels)
        outputs.append(fb.outputs)
    f, e = np.concatenate(fused), np.concatenate(expert)
    out = np.concatenate(outputs, axis=1)
    step = max(1, len(f) // sample)
    report = {
        "scenes": len(f),
        "fused_mae": float(np.abs(f - e).mean()),
        "model_mae": (np.abs(out - e).sum(axis=1) / len(f)).tolist(),
        "sample": {"fused": f[::step].round(4).tolist(), "expert": e[::step].round(4).tolist()},
    }
    if groups is not None:
        groups = np.asarray(groups)
        if len(groups) != len(f):
            raise ValueError(f"{len(groups)} group labels for {len(f)} audit scenes")
        report["by_group"] = {
            str(g): {
                "fused_mae": float(np.abs(f[groups == g] - e[groups == g]).mean()),
                "model_mae": np.abs(out[:, groups == g] - e[groups == g]).mean(axis=1).tolist(),
            }
            for g in dict.fromkeys(groups.tolist())
        }
    return report
