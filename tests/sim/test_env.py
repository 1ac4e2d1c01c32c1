from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from sim.env import DrivingEnv
from sim.errors import UnknownNameError


@pytest.mark.parametrize("sensor", ["rgb", "depth", "segmentation", "all"])
def test_check_env_passes(sensor):
    env = DrivingEnv("rural", 2, sensor, weather="snow", track_length=300.0)
    try:
        check_env(env, skip_render_check=True)
    finally:
        env.close()


def test_made_from_a_fresh_interpreter_by_its_module_prefixed_id():
    # Gymnasium 1.x has no plugin entry points: "module:id" imports the module that registers the env
    import subprocess  # noqa: PLC0415
    import sys  # noqa: PLC0415

    code = (
        "import sys, gymnasium as gym\n"
        "assert 'sim.env' not in sys.modules\n"
        "env = gym.make('sim.env:FilSim/Driving-v0', family='town', track_seed=1, sensor='rgb', max_steps=5)\n"
        "obs, _ = env.reset(seed=0)\n"
        "print(type(env.unwrapped).__name__, obs.shape)\n"
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=False)
    assert res.returncode == 0, res.stderr
    assert "DrivingEnv (64, 64, 3)" in res.stdout


def test_registered_and_expert_label_drives_the_episode():
    env = gym.make("FilSim/Driving-v0", family="highway", track_seed=1, sensor="depth", max_steps=100)
    obs, info = env.reset(seed=0)
    assert obs.shape == (64, 64) and obs.dtype == np.float32
    total = 0.0
    for _ in range(100):
        obs, reward, term, trunc, info = env.step(np.array([info["expert_steering"]], dtype=np.float32))
        total += reward
        assert not term
        if trunc:
            break
    assert total > 50.0  # about 0.8 m of progress per step
    env.close()


def test_always_left_terminates():
    env = DrivingEnv("town", 1, "rgb")
    env.reset(seed=1)
    for _ in range(200):
        *_, term, _trunc, info = env.step(np.array([1.0], dtype=np.float32))
        if term:
            break
    assert term and (info["off_road"] or info["wrong_way"] or info["collision"])
    env.close()


def test_unknown_sensor_is_a_clear_error():
    with pytest.raises(UnknownNameError, match="rgb, depth, segmentation, all"):
        DrivingEnv(sensor="lidar")
