"""Worlds drawn from a prior: names, determinism, disjoint ranges, narrow slices, and drivable worlds."""

from __future__ import annotations

import hashlib
import itertools
import json
import subprocess
import sys
from dataclasses import asdict

import numpy as np
import pytest

from sim.errors import UnknownNameError
from sim.evaluate import evaluate_worlds
from sim.families import FAMILY_NAMES, family_get, family_slug, family_unseen
from sim.generate import track_generate
from sim.prior import (
    RANGES,
    RESERVE_FROM,
    SLICES,
    DrawNameError,
    draw_name,
    draw_role,
    draw_seeds,
    draw_slice,
    family_draw,
)

# sha256 of each named family's track 7 (centre line, obstacles, props), computed on 39c6750, the commit
# before the prior existed: drawing worlds must leave every named family, so every earlier report, as it was
NAMED_DIGESTS = {
    "town": "2e46c8833d4c50e8",
    "rural": "2a6afe2dee25737a",
    "highway": "e62877029e765fc7",
    "neighborhood": "4b1e25d12f9970d2",
    "suburb": "9b43b69552b93b0f",
    "industrial": "9b68717b8494034f",
    "coast": "3c133326839af82b",
}


def _digest(family: str, seed: int = 7) -> str:
    t = track_generate(family, seed, 400.0)
    h = hashlib.sha256()
    h.update(np.round(t.xy, 6).tobytes())
    h.update(repr([(o.kind, round(o.s, 6), round(o.lateral, 6), o.colour) for o in t.obstacles]).encode())
    h.update(repr([(p.kind, round(p.x, 6), round(p.y, 6), p.colour) for p in t.props]).encode())
    return h.hexdigest()[:16]


def test_every_named_family_is_unchanged():
    assert set(NAMED_DIGESTS) == set(FAMILY_NAMES)
    assert {f: _digest(f) for f in FAMILY_NAMES} == NAMED_DIGESTS


def test_a_draw_is_fixed_by_its_seed_alone_in_every_process():
    """Same seed, same family and track, in this process and a fresh one; other seeds give other worlds."""
    code = (
        "import json, dataclasses; from sim.families import family_get; "
        "print(json.dumps(dataclasses.asdict(family_get('draw:31234'))))"
    )
    other = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert json.loads(other.strip().splitlines()[-1]) == json.loads(json.dumps(asdict(family_get("draw:31234"))))
    assert _digest("draw:31234") == _digest("draw:31234")
    looks = {family_draw(draw_name(s)).look for s in range(30000, 30020)}
    layouts = {json.dumps(asdict(family_draw(draw_name(s)).layout)) for s in range(30000, 30020)}
    assert len(looks) == 20 and len(layouts) == 20


def test_ranges_are_disjoint_and_name_a_draws_role():
    spans = sorted(RANGES.values())
    assert all(a[1] <= b[0] for a, b in itertools.pairwise(spans))
    assert spans[-1][1] <= RESERVE_FROM
    assert [draw_role(s) for s in (10000, 19999, 20000, 30000, 40000, 50000, 60000, RESERVE_FROM, 7)] == [
        "home",
        "home",
        "cloud",
        "validation",
        "test",
        "home-narrow",
        "free",
        "reserve",
        "free",
    ]
    assert family_get("draw:40017").role == "test"
    assert draw_seeds("validation", 3, 200) == [30200, 30201, 30202]
    with pytest.raises(ValueError, match="do not fit the test range"):
        draw_seeds("test", 5, 9_998)
    with pytest.raises(ValueError, match="unknown draw range"):
        draw_seeds("exam", 1)


def test_unseen_ranges_are_refused_where_robots_live_and_the_cloud_collects():
    assert family_unseen("draw:20001") is None and family_unseen("draw:50001") is None
    assert family_unseen("draw:30001") == "a draw of the validation range"
    assert family_unseen("draw:40001") == "a draw of the test range"
    assert family_unseen("draw:1000001") == "a draw of the reserve range"
    assert family_unseen("neighborhood") == "the held-out family"
    assert family_unseen("suburb") == "the validation family"
    assert family_unseen("town") is None


