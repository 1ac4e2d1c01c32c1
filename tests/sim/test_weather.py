from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from sim.classes import CLASS_ID
from sim.errors import UnknownNameError
from sim.weather import WEATHERS, apply_conditions, apply_weather, conditions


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
    assert (a.segmentation != frame.segmentation).mean() > 0.002  # what the weather hides, beyond the visibility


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
    # what the haze hides is labelled background, and only pixels beyond the visibility are hidden
    hidden = out.segmentation != frame.segmentation
    assert (out.segmentation[hidden] == CLASS_ID["background"]).all()
    assert frame.depth_m[hidden].min() > 0.5 * conditions(weather, 0.6).visibility_m


def test_visibility_is_the_range_of_five_percent_contrast():
    for weather in ("fog", "dust", "snow", "rain"):
        c = conditions(weather, 0.6)
        assert np.exp(-c.extinction_per_m * c.visibility_m) == pytest.approx(0.05)
    fog = [conditions("fog", s).visibility_m for s in (0.9, 0.6, 0.3)]
    assert fog == sorted(fog) and len(set(fog)) == 3


def test_rain_follows_marshall_palmer():
    c = conditions("rain", 0.6)
    # about 10 mm/h: a heavy rain, a couple of kilometres of visibility, a few hundred drops of >= 1 mm per m^3
    assert 8 < c.rain_rate_mm_h < 13
    assert 1000 < c.visibility_m < 4000
    assert 100 < c.particle_density_m3 < 500
    assert conditions("rain", 0.9).particle_density_m3 > c.particle_density_m3
    assert "mm/h" in c.describe() and conditions("normal", 0.0).describe() == "clear"


def test_fog_costs_the_range_sensor_its_far_returns_not_its_near_ones(frame):
    out = apply_weather(frame, "fog", 0.9, np.random.default_rng(5))
    lost = out.depth == 1.0
    near = frame.depth_m < 10
    far = (frame.depth_m > 25) & (frame.depth_m < 50)
    assert near.any() and far.any()
    assert lost[near].mean() < 0.02
    assert lost[far].mean() > 0.5
    # a near return keeps centimetre-level range noise, not a multiplicative error
    assert np.abs(out.depth_m[near & ~lost] - frame.depth_m[near & ~lost]).mean() < 0.1
    # and fog makes no false near returns
    assert not ((out.depth_m < 3.0) & (frame.depth_m > 3.5)).any()


@pytest.mark.parametrize("weather", ["rain", "snow"])
def test_precipitation_is_one_picture_across_sensors_and_no_wall_of_near_returns(frame, weather):
    out = apply_weather(frame, weather, 0.9, np.random.default_rng(2))
    spurious = (out.depth_m < 3.0) & (frame.depth_m > 3.5)
    assert spurious.mean() < 0.02  # a near return is a particle that covers most of its pixel: rare
    # where the range sensor sees a particle, the camera's segmentation sees it too
    assert (out.segmentation[spurious] == CLASS_ID["background"]).all()
    assert (out.depth == 1.0).mean() > (frame.depth == 1.0).mean() + 0.02  # dropouts


def test_rain_drops_on_the_window_blind_all_three_sensors_in_the_same_places(frame):
    cond = conditions("rain", 0.9)
    wet = apply_conditions(frame, cond, np.random.default_rng(7))
    dry = apply_conditions(frame, replace(cond, window_cover=0.0), np.random.default_rng(7))  # same draws
    behind = (wet.rgb != dry.rgb).any(-1)
    assert 0.05 < behind.mean() < 0.5
    assert (wet.depth[behind] == 1.0).all()  # a drop scatters the range sensor's beam: no return
    assert (wet.depth != dry.depth)[behind].mean() > 0.5
    assert not (wet.depth != dry.depth)[~behind].any()
    relabelled = wet.segmentation != dry.segmentation
    assert relabelled.any() and not relabelled[~behind].any()


def test_more_severe_is_worse(frame):
    mild = apply_weather(frame, "fog", 0.2, np.random.default_rng(0))
    heavy = apply_weather(frame, "fog", 0.9, np.random.default_rng(0))
    assert np.abs(heavy.rgb.astype(int) - frame.rgb).mean() > np.abs(mild.rgb.astype(int) - frame.rgb).mean()


def test_bad_weather_name_and_severity(frame):
    with pytest.raises(UnknownNameError, match="normal, rain, snow, fog, dust"):
        apply_weather(frame, "hail", 0.5, np.random.default_rng(0))
    with pytest.raises(ValueError, match="severity"):
        apply_weather(frame, "fog", 1.5, np.random.default_rng(0))


def _window_drops_one_by_one(shape, cover, rng):
    """The window drops as first written: one drop at a time over the whole picture, the later on top."""
    h, w = shape
    ys, xs = np.mgrid[0:h, 0:w]
    src_y, src_x = ys.copy(), xs.copy()
    behind = np.zeros(shape, bool)
    scale = h / 64.0
    for _ in range(int(rng.poisson(cover * h * w / (np.pi * (2.75 * scale) ** 2)))):
        rad = rng.uniform(1.5, 4.0) * scale
        cy, cx = rng.uniform(0, h), rng.uniform(0, w)
        inside = (ys - cy) ** 2 + (xs - cx) ** 2 <= rad * rad
        src_y[inside] = np.clip(np.round(cy - 2.5 * (ys[inside] - cy)), 0, h - 1).astype(int)
        src_x[inside] = np.clip(np.round(cx - 2.5 * (xs[inside] - cx)), 0, w - 1).astype(int)
        behind |= inside
    return (src_y, src_x), behind


@pytest.mark.parametrize("size", [64, 96])
def test_window_drops_are_the_drop_by_drop_picture(size):
    """The vectorised window drops (one pass over the drops' boxes) give exactly the picture of drawing the
    drops one by one over the whole frame, overlaps included, and leave the generator where it did."""
    from sim.weather import _window_drops  # noqa: PLC0415

    for seed in range(60):
        for cover in (0.0, 0.05, 0.3, 0.6):
            a, b = np.random.default_rng(seed), np.random.default_rng(seed)
            (sy, sx), behind = _window_drops((size, size), cover, a)
            (ry, rx), ref = _window_drops_one_by_one((size, size), cover, b)
            np.testing.assert_array_equal(sy, ry)
            np.testing.assert_array_equal(sx, rx)
            np.testing.assert_array_equal(behind, ref)
            assert a.random() == b.random()
    assert ref.any()  # the last case has drops
