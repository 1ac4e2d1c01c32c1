"""Disagreement screening: which uploads disagree with the fused labels far more than the others do.

After a round's labels are fused, each upload's disagreement is its mean |output - fused label| over the
scenes. :func:`disagreement_scores` puts every upload's disagreement against the spread of all uploads' in
units of the median absolute deviation (the modified z-score of Iglewicz and Hoaglin, 0.6745 (d - median)
/ MAD, whose usual outlier line is 3.5), so that one honest but out-of-domain model does not set the scale
for the rest.

One round's score misses attacks built for distillation (a ``targeted`` model stays close to the honest
ones on most scenes and goes wrong only on the decisive ones), so the score that counts is also the
robot's record: :func:`screen_verdicts` flags an upload whose score this round passes ``z_max``, or whose
mean score over its robot's recent rounds (this one included) passes ``history_z_max``.

Pure numpy; the cloud keeps the records (each round's scores in its statistics) and decides what a flag
does (``FIL_FUSION_SCREEN``: off, flag, exclude).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

Z_MAX = 3.5  # this round's modified z-score beyond which an upload is flagged
HISTORY_Z_MAX = 2.0  # the mean over its robot's recent rounds beyond which it is flagged
HISTORY_ROUNDS = 5  # how many of its robot's rounds the record covers (this one included)
MAD_FLOOR = 1e-3  # steering units: uploads that all agree to within this are not told apart by noise


def disagreement_scores(disagreement: Sequence[float], mad_floor: float = MAD_FLOOR) -> np.ndarray:
    """Modified z-scores of each upload's disagreement with the fused labels (positive: disagrees more)."""
    d = np.asarray(disagreement, dtype=np.float64)
    if d.size == 0:
        return d
    med = np.median(d)
    mad = max(float(np.median(np.abs(d - med))), mad_floor)
    return 0.6745 * (d - med) / mad


@dataclass(frozen=True)
class ScreenVerdict:
    score: float  # this round's modified z-score
    history_mean: float  # mean score over the robot's recent rounds, this one included
    rounds: int  # how many rounds that mean covers
    flagged: bool
    reason: str | None  # a sentence for the operators (and the uploader, when it is excluded)


def screen_verdicts(
    disagreement: Sequence[float],
    history: Sequence[Sequence[float]] | None = None,
    z_max: float = Z_MAX,
    history_z_max: float = HISTORY_Z_MAX,
    history_rounds: int = HISTORY_ROUNDS,
) -> list[ScreenVerdict]:
    """One verdict per upload. ``history[i]``: the scores of upload i's robot in its earlier rounds, oldest
    first (empty for a newcomer)."""
    scores = disagreement_scores(disagreement)
    out = []
    for i, z in enumerate(scores):
        past = list(history[i]) if history is not None else []
        record = [*past[-(history_rounds - 1) :], float(z)] if history_rounds > 1 else [float(z)]
        mean = float(np.mean(record))
        if z > z_max:
            reason = (
                f"its outputs disagree with the fused labels by {disagreement[i]:.4f} on average, "
                f"{z:.1f} median absolute deviations beyond the uploads' median (the line is {z_max:g})"
            )
        elif len(record) > 1 and mean > history_z_max:
            reason = (
                f"over its robot's last {len(record)} rounds its disagreement with the fused labels averaged "
                f"{mean:.1f} median absolute deviations beyond the uploads' median (the line is {history_z_max:g})"
            )
        else:
            reason = None
        out.append(ScreenVerdict(float(z), mean, len(record), reason is not None, reason))
    return out
