"""The one fusion report (fil.fusion.report) the cloud's rounds and the experiment both use."""

from __future__ import annotations

import numpy as np
import pytest

from fil.fusion.report import fusion_audit, label_summary
from fil.policy import policy_build


@pytest.fixture(scope="module")
def models():
    return [policy_build("rgb", seed=1), policy_build("depth", seed=2), policy_build("depth", seed=3)]


def _batch(n: int, seed: int) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    return {
        "rgb": rng.integers(0, 256, (n, 64, 64, 3), dtype=np.uint8),
        "depth": rng.random((n, 64, 64), dtype=np.float32),
        "steering": rng.uniform(-1, 1, n).astype(np.float32),
    }


def test_the_audit_scores_fused_labels_and_each_model_against_the_expert(models):
    batches = [_batch(7, 1), _batch(5, 2)]
    outs = np.concatenate([np.stack([m.predict(b[m.sensor]) for m in models]) for b in batches], axis=1)
    expert = np.concatenate([b["steering"] for b in batches]).astype(np.float64)
    fused = np.median(outs, axis=0)
    groups = np.array(["town"] * 7 + ["rural"] * 5)

    a = fusion_audit(models, iter(batches), "median", groups=groups, sample=4)

    assert a["scenes"] == 12
    assert a["fused_mae"] == pytest.approx(np.abs(fused - expert).mean(), abs=1e-6)
    assert a["model_mae"] == pytest.approx(np.abs(outs - expert).mean(axis=1), abs=1e-6)
    assert list(a["by_group"]) == ["town", "rural"]  # in the order the scenes came
    rural = groups == "rural"
    assert a["by_group"]["rural"]["fused_mae"] == pytest.approx(np.abs(fused[rural] - expert[rural]).mean(), abs=1e-6)
    assert a["by_group"]["rural"]["model_mae"] == pytest.approx(
        np.abs(outs[:, rural] - expert[rural]).mean(axis=1), abs=1e-6
    )
    assert len(a["sample"]["fused"]) == len(a["sample"]["expert"]) == 4  # every third of 12
    # the mean rule fuses differently, and the report follows the rule it is given
    assert fusion_audit(models, iter(batches), "mean")["fused_mae"] == pytest.approx(
        np.abs(outs.mean(axis=0) - expert).mean(), abs=1e-6
    )


def test_groups_must_label_every_audit_scene(models):
    with pytest.raises(ValueError, match="3 group labels for 4 audit scenes"):
        fusion_audit(models, [_batch(4, 0)], "median", groups=np.array(["a", "b", "c"]))


def test_label_summary():
    labels = np.array([-0.5, 0.0, 0.5, 1.0])
    spread = np.array([0.0, 0.2, 0.4, 2.0])
    s = label_summary(labels, spread)
    assert s["label"]["mean"] == pytest.approx(0.25) and s["label"]["abs_mean"] == pytest.approx(0.5)
    assert s["label"]["std"] == pytest.approx(labels.std())
    assert s["spread"]["max"] == 2.0 and s["spread"]["p50"] == pytest.approx(0.3)
    assert sum(s["label"]["histogram"]["counts"]) == 4 and len(s["spread"]["histogram"]["edges"]) == 21