@pytest.mark.parametrize("bad", ["draw:", "draw:-1", "draw:1.5", "draw:x", "draw: 3", f"draw:{2**31}"])
def test_a_malformed_draw_name_is_refused_with_the_rule(bad):
    with pytest.raises(DrawNameError, match=r"draw:<seed>"):
        family_get(bad)


def test_an_unknown_name_lists_the_named_families_and_the_draw_form():
    with pytest.raises(UnknownNameError, match=r"town.*draw:<seed>"):
        family_get("townn")


def test_narrow_homes_keep_one_corner_of_the_geometry():
    """A home-narrow draw's slice follows its seed; its road width, turn radii and obstacle kinds stay in
    the slice's corner; the prior's own draws range over all of them."""
    got = {}
    for seed in range(50000, 50060):
        fam = family_draw(draw_name(seed))
        sl = draw_slice(seed)
        assert sl == SLICES[seed % 3]
        got.setdefault(sl, []).append(fam.layout)
    tight, open_, middle = got["tight"], got["open"], got["middle"]
    assert max(x.road_width for x in tight) < min(x.road_width for x in middle) < max(x.road_width for x in middle)
    assert max(x.road_width for x in middle) < min(x.road_width for x in open_)
    assert max(x.turn_radius[1] for x in tight) < min(x.turn_radius[0] for x in open_)
    assert {k for x in tight for k in x.obstacle_kinds} <= {"pedestrian", "cone"}
    assert {k for x in open_ for k in x.obstacle_kinds} == {"parked_car"}
    assert {k for x in middle for k in x.obstacle_kinds} == {"box"}
    wide = [family_draw(draw_name(s)).layout for s in range(30000, 30060)]
    assert {k for x in wide for k in x.obstacle_kinds} == {"box", "parked_car", "pedestrian", "cone"}
    assert min(x.road_width for x in wide) < 6.5 and max(x.road_width for x in wide) > 8.6
    assert draw_slice(30001) is None


def test_file_names_use_the_slug():
    assert family_slug("draw:123") == "draw-123" and family_slug("town") == "town"


def test_a_draw_renders_in_all_three_sensors():
    from sim.driving import Drive  # noqa: PLC0415
    from sim.sensors import observe  # noqa: PLC0415

    drive = Drive(track_generate("draw:20005", 3, 300.0))
    try:
        drive.reset(20.0)
        frame = drive.world.render()
    finally:
        drive.close()
    from sim.classes import CLASS_NAMES  # noqa: PLC0415

    rgb, depth, seg = (observe(frame, s) for s in ("rgb", "depth", "segmentation"))
    assert rgb.shape == (64, 64, 3) and rgb.dtype == np.uint8 and rgb.std() > 5
    assert depth.shape == (64, 64) and np.isfinite(depth).all() and depth.max() > depth.min()
    assert seg.shape == (64, 64) and CLASS_NAMES.index("road") in np.unique(seg)
    assert len(np.unique(seg)) >= 3  # road, ground or sky, and something beside the road at least


def test_the_expert_completes_its_challenges_on_draws_of_every_range():
    """>= 99% of the challenges on one track of each of 24 draws: cloud, validation, test, homes and
    narrow homes of every slice (the worlds are drivable; a policy's failures are its own)."""
    seeds = [*range(20000, 20004), *range(30000, 30004), *range(40000, 40004), *range(10000, 10003)]
    seeds += list(range(50000, 50009))
    seeds += [777]  # a free seed (no range)
    res = evaluate_worlds("expert", [(draw_name(s), s) for s in seeds], starts=2, track_length=400.0)
    c = res.challenges
    assert c.total >= 300
    assert c.failed <= 0.01 * c.total, res.to_dict()["counts"]
    assert {o.track_seed for o in res.outcomes} == set(seeds)
