"""Degenerate rounds: fused labels that have collapsed, so that a guide trained on them learns nothing.

Tried as a new user would: in the quick demo the fused labels over 1,000 scenes had a standard deviation
of 0.008 (every label about 0), each guide learned to drive straight and every transferred policy got
worse. The screening (:mod:`fil.fusion.screen`) leaves out a model that steers exactly the same whatever it
sees; a round can still be useless when the models are merely under-trained. :func:`label_collapse` says
why a round is degenerate, or None:

- the fused labels vary across the scenes by less than ``label_std_min`` (steering units, [-1, 1]); or
- more than half of the private models are near-constant: their outputs vary by less than
  ``model_std_min``.

Reference figures, measured here (steering standard deviation across scenes): the expert's own labels on
300 industrial scenes 0.146; fused labels of the full experiment's rounds 0.12 to 0.16; the quick demo's
collapsed round 0.008. Private models: fresh weights about 1e-4; trained on 400 frames for 3 epochs about
0.001 (near-constant, their median 0.0006); on 1,000 frames for 6 epochs 0.03 to 0.14 (their median 0.07).
"""

from __future__ import annotations

from collections.abc import Sequence

LABEL_STD_MIN = 0.02
MODEL_STD_MIN = 0.02


def label_collapse(
    label_std: float,
    model_stds: Sequence[float],
    label_std_min: float = LABEL_STD_MIN,
    model_std_min: float = MODEL_STD_MIN,
) -> str | None:
    """A sentence saying why the round's labels are degenerate, or None when they are not."""
    reasons = []
    if not label_std >= label_std_min:  # NaN counts as collapsed
        reasons.append(
            f"the fused labels vary by {label_std:.4f} across the scenes (standard deviation; a round is "
            f"degraded below {label_std_min:g}), so a guide trained on them learns one steering for everything"
        )
    near = sum(1 for s in model_stds if not s >= model_std_min)
    if model_stds and 2 * near > len(model_stds):
        reasons.append(
            f"{near} of the {len(model_stds)} private models are near-constant (their outputs vary by less "
            f"than {model_std_min:g}): under-trained or broken"
        )
    return "; ".join(reasons) or None
