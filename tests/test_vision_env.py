"""Vision mode through the Gymnasium front ends: API checkers, observation kinds, seeding."""

import gymnasium as gym
import numpy as np
import pytest

import lanenav_gym  # noqa: F401
from lanenav_gym.envs import LaneNavEnv


def test_vision_env_passes_check_env():
    from gymnasium.utils.env_checker import check_env

    check_env(LaneNavEnv(mode="vision", perception="classical"), skip_render_check=True)


@pytest.mark.parametrize("kind", ["image", "dict"])
def test_image_observations(kind):
    env = gym.make("LaneNav-v0", mode="vision", perception="oracle", obs=kind)
    obs, _ = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    img = obs if kind == "image" else obs["image"]
    assert img.shape == (64, 128, 3) and img.dtype == np.uint8 and img.std() > 5   # SimConfig.image_*


def test_vision_vector_env_row_equals_single_env():
    n, seed = 2, 5
    venv = gym.make_vec("LaneNav-v0", num_envs=n, vectorization_mode="vector_entry_point", mode="vision",
                        perception="classical", start_offset_m=0.5)
    vo, _ = venv.reset(seed=seed)
    acts = np.tile([1.5, 0.05], (n, 1))
    for _ in range(5):
        vo, *_ = venv.step(acts)
    for i in range(n):
        env = LaneNavEnv(mode="vision", perception="classical", start_offset_m=0.5)
        o, _ = env.reset(seed=seed + i)
        for _ in range(5):
            o, *_ = env.step(acts[i])
        np.testing.assert_array_equal(o, vo[i])


def test_obs_image_needs_vision_mode():
    from lanenav_gym.errors import ConfigError

    with pytest.raises(ConfigError, match="vision"):
        LaneNavEnv(obs="image")


def test_vision_env_leaves_torch_threads_alone():
    torch = pytest.importorskip("torch")
    before = torch.get_num_threads()
    want = 2 if before != 2 else 3
    torch.set_num_threads(want)
    try:
        env = LaneNavEnv(mode="vision", perception="net")
        assert torch.get_num_threads() == want  # building the env changes nothing process-wide
        seg = env.sim.perception._net
        seen = []
        infer = seg.infer
        seg.infer = lambda x: (seen.append(torch.get_num_threads()), infer(x))[1]
        env.reset(seed=0)
        env.step(np.array([1.5, 0.0]))
        assert seen and set(seen) == {1}  # inference runs on the configured single thread
        assert torch.get_num_threads() == want  # and the setting is restored after it
    finally:
        torch.set_num_threads(before)
