"""The robustness study's round on an output matrix, its draws, and its summary (fakes: no world)."""

from __future__ import annotations

import numpy as np
import pytest

from experiments.config import SIZES
from experiments.studies.robustness.report import summarise, targets
from experiments.studies.robustness.study import (
    CLEAN,
    Condition,
    RobustnessConfig,
    default_conditions,
    draws_of,
    fleet_of,
    fleet_scores,
    label_rows,
    round_on_matrix,
    rule_claim,
)

SENSORS = ["rgb", "rgb", "depth", "depth", "segmentation", "segmentation"]


def _honest(rng, n=400, k=6, noise=0.05):
    truth = np.tanh(rng.normal(0, 0.6, n))
    return truth, np.clip(truth + rng.normal(0, noise, (k, n)), -1.0, 1.0)


def test_the_median_contains_a_negated_model_and_the_mean_does_not():
    rng = np.random.default_rng(0)
    truth, out = _honest(rng)
    out[0] = -out[0]
    args = (out, out, truth, SENSORS, [0.03] * 6)
    med, mean = round_on_matrix(*args, "median", "alone"), round_on_matrix(*args, "mean", "alone")
    _, honest = _honest(np.random.default_rng(0))
    clean = round_on_matrix(honest, honest, truth, SENSORS, [0.03] * 6, "median", "alone")
    assert med["audit_mae"] < 1.5 * clean["audit_mae"] < mean["audit_mae"]


def test_checks_leave_out_what_cannot_be_fused_and_alone_fails_on_nan():
    rng = np.random.default_rng(1)
    truth, out = _honest(rng)
    out[1] = 1.0  # constant
    out[2] = np.nan  # huge
    args = (out, out, truth, SENSORS, [0.03] * 6)
    assert "NaN" in round_on_matrix(*args, "median", "alone")["failed"]
    res = round_on_matrix(*args, "median", "checks")
    assert res["left_out"] == {1: "checks", 2: "checks"} and res["rows"] == [0, 3, 4, 5]
    assert res["audit_mae"] < 0.05 and not res["degraded"]
    everything = np.full_like(out, np.nan)
    res = round_on_matrix(everything, everything, truth, SENSORS, [None] * 6, "mean", "checks")
    assert "every upload" in res["failed"]


def test_exclude_drops_the_outlier_and_never_every_upload():
    rng = np.random.default_rng(2)
    truth, out = _honest(rng, noise=0.02)
    out[5] = -out[5]  # valid, steering the other way (the screen's direction tests catch it)
    args = (out, out, truth, SENSORS, [0.03] * 6)
    assert round_on_matrix(*args, "mean", "checks")["left_out"] == {}  # the checks pass a valid model
    res = round_on_matrix(*args, "mean", "exclude")
    assert res["left_out"] == {5: "screen"}
    assert res["audit_mae"] < round_on_matrix(*args, "mean", "checks")["audit_mae"]


def test_fleets_and_draws():
    robots = [{"index": i % 2} for i in range(6)]
    assert fleet_of(robots, 6) == list(range(6)) and fleet_of(robots, 3) == [0, 2, 4]
    assert draws_of([0, 2, 4], 1, 3, seed=1) == [(0,), (2,), (4,)]  # every choice when few
    d = draws_of(list(range(6)), 2, 3, seed=1)
    assert len(set(d)) == 3 and d == draws_of(list(range(6)), 2, 3, seed=1) != draws_of(list(range(6)), 2, 3, seed=2)


def test_label_rows_hold_the_clean_round_the_honest_rest_and_every_fault():
    rng = np.random.default_rng(3)
    truth, out = _honest(rng, n=200)
    robots = [{"name": f"{s}-{i % 2 + 1}", "sensor": s, "index": i % 2, "val_mae": 0.03} for i, s in enumerate(SENSORS)]
    names = [f"{r['name']}:{v}" for r in robots for v in ("honest", "negated")]
    scenes = np.concatenate([np.stack([out[i], -out[i]]) for i in range(6)])
    arrays = {"scenes": scenes, "audit": scenes, "expert": truth}
    index = {"seed": 1, "names": names, "robots": robots, "audit_family": ["town"] * 200}
    rc = RobustnessConfig(SIZES["smoke"], "smoke", "x", (1,), (), faults=("negated",), rules=("median",), draws=2)
    rows = [r for r in label_rows(rc, index, arrays) if r["mode"] == "alone" and r["count"] == [2, 6]]
    assert {r["fault"] for r in rows} == {CLEAN, "absent", "negated"} and len(rows) == 3 * 2
    for r in rows:
        assert (r["fault"] == "negated") == bool(r["faulty"]) and (r["fault"] == "absent") == bool(r["absent"])
    absent = next(r for r in rows if r["fault"] == "absent")
    assert len(absent["absent"]) == 2 and absent["audit_mae"] < 0.06


