"""Running private models over multi-sensor scenes and fusing their outputs."""

import numpy as np
import pytest

from fil.dataset import ShardDataset, dataset_write
from fil.fusion.label import fusion_label, fusion_label_batches, model_outputs
from fil.policy import inference_copy, policy_build


@pytest.fixture(scope="module")
def models():
    # two rgb models (several of one sensor are allowed), one depth, one segmentation
    return [
        policy_build("rgb", seed=1),
        policy_build("rgb", seed=2),
        policy_build("depth", seed=3),
        policy_build("segmentation", num_classes=9, seed=4),
    ]


def _scenes(n: int, seed: int = 0) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    return {
        "rgb": rng.integers(0, 256, (n, 64, 64, 3), dtype=np.uint8),
        "depth": rng.random((n, 64, 64), dtype=np.float32),
        "segmentation": rng.integers(0, 9, (n, 64, 64), dtype=np.uint8),
    }


def test_each_model_sees_its_own_view_and_the_rule_fuses_per_scene(models):
    scenes = _scenes(10)
    (fb,) = list(fusion_label_batches(models, [scenes], "median"))
    expected = np.stack([m.predict(scenes[m.sensor]) for m in models])
    assert np.allclose(fb.outputs, expected, atol=1e-6)
    assert np.allclose(fb.labels, np.median(expected, axis=0), atol=1e-6)
    assert np.allclose(fb.spread, expected.max(0) - expected.min(0), atol=1e-6)


def test_labels_come_in_scene_order_with_spread_and_agreement(models):
    batches = [_scenes(7, seed=s) for s in range(3)]
    res = fusion_label(models, batches, "mean")
    alls = {k: np.concatenate([b[k] for b in batches]) for k in batches[0]}
    expected = np.stack([m.predict(alls[m.sensor]) for m in models])
    assert res.scenes == 21
    assert np.allclose(res.labels, expected.mean(0), atol=1e-6)
    assert np.allclose(res.model_mae_to_label, np.abs(expected - expected.mean(0)).mean(1), atol=1e-6)
    assert res.sensors == ["rgb", "rgb", "depth", "segmentation"]
    assert res.stats["spread_max"] == pytest.approx(float((expected.max(0) - expected.min(0)).max()), abs=1e-6)


def test_scenes_stream_one_batch_at_a_time(models):
    pulled = []

    def source():
        for i in range(1000):  # far more scenes than are ever held: the generator is consumed lazily
            pulled.append(i)
            yield _scenes(4, seed=i)

    stream = fusion_label_batches(models, source())
    next(stream)
    next(stream)
    assert pulled == [0, 1]


def test_scenes_from_a_dataset_folder_keep_their_row_order(models, tmp_path):
    scenes = {**_scenes(30, seed=9), "episode": (np.arange(30) // 6).astype(np.int32)}
    folder = dataset_write(tmp_path / "scenes", scenes, [f"c{i}" for i in range(9)], shard_frames=8)
    ds = ShardDataset(folder, ["rgb", "depth", "segmentation"], require_labels=False)
    res = fusion_label(models, ds.all().batches(7))
    expected = np.median(np.stack([m.predict(scenes[m.sensor]) for m in models]), axis=0)
    assert np.allclose(res.labels, expected, atol=1e-6)


def test_frames_of_the_wrong_size_are_a_clear_error(models):
    small = {k: v[:, :16, :16] for k, v in _scenes(2).items()}
    with pytest.raises(ValueError, match=r"takes \(N, 3, 64, 64\) inputs; got \(2, 3, 16, 16\)"):
        list(fusion_label_batches(models, [small]))


def test_missing_view_is_a_clear_error(models):
    with pytest.raises(ValueError, match="no depth, segmentation view"):
        list(fusion_label_batches(models, [{"rgb": _scenes(2)["rgb"]}]))
    with pytest.raises(ValueError, match="at least one private model"):
        list(fusion_label_batches([], [_scenes(2)]))


def _broken(sensor: str, how: str, k: int = 0):
    import torch  # noqa: PLC0415

    from fil.policy import policy_build  # noqa: PLC0415

    m = policy_build(sensor, num_classes=k, seed=5)
    with torch.no_grad():
        if how == "huge":  # finite weights whose outputs overflow: the decoder accepts it
            for p in m.parameters():
                p.mul_(1e30)
        elif how == "constant":  # a policy that ignores its input
            last = [p for p in m.head.parameters()]
            last[-2].zero_()
            last[-1].fill_(0.7)
    return m


def test_screening_leaves_out_broken_models_with_their_reason_and_keeps_good_ones():
    from fil.fusion.screen import screen_models  # noqa: PLC0415
    from fil.policy import policy_build  # noqa: PLC0415

    rng = np.random.default_rng(0)
    batches = [{"rgb": rng.integers(0, 255, (16, 64, 64, 3), dtype=np.uint8)} for _ in range(3)]
    models = [policy_build("rgb", seed=1), _broken("rgb", "huge"), _broken("rgb", "constant")]
    good, huge, const = screen_models(models, batches)
    assert good.ok and good.reason is None and good.scenes == 48 and good.std > 1e-6
    assert not huge.ok and "NaN or infinite" in huge.reason and huge.non_finite > 0
    assert not const.ok and "whatever it sees" in const.reason and "+0.604" in const.reason  # tanh(0.7)
    assert screen_models(models[:1], [])[0].reason == "there were no scenes to check the model on"
    assert huge.to_dict()["min"] is None or isinstance(huge.to_dict()["min"], float)  # JSON-safe


def test_channels_last_copies_give_the_default_layouts_outputs_and_leave_the_models_as_they_were(models):
    import torch  # noqa: PLC0415

    scenes = _scenes(33, seed=5)
    models[0].train()  # a model in training stays in training, in its own layout
    try:
        (fast,) = list(model_outputs(models, [scenes]))
        assert models[0].training
        assert all(p.is_contiguous() for m in models for p in m.parameters())
        (plain,) = list(model_outputs(models, [scenes], channels_last=False))
    finally:
        models[0].eval()
    assert fast.shape == (4, 33)
    assert np.abs(fast - plain).max() < 1e-6 and np.abs(plain).max() > 0
    conv = next(p for p in inference_copy(models[3]).parameters() if p.ndim == 4)
    assert conv.is_contiguous(memory_format=torch.channels_last) and not conv.is_contiguous()


def test_models_run_several_at_once_give_the_same_outputs_in_the_same_order(models):
    batches = [_scenes(9, seed=s) for s in range(3)]
    one = np.concatenate(list(model_outputs(models, batches)), axis=1)
    for threads in (2, 3, 8):  # 8: more threads than models
        many = np.concatenate(list(model_outputs(models, batches, threads=threads)), axis=1)
        assert np.array_equal(many, one), threads
    with pytest.raises(ValueError, match="threads"):
        next(model_outputs(models, batches, threads=0))
