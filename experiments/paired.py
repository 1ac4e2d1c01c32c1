"""Paired comparisons over shared challenges: the difference in challenges failed between two policies
(arm minus baseline, in percentage points), with two 95% intervals that must agree before a word is said.

The units nest as the experiment does: seeds (independent training runs), robots within a seed (each with
its own private track and policies), held-out tracks within a seed (each with its own challenges). The
statistic is the one the tables show: the failure rate over a robot's challenges, averaged over the
robots of a seed, then over seeds. A sensor-level policy (a guide, FedAvg, the oracle, a reference row)
is paired with every evaluated robot of its sensor on the same seed.

- ``bootstrap_ci``: hierarchical bootstrap, resampling seeds, then robots within each drawn seed, then
  tracks within each drawn robot, the arm and the baseline always together (paired).
- ``paired_t_ci``: Student's t over the per-seed differences (scipy.stats), the seed being the
  independent unit.
- ``mcnemar_p``: McNemar's exact test on the discordant challenges, pooled; it ignores the nesting, so it
  is printed as a secondary check only.
- ``mdd``: the smallest true difference the paired t test detects with 80% power at the seeds run, from
  the measured spread of per-seed differences (noncentral t), and ``seeds_needed`` for a given one.
"""

from __future__ import annotations

import math
from collections import defaultdict
from dataclasses import dataclass

import numpy as np
from scipy import optimize, stats

from experiments.evaluation import REFERENCES
from experiments.outcomes import ChallengeMismatchError, challenge_key

BOOTSTRAP_SAMPLES = 10_000


@dataclass(frozen=True)
class Units:
    """Failure counts per (seed, robot, track): ``fa`` of the arm, ``fb`` of the baseline, ``n`` challenges."""

    seeds: tuple[int, ...]
    fa: np.ndarray  # (S, R, T)
    fb: np.ndarray
    n: np.ndarray
    discordant: tuple[int, int]  # (arm failed and baseline passed, arm passed and baseline failed)

    def statistic(self, fails: np.ndarray, n: np.ndarray | None = None) -> float:
        n = self.n if n is None else n
        return float(100.0 * (fails.sum(-1) / n.sum(-1)).mean())

    @property
    def arm_pct(self) -> float:
        return self.statistic(self.fa)

    @property
    def baseline_pct(self) -> float:
        return self.statistic(self.fb)

    @property
    def diff_pp(self) -> float:
        return self.arm_pct - self.baseline_pct

    def per_seed_diff(self) -> np.ndarray:
        return 100.0 * ((self.fa - self.fb).sum(-1) / self.n.sum(-1)).mean(-1)


def _select(rows: list[dict], method: str, sensor: str, weathers: tuple[str, ...]) -> list[dict]:
    return [
        r
        for r in rows
        if r["method"] == method and r["weather"] in weathers and (method in REFERENCES or r["sensor"] == sensor)
    ]


def _count_pairs(oa: list[dict], ob: list[dict], kind: str | None, per_track: dict, disc: list[int]) -> None:
    """Add one weather's paired outcomes: per track (arm failed, baseline failed, challenges), and the
    discordant pairs (arm failed alone, baseline failed alone)."""
    for x, y in zip(oa, ob, strict=True):
        if kind is not None and x["kind"] != kind:
            continue
        c = per_track[x["track_seed"]]
        c[0] += not x["passed"]
        c[1] += not y["passed"]
        c[2] += 1
        disc[0] += (not x["passed"]) and y["passed"]
        disc[1] += x["passed"] and not y["passed"]