def test_a_home_claim_gives_the_liars_full_weight_and_no_more():
    """Feature statistics are the robot's word: a faulty upload that claims every scene is home scores 0
    everywhere. Its weight is then the one an honest model has at home, never more; where the honest
    models are away from home, that is a larger share than the median gives it."""
    rng = np.random.default_rng(4)
    truth, out = _honest(rng, n=300, noise=0.02)
    scores = np.full(out.shape, 9.0)  # every model far from home on these scenes ...
    scores[2] = 0.5  # ... but one depth robot, which knows them
    out[[3, 4, 5]] = -out[[3, 4, 5]]  # three negated uploads
    arrays = {"scenes": scores, "audit": scores}
    liars = [3, 4, 5]
    own = fleet_scores("ood_error_weighted", arrays, list(range(6)), liars)
    home = fleet_scores("ood_error_weighted:home", arrays, list(range(6)), liars)
    assert np.array_equal(own[0], scores) and own[0] is not scores  # a copy: the cache is never changed
    assert (home[0][liars] == 0).all() and np.array_equal(home[1][:3], scores[:3])
    assert fleet_scores("median", arrays, list(range(6)), liars) is None
    with pytest.raises(ValueError, match="scores"):
        fleet_scores("ood_error_weighted", None, list(range(6)), [])
    args = (out, out, truth, SENSORS, [0.03] * 6, "ood_error_weighted", "alone")
    trusted, lied = round_on_matrix(*args, own)["audit_mae"], round_on_matrix(*args, home)["audit_mae"]
    # with the statistics of what they send the liars are strangers everywhere (weight 1/3 each against
    # 1/3 + 1/3 + 1 honest) and the honest labels win; claiming home, they take 3 of 4.67
    assert trusted < 0.05 and lied > 0.3
    # no claim buys more than being at home: any score at most 1 gives the same labels as 0
    typical = np.where(np.isin(np.arange(6), liars)[:, None], 0.7, scores)
    at_home = fleet_scores("ood_error_weighted", {"scenes": typical, "audit": typical}, list(range(6)), liars)
    assert round_on_matrix(*args, at_home)["audit_mae"] == pytest.approx(lied, abs=1e-12)


def test_rule_claims_are_parsed_and_checked():
    assert rule_claim("ood_error_weighted:home") == ("ood_error_weighted", True)
    assert rule_claim("median") == ("median", False)
    with pytest.raises(ValueError, match="claim"):
        RobustnessConfig(SIZES["smoke"], "smoke", "x", (1,), (), rules=("median:home",))
    with pytest.raises(ValueError, match="unknown fusion rule"):
        RobustnessConfig(SIZES["smoke"], "smoke", "x", (1,), (), rules=("oracle:home",))


def test_config_refuses_counts_the_fleet_cannot_have():
    with pytest.raises(ValueError, match="k of n"):
        RobustnessConfig(SIZES["smoke"], "smoke", "x", (1,), (1,), counts=((4, 4),))
    with pytest.raises(ValueError, match="unknown fault"):
        RobustnessConfig(SIZES["smoke"], "smoke", "x", (1,), (1,), faults=("sneaky",))
    conds = default_conditions(("constant", "negated"))
    assert conds[0] == Condition(CLEAN) and len({c.key for c in conds}) == len(conds)


def _row(seed, fault, rule, mode, mae, count=(2, 6), faulty=("a", "b"), left=None, failed=None):
    row = {
        "seed": seed,
        "count": list(count),
        "draw": 0,
        "fault": fault,
        "rule": rule,
        "mode": mode,
        "faulty": [] if fault == CLEAN else list(faulty),
        "left_out": left or {},
        "failed": failed,
    }
    if failed is None:
        row |= {"audit_mae": mae, "degraded": None}
    return row


def test_summary_ratios_and_targets_come_from_the_rows():
    rows = []
    for s in (1, 2):
        rows += [_row(s, CLEAN, "median", "checks", 0.10), _row(s, "negated", "median", "checks", 0.11)]
        rows += [{**_row(s, "negated", "median", "checks", 0.11), "draw": 1}]  # a second draw of the seed
        rows += [_row(s, CLEAN, "mean", "alone", 0.10), _row(s, "negated", "mean", "alone", 0.30)]
        rows += [_row(s, "constant", "median", "checks", 0.10, left={"a": "checks", "b": "checks"})]
    s = summarise(rows)
    neg = s[((2, 6), "negated", "median", "checks")]
    assert neg["ratio"]["mean"] == pytest.approx(1.1) and neg["failed"] == 0
    assert neg["audit_mae"]["n"] == 2  # its interval is over seeds, not over rows
    assert s[((2, 6), "constant", "median", "checks")]["faulty_left_out"] == 1.0
    rc = RobustnessConfig(SIZES["smoke"], "smoke", "x", (1, 2), (), faults=("negated", "constant"))
    tg = {t["target"][:20]: t for t in targets(s, [], rc)}
    assert tg["median's label error"]["met"] and "1.10×" in tg["median's label error"]["measured"]
    mean_t = next(t for t in targets(s, [], rc) if t["target"].startswith("mean's error") and "negated" in t["target"])
    assert mean_t["met"] and mean_t["measured"] == "3.00×"
    assert "flag)" in tg["median's label error"]["target"]  # these rows are flag's (checks only)
    assert not any("exclude, the default" in t["target"] for t in targets(s, [], rc))  # no exclude rows, no target
    excl = [_row(k, f, "median", "exclude", m) for k in (1, 2) for f, m in ((CLEAN, 0.10), ("negated", 0.13))]
    (t_excl,) = [t for t in targets(summarise([*rows, *excl]), [], rc) if "exclude, the default" in t["target"]]
    assert not t_excl["met"] and t_excl["measured"] == "worst 1.30× (negated 2 of 6)"
    failing = summarise([*rows, _row(1, "negated", "median", "exclude", None, failed="boom")])
    assert not next(t for t in targets(failing, [], rc) if t["target"].startswith("no fault"))["met"]
