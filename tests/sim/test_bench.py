"""The benchmark's pieces run and measure something; the targets themselves are checked by `fil-sim bench`."""

from __future__ import annotations

import math
from functools import partial

from sim.bench import _in_processes, collect_fps, env_steps_per_s, render_fps


def test_bench_pieces_return_finite_rates():
    two_sizes = collect_fps(1, frames=30, sizes=(("rgb", 96),))
    for rate in (render_fps(1, frames=20), collect_fps(1, frames=30), two_sizes, env_steps_per_s(1, steps=20)):
        assert math.isfinite(rate) and rate > 0


def test_two_processes_run_side_by_side():
    rate = _in_processes(partial(render_fps, frames=20), 2)
    assert math.isfinite(rate) and rate > 0
