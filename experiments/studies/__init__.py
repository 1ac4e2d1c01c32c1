"""The studies: each one chose or checked one design decision of the experiment, on validation draws or
the validation family, and has a folder of its own here (``study.py``, maybe ``report.py``), a
``fil-experiment <command>``, a report under ``reports/`` and a page under ``docs/experiments/``.

The experiment itself (the test bed, the paper's tables, their configuration, pipeline, evaluation,
analysis and reports) lives in ``experiments/`` beside this package; a study may import it, never the
other way round (``tests/test_import_rules.py``). Both log through :mod:`experiments.kit`.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Study:
    name: str  # its folder here and its docs page (docs/experiments/<page>.md)
    command: str  # fil-experiment <command>
    question: str  # what it decides, one line (the command's help)
    reports: tuple[str, ...]  # its report folders under reports/
    page: str


STUDIES: dict[str, Study] = {
    s.name: s
    for s in (
        Study(
            "imitation",
            "imitation",
            "the robots' own policies by recipe, on the validation and own families",
            ("imitation", "imitation-presets", "imitation-presets-depth", "imitation-size", "imitation-size-depth"),
            "imitation",
        ),
        Study(
            "weather",
            "weather",
            "which sensor-weather cells a policy trained on that weather can clear",
            ("weather",),
            "weather",
        ),
        Study(
            "guides",
            "guides",
            "what a sensor's guide lacks: scenes, weathers, labels, from a finished run",
            ("guides",),
            "guides",
        ),
        Study(
            "ood",
            "ood",
            "label quality of the fusion weighted by out-of-distribution scores, from a run",
            ("ood",),
            "ood",
        ),
        Study(
            "robustness",
            "robustness",
            "faulty and poisoned robots against the fusion rules, from a finished run",
            ("robustness", "robustness-rescreen"),
            "robustness",
        ),
        Study(
            "teachers",
            "teachers",
            "which teacher knows which scene: per-scene fusion weights from discriminators, from a test-bed run",
            ("teachers",),
            "teachers",
        ),
        Study(
            "screening",
            "screening",
            "disagreement screening over rounds: a robot's record against one round",
            ("screening",),
            "robustness",
        ),
    )
}