def paired_units(
    rows: list[dict],
    arm: str,
    baseline: str,
    sensor: str,
    weathers: tuple[str, ...],
    kind: str | None = None,
) -> Units:
    """Pair ``arm`` with ``baseline`` on every challenge they share (rows carry ``outcomes`` lists)."""
    a_rows, b_rows = _select(rows, arm, sensor, weathers), _select(rows, baseline, sensor, weathers)
    if not a_rows or not b_rows:
        raise ValueError(f"no evaluations of {arm!r} or {baseline!r} for {sensor} in {', '.join(weathers)}")
    a_by = {(r["seed"], r["robot"], r["weather"]): r for r in a_rows}
    # the robots that define the pairs: the baseline's, or the arm's if the baseline is sensor-level
    keyed = b_rows if any(r["robot"] for r in b_rows) else a_rows
    robots: dict[int, set] = defaultdict(set)
    for r in keyed:
        robots[r["seed"]].add(r["robot"])
    b_by = {(r["seed"], r["robot"], r["weather"]): r for r in b_rows}
    seeds = tuple(sorted(robots))
    counts: dict[tuple[int, object], dict[int, list[int]]] = {}
    disc = [0, 0]
    for s in seeds:
        for rob in sorted(robots[s], key=str):
            per_track: dict[int, list[int]] = defaultdict(lambda: [0, 0, 0])
            for w in weathers:
                ra = a_by.get((s, rob, w)) or a_by.get((s, None, w))
                rb = b_by.get((s, rob, w)) or b_by.get((s, None, w))
                if ra is None or rb is None:
                    raise ValueError(f"seed {s} robot {rob}: {arm} or {baseline} was not evaluated in {w}")
                oa, ob = ra["outcomes"], rb["outcomes"]
                if [challenge_key(o) for o in oa] != [challenge_key(o) for o in ob]:
                    raise ChallengeMismatchError(f"seed {s}: {arm} and {baseline} drove other challenges in {w}")
                _count_pairs(oa, ob, kind, per_track, disc)
            counts[(s, rob)] = per_track
    n_rob = {len(robots[s]) for s in seeds}
    n_tracks = {len(v) for v in counts.values()}
    if len(n_rob) != 1 or len(n_tracks) != 1:
        raise ValueError("every seed must have the same number of robots and tracks for the hierarchical bootstrap")
    arr = np.zeros((len(seeds), n_rob.pop(), n_tracks.pop(), 3))
    for i, s in enumerate(seeds):
        for j, rob in enumerate(sorted(robots[s], key=str)):
            for k, t in enumerate(sorted(counts[(s, rob)])):
                arr[i, j, k] = counts[(s, rob)][t]
    if (arr[..., 2].sum(-1) == 0).any():
        raise ValueError(f"a robot has no {kind or ''} challenges to compare".replace("  ", " "))
    return Units(seeds, arr[..., 0], arr[..., 1], arr[..., 2], (disc[0], disc[1]))


def _draw(shape: tuple[int, int, int], samples: int, rng: np.random.Generator) -> tuple[np.ndarray, ...]:
    s, r, t = shape
    si = rng.integers(s, size=(samples, s))
    ri = rng.integers(r, size=(samples, s, r))
    ti = rng.integers(t, size=(samples, s, r, t))
    return si[:, :, None, None], ri[:, :, :, None], ti


def _boot_stat(fails: np.ndarray, n: np.ndarray, idx: tuple[np.ndarray, ...]) -> np.ndarray:
    f, m = fails[idx], n[idx]
    return 100.0 * (f.sum(-1) / m.sum(-1)).mean(axis=(1, 2))


def bootstrap_ci(u: Units, samples: int = BOOTSTRAP_SAMPLES, seed: int = 0) -> tuple[float, float]:
    """95% percentile interval of the paired difference (seeds, robots within seeds, tracks within robots)."""
    rng = np.random.default_rng(seed)
    idx = _draw(u.fa.shape, samples, rng)
    d = _boot_stat(u.fa, u.n, idx) - _boot_stat(u.fb, u.n, idx)
    lo, hi = np.percentile(d, [2.5, 97.5])
    return float(lo), float(hi)


def bootstrap_unpaired_ci(u: Units, samples: int = BOOTSTRAP_SAMPLES, seed: int = 0) -> tuple[float, float]:
    """The same interval with the arm and the baseline resampled independently (what comparing two
    marginal intervals amounts to); only for showing what pairing buys."""
    rng = np.random.default_rng(seed)
    d = _boot_stat(u.fa, u.n, _draw(u.fa.shape, samples, rng)) - _boot_stat(u.fb, u.n, _draw(u.fb.shape, samples, rng))
    lo, hi = np.percentile(d, [2.5, 97.5])
    return float(lo), float(hi)


def paired_t_ci(u: Units) -> tuple[float, float] | None:
    """Student's t 95% interval over the per-seed differences; None with fewer than two seeds."""
    d = u.per_seed_diff()
    if len(d) < 2:
        return None
    half = float(stats.t.ppf(0.975, len(d) - 1) * d.std(ddof=1) / math.sqrt(len(d)))
    return float(d.mean() - half), float(d.mean() + half)


