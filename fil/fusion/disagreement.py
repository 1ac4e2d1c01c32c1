"""Disagreement screening: which uploads disagree with the fused labels far more than the others do.

After a round's labels are fused, each upload's disagreement is its mean |output - fused label| over the
scenes. :func:`disagreement_scores` puts every upload's disagreement against the spread of all uploads' in
units of the median absolute deviation (the modified z-score of Iglewicz and Hoaglin, 0.6745 (d - median)
/ MAD, whose usual outlier line is 3.5), so that one honest but out-of-domain model does not set the scale
for the rest.

One round's score misses attacks built for distillation (a ``targeted`` model stays close to the honest
ones on most scenes and goes wrong only on the decisive ones); the literature's answer is the robot's
record: :func:`screen_verdicts` can flag an upload whose mean score over its robot's recent rounds (this
one included) passes ``history_z_max`` (``HISTORY_Z_LINE``, 2.0, when wanted), and one whose score this
round passes ``z_max`` (``Z_LINE``, 3.5, the usual line). Both lines are off by default, because measured
they cost the labels more than they save. The one-round line, with the direction and spread tests below
in place, only left out honest models far from home (exclude's label error with faulty 1 of 3 or 2 of 6,
worst over faults: 1.50x with it, 1.21x without on seeds 1-2, where it was chosen; 1.21x and 1.15x on
seeds 3-4, which confirmed it). The record, over eight rounds of the screening study
(``fil-experiment screening``): every upload it caught that the other tests miss was ``scaled``,
``targeted`` or ``stale``, whose labels are no worse kept, while it also left out honest robots far from
home. Exclude's mean label error over the rounds, worst over faults at 1 of 3 and 2 of 6, as a multiple
of the clean fleet's: on seeds 1-2 (where chosen) 1.46x with the record as it was, 1.25x with it scored
only in fleets of ``MIN_SCORED`` or more (below), 1.21x without it; on seeds 3-4 (which confirmed it)
1.34x, 1.16x and 1.16x; with no screen (flag) 1.45x and 1.40x. As it was, it also left out an honest
robot in one of the two clean fleets of three of seeds 1-2 (1.18x over the rounds).

A score needs a fleet to be judged against: with fewer than ``MIN_SCORED`` (5) uploads every score is 0.
Of three uploads, the farther of the two that are not the median is always at least 0.67 median absolute
deviations out and, when the third lies close to the median, any number of them: the score then ranks
honest robots, it does not find outliers (the record's false alarms in fleets of three, above, came
from there).

A size of disagreement cannot tell a model that steers the wrong way from an honest one far from home:
most scenes ask for little steering, so a ``negated`` model's |output - label| is small there, and honest
models out of their family disagree as much on the turns. Its direction can: :class:`Agreement` is the
Pearson correlation of each upload's outputs with the fused labels over the round's scenes, and
:func:`screen_verdicts` also flags an upload whose correlation is below ``CORR_MIN`` (its steering
does not rise with the fleet's at all). An honest policy, however far from home, turns the way the road
turns more often than not; a negated one turns against it. Where the labels themselves hardly vary (a
collapsed round, ``fil.fusion.collapse``) the correlation says nothing and no upload is judged by it.

The fused labels are themselves pulled by the uploads they judge: in a fleet of three, one negated model
is often the median, and correlates with the labels it made. So :class:`Agreement` also keeps every pair
of uploads' correlation, and an upload whose outputs correlate negatively with most of the other uploads
(more than half of those it can be compared with) is flagged: the fleet's majority steers the other way.
When so many are opposed that they are not a minority of the round, there is no majority direction and
nobody is judged by it (half of a fleet negated). The robustness study's cached outputs chose this on
seeds 1-2 and confirmed it on seeds 3-4 (``fil-experiment screening``).

Neither size nor direction sees a policy that never learned: fresh weights steer about 0 everywhere, so
their disagreement is that of a cautious driver and their correlation with anything is noise, negative
half the time. Their spread does: over the round's scenes such outputs vary by about 1e-4 against about
0.1-0.3 for a trained policy of any sensor or family. :func:`quiet_uploads` flags an upload whose
outputs' standard deviation is below ``SPREAD_MIN_RATIO`` of the round's median upload's. The line is
relative, so a round in which most uploads hardly steer (a collapsed round) judges nobody by it. Chosen on
the robustness study's seeds 1-2 (untrained uploads at 0.001-0.007 of the median, every honest and every
other faulty upload at 0.22 or more), confirmed on seeds 3-4.

Pure numpy; the cloud keeps the records (each round's scores in its statistics) and decides what a flag
does (``FIL_FUSION_SCREEN``: off, flag, exclude).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from fil.fusion.collapse import LABEL_STD_MIN

Z_LINE = 3.5  # the usual outlier line of the modified z-score (Iglewicz and Hoaglin)
Z_MAX: float | None = None  # this round's score beyond which an upload is flagged (None: off; see above)
HISTORY_Z_LINE = 2.0  # the record's line when it is wanted: the mean over its robot's recent rounds
HISTORY_Z_MAX: float | None = None  # the record's line beyond which an upload is flagged (None: off; see above)
HISTORY_ROUNDS = 5  # how many of its robot's rounds the record covers (this one included)
MAD_FLOOR = 1e-3  # steering units: uploads that all agree to within this are not told apart by noise
MIN_SCORED = 5  # fewer uploads than this are not scored at all (every score 0; see above)
CORR_MIN = 0.0  # the correlation with the fused labels below which an upload is flagged (-1: never)
SPREAD_MIN_RATIO = 0.05  # an upload steering this much less than the round's median upload is flagged (0: never)


class Agreement:
    """Each upload's Pearson correlation with the fused labels, accumulated slice by slice of scenes (the
    cloud fuses in slices, so memory stays flat). Sums in float64."""

    def __init__(self, models: int) -> None:
        self.n = 0
        self.sx, self.sxx, self.sxl = np.zeros(models), np.zeros(models), np.zeros(models)
        self.sxy = np.zeros((models, models))  # every pair of uploads' summed products
        self.sl = self.sll = 0.0

    def add(self, outputs: np.ndarray, labels: np.ndarray) -> None:
        """``outputs``: (models, scenes) of one slice; ``labels``: (scenes,) its fused labels."""
        x, lab = np.asarray(outputs, dtype=np.float64), np.asarray(labels, dtype=np.float64)
        self.n += lab.size
        self.sx += x.sum(axis=1)
        self.sxx += (x * x).sum(axis=1)
        self.sxl += (x * lab).sum(axis=1)
        self.sxy += x @ x.T
        self.sl += float(lab.sum())
        self.sll += float((lab * lab).sum())

    def spread(self) -> np.ndarray:
        """Each upload's standard deviation of its outputs over the scenes added so far."""
        if self.n == 0:
            return np.full(self.sx.shape, np.nan)
        mx = self.sx / self.n
        return np.sqrt(np.maximum(self.sxx / self.n - mx * mx, 0.0))

    def _label_var(self) -> float:
        ml = self.sl / self.n
        return max(self.sll / self.n - ml * ml, 0.0)

    def correlation(self, label_std_min: float = LABEL_STD_MIN) -> np.ndarray:
        """One correlation per upload; NaN for an upload whose outputs never vary, and for every upload when
        the labels' standard deviation is below ``label_std_min`` (then there is no direction to agree with)."""
        if self.n == 0 or not np.sqrt(self._label_var()) >= label_std_min:
            return np.full(self.sx.shape, np.nan)
        mx, ml, vl = self.sx / self.n, self.sl / self.n, self._label_var()
        vx = np.maximum(self.sxx / self.n - mx * mx, 0.0)
        cov = self.sxl / self.n - mx * ml
        with np.errstate(divide="ignore", invalid="ignore"):
            r = cov / np.sqrt(vx * vl)
        return np.where(vx > 1e-12, np.clip(r, -1.0, 1.0), np.nan)

    def pair_correlation(self, label_std_min: float = LABEL_STD_MIN) -> np.ndarray:
        """Every pair of uploads' correlation over the scenes, (models, models), NaN on the diagonal, for an
        upload whose outputs never vary, and everywhere when the labels' standard deviation is below
        ``label_std_min`` (a collapsed round: no direction to agree on)."""
        m = self.sx.shape[0]
        if self.n == 0 or not np.sqrt(self._label_var()) >= label_std_min:
            return np.full((m, m), np.nan)
        mx = self.sx / self.n
        vx = np.maximum(self.sxx / self.n - mx * mx, 0.0)
        cov = self.sxy / self.n - np.outer(mx, mx)
        with np.errstate(divide="ignore", invalid="ignore"):
            r = np.clip(cov / np.sqrt(np.outer(vx, vx)), -1.0, 1.0)
        varies = vx > 1e-12
        r[~(varies[:, None] & varies[None, :])] = np.nan
        np.fill_diagonal(r, np.nan)
        return r


