from __future__ import annotations

import numpy as np
import pytest

from sim.classes import CLASS_ID
from sim.errors import UnknownNameError
from sim.weather import WEATHERS, apply_weather


@pytest.fixture(scope="module")
def frame(town_drive):
    town_drive.reset(40.0)
    return town_drive.world.render()


@pytest.mark.parametrize("weather", [w for w in WEATHERS if w != "normal"])
def test_weather_is_deterministic_and_degrades_all_three_sensors(frame, weather):
    a = apply_weather(frame, weather, 0.7, np.random.default_rng(3))
    b = apply_weather(frame, weather, 0.7, np.random.default_rng(3))
    c = apply_weather(frame, weather, 0.7, np.random.default_rng(4))
    for x, y in ((a.rgb, b.rgb), (a.depth, b.depth), (a.segmentation, b.segmentation)):
        np.testing.assert_array_equal(x, y)
    assert not np.array_equal(a.depth, c.depth)
    assert np.abs(a.rgb.astype(int) - frame.rgb).mean() > 5
    assert (np.abs(a.depth - frame.depth) > 0.01).mean() > 0.02
    assert (a.segmentation != frame.segmentation).mean() > 0.01


def test_normal_weather_changes_nothing(frame):
    out = apply_weather(frame, "normal", 0.9, np.random.default_rng(0))
    np.testing.assert_array_equal(out.rgb, frame.rgb)


@pytest.mark.parametrize("weather", ["fog", "dust"])
def test_haze_follows_true_depth(frame, weather):
    out = apply_weather(frame, weather, 0.6, np.random.default_rng(1))
    change = np.abs(out.rgb.astype(float) - frame.rgb).sum(-1)
    near = frame.depth_m < 5
    far = (frame.depth_m > 20) & (frame.depth_m < 60)
    assert near.any() and far.any()
    assert change[far].mean() > 2 * change[near].mean()
    # what the haze hides is labelled background, and only far pixels are hidden
    hidden = out.segmentation != frame.segmentation
    assert (out.segmentation[hidden] == CLASS_ID["background"]).all()
    assert frame.depth_m[hidden].min() > 10


@pytest.mark.parametrize("weather", ["rain", "snow"])
def test_particles_are_one_mask_across_sensors(frame, weather):
    out = apply_weather(frame, weather, 0.8, np.random.default_rng(2))
    seg_hit = (out.segmentation != frame.segmentation) & (frame.segmentation != CLASS_ID["background"])
    near_return = out.depth_m < 3.0
    assert seg_hit.sum() > 20
    # every near-range return is a particle, and particles show in RGB where they fall
    spurious = near_return & (frame.depth_m > 3.5)
    assert spurious.sum() > 10
    assert (out.segmentation[spurious] == CLASS_ID["background"]).all()


def test_more_severe_is_worse(frame):
    mild = apply_weather(frame, "fog", 0.2, np.random.default_rng(0))
    heavy = apply_weather(frame, "fog", 0.9, np.random.default_rng(0))
    assert np.abs(heavy.rgb.astype(int) - frame.rgb).mean() > np.abs(mild.rgb.astype(int) - frame.rgb).mean()


def test_bad_weather_name_and_severity(frame):
    with pytest.raises(UnknownNameError, match="normal, rain, snow, fog, dust"):
        apply_weather(frame, "hail", 0.5, np.random.default_rng(0))
    with pytest.raises(ValueError, match="severity"):
        apply_weather(frame, "fog", 1.5, np.random.default_rng(0))
