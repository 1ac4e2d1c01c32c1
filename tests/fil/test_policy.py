import pytest
import torch

from fil.errors import UnknownNameError
from fil.policy import parameter_count, policy_build, policy_describe, policy_spec, policy_spec_hash
from fil.presets import FRAME_SIZE, PRESET_NAMES, PolicyPreset, frame_sizes, preset_get, presets_of_size


@pytest.mark.parametrize("preset", PRESET_NAMES)
@pytest.mark.parametrize("sensor", ["rgb", "depth", "segmentation"])
def test_outputs_one_steering_in_range(sensor, preset):
    model = policy_build(sensor, preset, num_classes=9).eval()
    size = model.preset.image_size
    x = torch.randn(3, model.in_channels, size, size) * 10
    y = model(x)
    assert y.shape == (3,)
    assert bool((y.abs() <= 1).all())
    print(policy_describe(model))


def test_sensors_differ_only_in_the_first_conv():
    specs = {s: policy_spec(s, "fast", 9 if s == "segmentation" else 0) for s in ("rgb", "depth", "segmentation")}
    names = [t.name for t in specs["rgb"]]
    assert all([t.name for t in spec] == names for spec in specs.values())
    first = names[0]
    assert first == "features.0.0.weight"
    assert [dict((t.name, t.shape) for t in spec)[first][1] for spec in specs.values()] == [3, 1, 9]
    for i in range(1, len(names)):
        assert len({spec[i].shape for spec in specs.values()}) == 1, names[i]


def test_spec_matches_a_real_network_and_hashes_stably():
    model = policy_build("depth")
    assert [(t.name, t.shape) for t in policy_spec("depth")] == [
        (k, tuple(v.shape)) for k, v in model.state_dict().items()
    ]
    assert policy_spec_hash("depth") == policy_spec_hash("depth")
    assert policy_spec_hash("depth") != policy_spec_hash("rgb")
    assert policy_spec_hash("segmentation", "fast", 9) != policy_spec_hash("segmentation", "fast", 5)


def test_seeded_initialisation_is_reproducible_and_leaves_global_rng_alone():
    torch.manual_seed(123)
    before = torch.rand(1)
    torch.manual_seed(123)
    a, b, c = policy_build("rgb", seed=7), policy_build("rgb", seed=7), policy_build("rgb", seed=8)
    assert torch.rand(1) == before
    assert all(torch.equal(x, y) for x, y in zip(a.state_dict().values(), b.state_dict().values(), strict=True))
    assert not torch.equal(a.features[0][0].weight, c.features[0][0].weight)


def test_presets_sizes():
    fast, paper = policy_build("rgb", "fast"), policy_build("rgb", "paper")
    assert 100_000 < parameter_count(fast) < 200_000
    assert parameter_count(paper) > 20 * parameter_count(fast)
    assert sum(len(b) for b in preset_get("paper").blocks) == 13  # VGG-16's thirteen convs
    assert len(fast.features) == len(preset_get("fast").blocks)


def test_bad_presets_are_refused():
    with pytest.raises(UnknownNameError, match="valid names are: fast, paper"):
        preset_get("huge")
    with pytest.raises(ValueError, match="not divisible"):
        PolicyPreset("odd", blocks=((8,),) * 4, head=(8,), image_size=24)
    with pytest.raises(ValueError, match="num_classes"):
        policy_build("segmentation")


def test_presets_by_input_size_and_the_sensors_frame_sizes():
    """``fine96`` (the imitation study's input size) is ``fine``'s layers on 96×96 frames, the one preset of
    that size; every sensor's frames are the cameras' 64×64 unless a setting names another size a preset takes."""
    from sim.camera import CameraConfig  # noqa: PLC0415

    assert FRAME_SIZE == CameraConfig().width == CameraConfig().height
    assert "fine96" in PRESET_NAMES and "fine96" not in presets_of_size(FRAME_SIZE)
    assert set(presets_of_size(FRAME_SIZE)) == {n for n in PRESET_NAMES if preset_get(n).image_size == FRAME_SIZE}
    assert presets_of_size(96) == ("fine96",) and presets_of_size(100) == ()
    fine, fine96 = preset_get("fine"), preset_get("fine96")
    assert (fine96.blocks, fine96.head, fine96.first_stride) == (fine.blocks, fine.head, fine.first_stride)
    assert fine96.feature_size == 64 * 6 * 6 and fine.feature_size == 64 * 4 * 4
    model = policy_build("rgb", "fine96")
    with pytest.raises(ValueError, match=r"takes \(N, 3, 96, 96\) inputs; got \(1, 3, 64, 64\)"):
        model(torch.zeros(1, 3, 64, 64))
    assert frame_sizes() == {"rgb": 64, "depth": 64, "segmentation": 64}
    assert frame_sizes({"rgb": "96"}) == {"rgb": 96, "depth": 64, "segmentation": 64}
    for bad, named in (
        ({"rgb": "9x"}, "whole number"),
        ({"rgb": 100}, "no preset's input size"),
        ({"lidar": 64}, "lidar"),
    ):
        with pytest.raises(ValueError, match=named):
            frame_sizes(bad)
