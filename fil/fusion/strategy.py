"""A fusion round's procedure as one pure function: outputs in; labels, per-upload verdicts and statistics out.

The cloud's labelling task (``cloud_server.federation.labelling``) and every study that replays rounds on
stored outputs (``experiments.studies.robustness.study``, ``experiments.studies.screening.study``) call
:func:`round_fuse`, so a study measures the round the cloud runs. The steps, on a (uploads x scenes) output
matrix (in memory or a memory map, read slice by slice):

1. the output checks (:mod:`fil.fusion.screen`): a row that is not finite, leaves [-1, 1] or is constant is
   left out with its reason (``checks``; skipped with ``check_outputs=False``);
2. fuse the kept rows with the rule (:func:`fuse_rows`: labels, their spread, each row's disagreement with
   them, the correlations of :class:`~fil.fusion.disagreement.Agreement`, output histograms per sensor);
3. the disagreement screening (:func:`~fil.fusion.disagreement.screen_verdicts`) with the round's
   :class:`ScreenLines`: ``flag`` records the verdicts, ``exclude`` also fuses again without the flagged rows
   (never every row), reading the same matrix: no model runs twice.

No Django, no settings: the caller passes the lines and each upload's record of earlier rounds. The shape
follows Flower's strategies over pure aggregate functions.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from fil.fusion import fusion_rule_get
from fil.fusion.context import FusionContext
from fil.fusion.disagreement import (
    CORR_MIN,
    HISTORY_Z_MAX,
    SPREAD_MIN_RATIO,
    Z_MAX,
    Agreement,
    ScreenVerdict,
    screen_verdicts,
)
from fil.fusion.screen import ModelScreen, OutputChecks

CHUNK = 8192  # scenes per slice of the output matrix
SCREEN_MODES = ("off", "flag", "exclude")
HIST_EDGES = np.linspace(-1.0, 1.0, 22)


class NoUsableRows(ValueError):
    """Every row was left out by the output checks: the round cannot fuse."""


@dataclass(frozen=True)
class ScreenLines:
    """The disagreement screening's mode and lines (the cloud's ``FIL_FUSION_SCREEN*`` settings)."""

    mode: str = "exclude"
    z_max: float | None = Z_MAX  # None: off
    history_z_max: float | None = HISTORY_Z_MAX  # None: off
    corr_min: float | None = CORR_MIN  # None: off (and the majority's direction with it)
    majority: bool = True
    spread_min_ratio: float = SPREAD_MIN_RATIO  # 0: off

    def __post_init__(self) -> None:
        if self.mode not in SCREEN_MODES:
            raise ValueError(f"screen mode {self.mode!r}; valid: {', '.join(SCREEN_MODES)}")


@dataclass
class Fused:
    """One fusion of some rows: per scene the labels and the rows' spread (float64: the cloud stores them
    as float32); per row (in ``rows``' order) its mean |output - label|; the rows' correlations; each
    sensor's histogram of its rows' outputs."""

    rows: list[int]
    labels: np.ndarray
    spread: np.ndarray
    disagreement: np.ndarray
    agreement: Agreement
    out_hist: dict[str, np.ndarray]


@dataclass
class RoundOutcome:
    """What a round made of its outputs. ``rows``: the rows the final labels fuse; ``left_out``: row ->
    ``"checks"`` or ``"screen"``; ``checks``: every row's output-check verdict (None when not checked);
    ``screen``: the verdicts of the rows the screening judged (``screened``, in that order), None when off;
    ``first``: the fusion the screening judged, ``fused``: the final one (the same object when nothing was
    excluded); ``note``: why a flagged row was kept."""

    rows: list[int]
    left_out: dict[int, str]
    checks: list[ModelScreen] | None
    first: Fused
    fused: Fused
    screen: list[ScreenVerdict] | None = None
    screened: list[int] = field(default_factory=list)
    note: str | None = None

    @property
    def labels(self) -> np.ndarray:
        return self.fused.labels


def output_checks(matrix: np.ndarray, chunk: int = CHUNK) -> list[ModelScreen]:
    """Every row's output checks, slice by slice."""
    checks = OutputChecks(matrix.shape[0])
    for a in range(0, matrix.shape[1], chunk):
        with np.errstate(all="ignore"):
            checks.add(np.asarray(matrix[:, a : a + chunk], dtype=np.float64))
    return checks.verdicts()


def fuse_rows(
    matrix: np.ndarray,
    rows: Sequence[int],
    rule: str,
    sensors: Sequence[str],
    reported: Sequence[float | None] | None = None,
    scores: np.ndarray | None = None,
    chunk: int = CHUNK,
) -> Fused:
    """Fuse ``rows`` of the matrix with ``rule``, slice by slice. ``sensors``/``reported``: of every row of
    the matrix (the rule's context is made of the rows fused); ``scores``: the rows' scores of the scenes,
    for a scored rule, the matrix's shape. A rule's ValueError (non-finite outputs) passes through."""
    rows = list(rows)
    fuse = fusion_rule_get(rule)
    kept_sensors = [sensors[i] for i in rows]
    ctx = FusionContext.of(kept_sensors, None if reported is None else [reported[i] for i in rows])
    labels, spread, dev, agree = [], [], np.zeros(len(rows)), Agreement(len(rows))
    out_hist = {s: np.zeros(len(HIST_EDGES) - 1, dtype=np.int64) for s in sorted(set(kept_sensors))}
    rows_of = {s: [j for j, x in enumerate(kept_sensors) if x == s] for s in out_hist}
    n = matrix.shape[1]
    for a in range(0, n, chunk):
        outputs = np.asarray(matrix[rows, a : a + chunk], dtype=np.float64)
        sc = None if scores is None else np.asarray(scores[rows, a : a + chunk], dtype=np.float64)
        lab = fuse(outputs, ctx.with_scores(sc))
        labels.append(lab)
        spread.append(outputs.max(0) - outputs.min(0))
        dev += np.abs(outputs - lab).sum(axis=1)
        agree.add(outputs, lab)
        for s, rs in rows_of.items():
            out_hist[s] += np.histogram(outputs[rs].ravel(), bins=HIST_EDGES)[0]
    return Fused(rows, np.concatenate(labels), np.concatenate(spread), dev / max(n, 1), agree, out_hist)


def round_fuse(
    matrix: np.ndarray,
    sensors: Sequence[str],
    rule: str,
    lines: ScreenLines,
    reported: Sequence[float | None] | None = None,
    history: Sequence[Sequence[float]] | None = None,
    scores: np.ndarray | None = None,
    checks: list[ModelScreen] | None = None,
    check_outputs: bool = True,
    chunk: int = CHUNK,
) -> RoundOutcome:
    """The round's procedure on its (uploads x scenes) outputs (see the module). ``history[i]``: row i's
    robot's scores in its earlier rounds (for the record's line); ``checks``: the output checks if the caller
    already accumulated them while the models ran (else they are computed here). NoUsableRows when the
    checks leave nothing; a rule's ValueError passes through."""
    rows = list(range(matrix.shape[0]))
    left_out: dict[int, str] = {}
    if check_outputs:
        checks = checks if checks is not None else output_checks(matrix, chunk)
        left_out = {i: "checks" for i, v in enumerate(checks) if not v.ok}
        rows = [i for i in rows if checks[i].ok]
        if not rows:
            raise NoUsableRows("every row was left out by the output checks")
    else:
        checks = None
    first = fuse_rows(matrix, rows, rule, sensors, reported, scores, chunk)
    outcome = RoundOutcome(rows, left_out, checks, first, first)
    if lines.mode == "off":
        return outcome
    agree = first.agreement
    outcome.screened = list(rows)
    outcome.screen = screen_verdicts(
        first.disagreement.tolist(),
        None if history is None else [history[i] for i in rows],
        lines.z_max,
        lines.history_z_max,
        correlation=agree.correlation().tolist(),
        corr_min=lines.corr_min,
        pair_correlation=agree.pair_correlation() if lines.majority else None,
        spread=agree.spread().tolist(),
        spread_min_ratio=lines.spread_min_ratio,
    )
    if lines.mode != "exclude":
        return outcome
    drop = [rows[j] for j, v in enumerate(outcome.screen) if v.flagged]
    if drop and len(drop) == len(rows):
        outcome.note = "every upload was flagged: none excluded"
    elif drop:
        outcome.left_out.update({i: "screen" for i in drop})
        outcome.rows = [i for i in rows if i not in drop]
        outcome.fused = fuse_rows(matrix, outcome.rows, rule, sensors, reported, scores, chunk)
    return outcome
