"""The ``fil`` command line, end to end on small data, and the world driving a learned policy file."""

import io
import json
import subprocess
import sys

import numpy as np
import torch
from safetensors.numpy import load_file

from fil.cli import main
from fil.dataset import ShardDataset, dataset_write
from fil.policy import policy_build
from fil.runtime import SteeringPolicy, policy_load, policy_save

from .conftest import CLASSES


def _dataset(path, n: int = 96):
    rng = np.random.default_rng(0)
    arrays = {
        "rgb": rng.integers(0, 256, (n, 64, 64, 3), dtype=np.uint8),
        "depth": rng.random((n, 64, 64), dtype=np.float32),
        "steering": rng.uniform(-0.5, 0.5, n).astype(np.float32),
        "episode": (np.arange(n) // 16).astype(np.int32),
    }
    return dataset_write(path, arrays, CLASSES, shard_frames=40)


def test_train_transfer_fuse_guide_inspect(tmp_path, capsys):
    data = _dataset(tmp_path / "d")
    model = tmp_path / "m.safetensors"
    hist = tmp_path / "h.json"
    assert (
        main(
            [
                "train",
                "--data",
                str(data),
                "--sensor",
                "rgb",
                "--out",
                str(model),
                "--epochs",
                "2",
                "--history",
                str(hist),
            ]
        )
        == 0
    )
    out = capsys.readouterr()
    assert "best validation MAE" in out.out and "rgb policy, preset fast" in out.err
    h = json.loads(hist.read_text())
    assert len(h["history"]) == 3 and h["train_samples"] + h["val_samples"] == 96
    assert main(["inspect", str(model)]) == 0
    assert "134,497 parameters" in capsys.readouterr().out

    tuned = tmp_path / "t.safetensors"
    assert main(["transfer", "--guide", str(model), "--data", str(data), "--out", str(tuned), "--epochs", "2"]) == 0
    assert "as received" in capsys.readouterr().out

    depth = tmp_path / "depth.safetensors"
    policy_save(policy_build("depth", seed=5), depth)
    labels = tmp_path / "labels.safetensors"
    models = [str(model), str(tuned), str(depth)]
    assert main(["fuse", "--models", *models, "--scenes", str(data), "--out", str(labels)]) == 0
    fused = load_file(labels)
    assert fused["labels"].shape == (96,) and (fused["spread"] >= 0).all()
    guide = tmp_path / "g.safetensors"
    assert (
        main(
            [
                "guide",
                "--scenes",
                str(data),
                "--labels",
                str(labels),
                "--sensor",
                "depth",
                "--out",
                str(guide),
                "--epochs",
                "1",
            ]
        )
        == 0
    )
    assert policy_load(guide).sensor == "depth"


def test_a_pickle_is_refused_with_its_code(tmp_path, capsys):
    bad = tmp_path / "model.pt"
    buf = io.BytesIO()
    torch.save(policy_build("rgb").state_dict(), buf)
    bad.write_bytes(buf.getvalue())
    assert main(["inspect", str(bad)]) == 1  # failed: the file is refused (2 is bad usage)
    assert "model refused [pickle]" in capsys.readouterr().err


def test_missing_data_is_a_clear_error(tmp_path, capsys):
    assert main(["train", "--data", str(tmp_path), "--sensor", "rgb", "--out", str(tmp_path / "m")]) == 1
    assert "meta.json: missing" in capsys.readouterr().err


def test_the_world_drives_a_policy_file(tmp_path):
    path = tmp_path / "p.safetensors"
    policy_save(policy_build("depth", seed=0), path)
    driver = SteeringPolicy.from_file(path)
    assert driver.sensor == "depth" and -1.0 <= driver(np.zeros((64, 64), np.float32)) <= 1.0
    res = subprocess.run(
        [
            sys.executable,
            "-m",
            "sim.cli",
            "evaluate",
            "--policy",
            str(path),
            "--family",
            "town",
            "--seeds",
            "1",
            "--starts",
            "1",
            "--json",
        ],
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    assert res.returncode == 0, res.stderr
    d = json.loads(res.stdout)
    assert d["policy"] == str(path) and d["counts"]["turn"]["total"] > 0


def test_the_world_refuses_a_bad_policy_file(tmp_path):
    path = tmp_path / "p.safetensors"
    path.write_bytes(b"\x00" * 64)
    res = subprocess.run(
        [sys.executable, "-m", "sim.cli", "evaluate", "--policy", str(path), "--seeds", "1", "--starts", "1"],
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    assert res.returncode != 0 and "not a usable policy file" in res.stderr


def test_fuse_scores_scenes_with_the_models_feature_statistics(tmp_path, capsys):
    """A scoring rule reads each model's statistics: a robot's NAME.features.json beside NAME.safetensors,
    or the files --stats names in the models' order ('none' for none); a file of another model is refused."""
    from fil.ood import feature_stats_compute  # noqa: PLC0415

    data = _dataset(tmp_path / "d")
    paths = []
    for i, sensor in enumerate(("rgb", "rgb", "depth")):
        model = policy_build(sensor, seed=i)
        policy_save(model, tmp_path / f"m{i}.safetensors")
        stats = feature_stats_compute(model, ShardDataset(data, [sensor]))
        (tmp_path / f"s{i}.json").write_text(json.dumps(stats.to_json()))
        paths.append(str(tmp_path / f"m{i}.safetensors"))
    (tmp_path / "m0.features.json").write_text((tmp_path / "s0.json").read_text())  # as a robot keeps it
    out = tmp_path / "labels.safetensors"
    base = ["fuse", "--models", *paths, "--scenes", str(data), "--rule", "ood_weighted", "--out", str(out)]
    assert main(base) == 0
    assert "feature statistics for 1 of 3 models" in capsys.readouterr().err
    first = load_file(out)["labels"]
    assert main([*base, "--stats", f"{tmp_path / 's0.json'},{tmp_path / 's1.json'},{tmp_path / 's2.json'}"]) == 0
    assert "feature statistics for 3 of 3 models" in capsys.readouterr().err
    assert load_file(out)["labels"].shape == first.shape == (96,)
    assert main([*base, "--stats", "none,none"]) == 2
    assert "--stats names 2 files for 3 models" in capsys.readouterr().err
    (tmp_path / "bad.json").write_text(json.dumps({"format": "x", "mean": [0.0]}))
    assert main([*base, "--stats", f"none,none,{tmp_path / 'bad.json'}"]) == 2
    assert "bad.json: not the feature statistics of" in capsys.readouterr().err
