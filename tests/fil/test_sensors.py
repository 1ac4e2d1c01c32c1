import numpy as np
import pytest

from fil.errors import UnknownNameError
from fil.sensors import SENSOR_NAMES, preprocess, sensor_channels, sensor_get


def test_channels_per_sensor():
    assert sensor_channels("rgb", 9) == 3
    assert sensor_channels("depth", 9) == 1
    assert sensor_channels("segmentation", 9) == 9
    assert sensor_channels("segmentation", 5) == 5  # K is passed in, not fixed by the core


def test_rgb_and_depth_scale_to_minus_one_one():
    rgb = np.array([[[[0, 255, 128]]]], dtype=np.uint8)  # (1, 1, 1, 3)
    x = preprocess("rgb", rgb, 0)
    assert x.shape == (1, 3, 1, 1)
    assert x[0, :, 0, 0].tolist() == pytest.approx([-1.0, 1.0, 128 / 127.5 - 1], abs=1e-6)
    d = preprocess("depth", np.array([[[0.0, 0.5, 1.0]]], dtype=np.float32), 0)
    assert d.shape == (1, 1, 1, 3)
    assert d.flatten().tolist() == pytest.approx([-1.0, 0.0, 1.0])


def test_segmentation_is_one_hot():
    ids = np.random.default_rng(0).integers(0, 9, (4, 8, 8), dtype=np.uint8)
    x = preprocess("segmentation", ids, 9)
    assert x.shape == (4, 9, 8, 8)
    assert (x.sum(1) == 1).all()
    assert (x.argmax(1).numpy() == ids).all()


def test_bad_input_has_clear_errors():
    with pytest.raises(UnknownNameError, match="valid names are: rgb, depth, segmentation"):
        sensor_get("lidar")
    with pytest.raises(ValueError, match=r"layout \(N, H, W, 3\)"):
        preprocess("rgb", np.zeros((8, 8, 3), np.uint8), 0)
    with pytest.raises(ValueError, match=r"class ids must lie in \[0, 9\); got 0..12"):
        preprocess("segmentation", np.array([[[0, 12]]], np.uint8), 9)
    assert set(SENSOR_NAMES) == {"rgb", "depth", "segmentation"}