def mcnemar_p(u: Units) -> float:
    b, c = u.discordant
    return 1.0 if b + c == 0 else float(stats.binomtest(b, b + c, 0.5).pvalue)


def _power(delta: float, sd: float, n: int, alpha: float = 0.05) -> float:
    df = n - 1
    crit = stats.t.ppf(1 - alpha / 2, df)
    nc = delta * math.sqrt(n) / sd
    upper, lower = float(stats.nct.sf(crit, df, nc)), float(stats.nct.cdf(-crit, df, nc))
    # scipy's noncentral t gives NaN for vanishing tail probabilities (the far tail against the effect)
    return (0.0 if math.isnan(upper) else upper) + (0.0 if math.isnan(lower) else lower)


def mdd(sd: float, n: int, power: float = 0.8) -> float | None:
    """Minimum detectable |difference| of a two-sided paired t test at ``power`` with ``n`` seeds."""
    if n < 2 or not math.isfinite(sd):
        return None
    if sd == 0:
        return 0.0
    hi = sd
    while _power(hi, sd, n) < power:
        hi *= 2.0
    return float(optimize.brentq(lambda d: _power(d, sd, n) - power, 1e-12, hi))


def seeds_needed(sd: float, delta: float, power: float = 0.8, most: int = 500) -> int | None:
    """Seeds for the paired t test to detect ``delta`` with ``power``; None if more than ``most``."""
    if not math.isfinite(sd) or delta <= 0:
        return None
    if sd == 0:
        return 2
    for n in range(2, most + 1):
        if _power(delta, sd, n) >= power:
            return n
    return None


def verdict(boot: tuple[float, float], t: tuple[float, float] | None) -> str:
    """Words from the intervals only: both below zero "helps", both above "hurts", both across "within
    noise", otherwise the intervals disagree."""
    if t is None:
        return "n/a (one seed)"

    def side(ci: tuple[float, float]) -> int:
        return -1 if ci[1] < 0 else (1 if ci[0] > 0 else 0)

    a, b = side(boot), side(t)
    if a != b:
        return "unclear (the intervals disagree)"
    return {-1: "helps", 1: "hurts", 0: "within noise"}[a]


def intervals_text(c: dict) -> tuple[str, str]:
    """A comparison's (bootstrap, paired t) intervals as the tables print them."""
    b, t = c["bootstrap_ci"], c["t_ci"]
    return f"[{b[0]:+.1f}, {b[1]:+.1f}]", "n/a" if t is None else f"[{t[0]:+.1f}, {t[1]:+.1f}]"


def compare(
    rows: list[dict],
    arm: str,
    baseline: str,
    sensor: str,
    weathers: tuple[str, ...],
    name: str,
    kind: str | None = None,
) -> dict:
    """Every number of one paired comparison, for the report and results.json."""
    u = paired_units(rows, arm, baseline, sensor, weathers, kind)
    boot, t = bootstrap_ci(u), paired_t_ci(u)
    d = u.per_seed_diff()
    sd = float(d.std(ddof=1)) if len(d) > 1 else float("nan")
    base = u.baseline_pct
    words = verdict(boot, t)
    fmt_t = "n/a" if t is None else f"[{t[0]:+.1f}, {t[1]:+.1f}]"
    return {
        "name": name,
        "sensor": sensor,
        "arm": arm,
        "baseline": baseline,
        "weathers": list(weathers),
        "kind": kind,
        "seeds": len(u.seeds),
        "challenges_per_seed": float(u.n.sum() / len(u.seeds)),
        "arm_pct": u.arm_pct,
        "baseline_pct": base,
        "diff_pp": u.diff_pp,
        "per_seed_diff_pp": {str(s): float(x) for s, x in zip(u.seeds, d, strict=True)},
        "bootstrap_ci": list(boot),
        "t_ci": None if t is None else list(t),
        "mcnemar_p": mcnemar_p(u),
        "discordant": list(u.discordant),
        "verdict": words,
        "sd_seed_pp": sd,
        "mdd80_pp": mdd(sd, len(u.seeds)),
        "seeds_for_20pct": seeds_needed(sd, 0.2 * base) if base > 0 else None,
        "summary": (
            f"{u.arm_pct:.1f}% vs {base:.1f}%, difference {u.diff_pp:+.1f} pp, bootstrap "
            f"[{boot[0]:+.1f}, {boot[1]:+.1f}], paired t {fmt_t}: {words}"
        ),
    }