def opposed_counts(pair_corr: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For each upload, (how many other uploads its outputs correlate negatively with, how many it could be
    compared with at all), from :meth:`Agreement.pair_correlation`."""
    c = np.asarray(pair_corr, dtype=np.float64)
    known = np.isfinite(c)
    return (known & (np.where(known, c, 0.0) < 0.0)).sum(axis=1), known.sum(axis=1)


def against_majority(pair_corr: np.ndarray) -> np.ndarray:
    """Which uploads steer against the fleet's majority: opposed to more than half of the uploads they can
    be compared with, and only while those so opposed are fewer than half of the round (else no majority
    direction exists and nobody is judged by it)."""
    opposed, compared = opposed_counts(pair_corr)
    flags = (compared > 0) & (2 * opposed > compared)
    if 2 * int(flags.sum()) >= flags.size:
        return np.zeros(flags.size, dtype=bool)
    return flags


def quiet_uploads(spread: Sequence[float], ratio: float = SPREAD_MIN_RATIO) -> np.ndarray:
    """Which uploads barely steer: their outputs' standard deviation over the round's scenes below ``ratio``
    times the round's median upload's (NaN spreads are not judged, nor is anybody when the median is 0)."""
    s = np.asarray(spread, dtype=np.float64)
    known = np.isfinite(s)
    if not known.any() or ratio <= 0:
        return np.zeros(s.shape, dtype=bool)
    ref = float(np.median(s[known]))
    return known & (np.where(known, s, np.inf) < ratio * ref) if ref > 0 else np.zeros(s.shape, dtype=bool)


def agreement(outputs: np.ndarray, labels: np.ndarray, label_std_min: float = LABEL_STD_MIN) -> np.ndarray:
    """:class:`Agreement` over one matrix: each row's correlation with ``labels``."""
    acc = Agreement(np.asarray(outputs).shape[0])
    acc.add(outputs, labels)
    return acc.correlation(label_std_min)


def pair_agreement(outputs: np.ndarray, labels: np.ndarray, label_std_min: float = LABEL_STD_MIN) -> np.ndarray:
    """:class:`Agreement` over one matrix: every pair of rows' correlation (:meth:`Agreement.pair_correlation`)."""
    acc = Agreement(np.asarray(outputs).shape[0])
    acc.add(outputs, labels)
    return acc.pair_correlation(label_std_min)


def disagreement_scores(
    disagreement: Sequence[float], mad_floor: float = MAD_FLOOR, min_scored: int = MIN_SCORED
) -> np.ndarray:
    """Modified z-scores of each upload's disagreement with the fused labels (positive: disagrees more);
    all 0 when there are fewer than ``min_scored`` uploads (too few to tell an outlier from the rest)."""
    d = np.asarray(disagreement, dtype=np.float64)
    if d.size < max(min_scored, 1):
        return np.zeros(d.size)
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
    correlation: float | None = None  # with the fused labels this round (None: not judged by it)
    opposed: list[int] | None = None  # [other uploads it correlates negatively with, others compared]
    spread: float | None = None  # its outputs' standard deviation over the round's scenes (None: not judged)


def screen_verdicts(
    disagreement: Sequence[float],
    history: Sequence[Sequence[float]] | None = None,
    z_max: float | None = Z_MAX,
    history_z_max: float | None = HISTORY_Z_MAX,
    history_rounds: int = HISTORY_ROUNDS,
    correlation: Sequence[float] | None = None,
    corr_min: float | None = CORR_MIN,
    pair_correlation: np.ndarray | None = None,
    spread: Sequence[float] | None = None,
    spread_min_ratio: float = SPREAD_MIN_RATIO,
    min_scored: int = MIN_SCORED,
) -> list[ScreenVerdict]:
    """One verdict per upload. ``history[i]``: the scores of upload i's robot in its earlier rounds, oldest
    first (empty for a newcomer); ``z_max``: this round's line (None: off). ``correlation[i]``: upload i's
    correlation with the fused labels (:class:`Agreement`; NaN: not judged by it); ``corr_min`` None turns
    that test, and the majority's direction, off. ``pair_correlation``: every pair of uploads' correlation
    (:meth:`Agreement.pair_correlation`), for the majority's direction (:func:`against_majority`).
    ``spread[i]``: upload i's outputs' standard deviation (:meth:`Agreement.spread`), judged against the
    round's median by :func:`quiet_uploads` with ``spread_min_ratio`` (0: off)."""
    scores = disagreement_scores(disagreement, min_scored=min_scored)
    sds = None if spread is None else np.asarray(spread, dtype=np.float64)
    quiet = quiet_uploads(sds, spread_min_ratio) if sds is not None else np.zeros(len(scores), dtype=bool)
    ref = float(np.median(sds[np.isfinite(sds)])) if quiet.any() else None
    judged = corr_min is not None and pair_correlation is not None
    against = against_majority(pair_correlation) if judged else np.zeros(len(scores), dtype=bool)
    opposed, compared = opposed_counts(pair_correlation) if judged else (None, None)
    out = []
    for i, z in enumerate(scores):
        past = list(history[i]) if history is not None else []
        record = [*past[-(history_rounds - 1) :], float(z)] if history_rounds > 1 else [float(z)]
        mean = float(np.mean(record))
        r = None if correlation is None or not np.isfinite(correlation[i]) else float(correlation[i])
        if z_max is not None and z > z_max:
            reason = (
                f"its outputs disagree with the fused labels by {disagreement[i]:.4f} on average, "
                f"{z:.1f} median absolute deviations beyond the uploads' median (the line is {z_max:g})"
            )
        elif corr_min is not None and r is not None and r < corr_min:
            reason = (
                f"its outputs do not steer with the fused labels: their correlation over the round's scenes "
                f"is {r:+.2f} (the line is {corr_min:+g})"
            )
        elif against[i]:
            reason = (
                f"its outputs steer against most of the other uploads: they correlate negatively with "
                f"{opposed[i]} of the {compared[i]} others over the round's scenes"
            )
        elif history_z_max is not None and len(record) > 1 and mean > history_z_max:
            reason = (
                f"over its robot's last {len(record)} rounds its disagreement with the fused labels averaged "
                f"{mean:.1f} median absolute deviations beyond the uploads' median (the line is {history_z_max:g})"
            )
        elif quiet[i]:
            reason = (
                f"its outputs barely vary: their standard deviation over the round's scenes is {sds[i]:.2g}, "
                f"{sds[i] / ref:.3f} of the median upload's {ref:.3g} (the line is {spread_min_ratio:g}), "
                f"as a policy that never learned steers"
            )
        else:
            reason = None
        opp = None if opposed is None else [int(opposed[i]), int(compared[i])]
        sd = None if sds is None or not np.isfinite(sds[i]) else float(sds[i])
        out.append(ScreenVerdict(float(z), mean, len(record), reason is not None, reason, r, opp, sd))
    return out
