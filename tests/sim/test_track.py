from __future__ import annotations

from collections import Counter

import numpy as np
import pytest

from sim.errors import UnknownNameError
from sim.families import (
    CLOUD_FAMILIES,
    FAMILY_NAMES,
    HELDOUT_FAMILIES,
    PRIVATE_FAMILIES,
    UNSEEN_FAMILIES,
    VALIDATION_FAMILIES,
    family_get,
)
from sim.generate import track_generate
from sim.track import CAR_HALF_WIDTH


def test_same_seed_same_track_and_other_seed_other_track():
    a, b, c = track_generate("rural", 5), track_generate("rural", 5), track_generate("rural", 6)
    np.testing.assert_array_equal(a.xy, b.xy)
    assert a.obstacles == b.obstacles and a.props == b.props
    assert a.xy.shape != c.xy.shape or not np.allclose(a.xy, c.xy)


def test_roles_three_private_families_a_heldout_and_a_validation_one():
    assert len(PRIVATE_FAMILIES) == 3
    assert HELDOUT_FAMILIES == ("neighborhood",)
    assert VALIDATION_FAMILIES == ("suburb",)
    assert not set(UNSEEN_FAMILIES) & set(CLOUD_FAMILIES)  # the cloud's scenes never come from them
    assert set(PRIVATE_FAMILIES) <= set(CLOUD_FAMILIES)
    assert len(FAMILY_NAMES) >= 5


@pytest.mark.parametrize("family", FAMILY_NAMES)
def test_every_family_holds_every_kind_of_challenge(family):
    kinds = Counter()
    for seed in (1, 2, 3):
        track = track_generate(family, seed)
        kinds.update((c.kind, c.direction) for c in track.challenges())
        kinds.update(("obstacle_kind", o.kind) for o in track.obstacles)
    for key in [("straight", ""), ("turn", "left"), ("turn", "right"), ("obstacle", "")]:
        assert kinds[key] >= 2, (family, key, kinds)
    assert sum(v for k, v in kinds.items() if k[0] == "obstacle_kind") >= 5


def test_families_differ_in_look_and_layout():
    looks = {family_get(f).look.road for f in FAMILY_NAMES}
    widths = {family_get(f).layout.road_width for f in FAMILY_NAMES}
    assert len(looks) == len(FAMILY_NAMES)
    assert len(widths) >= 3


@pytest.mark.parametrize("family", FAMILY_NAMES)
def test_road_never_crosses_itself_and_obstacles_leave_room(family):
    track = track_generate(family, 4)
    pts = track.xy[::4]
    d = np.hypot(*(pts[:, None, :] - pts[None, :, :]).transpose(2, 0, 1))
    along = np.abs(np.arange(len(pts))[:, None] - np.arange(len(pts))[None, :]) * 2.0
    assert d[along > 4 * track.width + 30].min() > 3 * track.width
    for ob in track.obstacles:
        if ob.on_road:
            # the car can pass on the free side and stay on the road
            side = np.sign(ob.lateral)
            gap = track.width / 2 - (side * ob.lateral - ob.half_width) * -1
            assert gap >= 2 * CAR_HALF_WIDTH, (ob, gap)


def test_offset_is_zero_away_from_obstacles_and_swerves_past_them():
    track = track_generate("town", 2)
    on_road = [o for o in track.obstacles if o.on_road]
    assert on_road
    for ob in on_road:
        off = track.offset[track.index(ob.s)]
        assert np.sign(off) == -np.sign(ob.lateral)
        assert abs(off - ob.lateral) >= ob.half_width + CAR_HALF_WIDTH
    assert track.offset[0] == 0.0


def test_unknown_family_lists_valid_names():
    with pytest.raises(UnknownNameError) as err:
        track_generate("mars", 1)
    for name in FAMILY_NAMES:
        assert name in str(err.value)
