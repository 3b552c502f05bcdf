"""The vector env against Gymnasium's own SyncVectorEnv of single envs: copies, info layout, reset masks."""

import gymnasium as gym
import numpy as np
import pytest

import lanenav_gym
from lanenav_gym.envs import LaneNavEnv, LaneNavVectorEnv
from lanenav_gym.errors import ConfigError

KW = dict(start_offset_m=0.8, start_heading_rad=0.2, random_start=True, laps=1, max_time_s=0.5,
          robot=lanenav_gym.robot.DiffDriveParams(wheel_noise_std_mps=0.05))
N = 3


def _sync():
    return gym.vector.SyncVectorEnv([lambda: LaneNavEnv(**KW) for _ in range(N)],
                                    autoreset_mode=gym.vector.AutoresetMode.NEXT_STEP)


def _assert_infos_equal(ours, ref, where):
    assert set(ours) == set(ref), f"{where}: keys {sorted(set(ours) ^ set(ref))} differ"
    for key, val in ref.items():
        if isinstance(val, dict):
            _assert_infos_equal(ours[key], val, f"{where}/{key}")
        else:
            np.testing.assert_array_equal(ours[key], val, err_msg=f"{where}/{key}")


def _actions(steps, seed=0):
    rng = np.random.default_rng(seed)
    return np.stack([np.column_stack([rng.uniform(0.6, 1.75, steps), rng.uniform(-0.4, 0.4, steps)])
                     for _ in range(N)], axis=1)


def test_step_returns_copies_not_views():
    venv = LaneNavVectorEnv(N, **KW)
    obs, info0 = venv.reset(seed=1)
    s0 = info0["s"].copy()
    out = venv.step(np.tile([1.5, 0.1], (N, 1)))
    kept = [x.copy() for x in out[:4]]
    infos = out[4]
    s1, pose1, prog1 = infos["s"].copy(), infos["pose"].copy(), infos["reward_terms"]["progress"].copy()
    venv.step(np.tile([1.5, 0.1], (N, 1)))
    for a, b in zip(out[:4], kept):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(info0["s"], s0)
    np.testing.assert_array_equal(infos["s"], s1)
    np.testing.assert_array_equal(infos["pose"], pose1)
    np.testing.assert_array_equal(infos["reward_terms"]["progress"], prog1)
    assert not np.array_equal(s1, venv.sim.s)  # the robots did move on


def test_infos_match_sync_vector_env_of_single_envs():
    steps = 60  # time limit 0.5 s = 25 steps: two autoresets per row
    acts = _actions(steps)
    ours, ref = LaneNavVectorEnv(N, **KW), _sync()
    o1, i1 = ours.reset(seed=3)
    o2, i2 = ref.reset(seed=3)
    np.testing.assert_array_equal(o1, o2)
    _assert_infos_equal(i1, i2, "reset")
    for k in range(steps):
        a = ours.step(acts[k])
        b = ref.step(acts[k])
        for x, y, name in zip(a[:4], b[:4], ("obs", "reward", "terminated", "truncated")):
            np.testing.assert_array_equal(x, y, err_msg=f"step {k} {name}")
        _assert_infos_equal(a[4], b[4], f"step {k}")


def test_reset_mask_seeds_only_masked_rows():
    acts = _actions(40, seed=1)
    mask = np.array([False, True, False])
    ours, ref, plain = LaneNavVectorEnv(N, **KW), _sync(), LaneNavVectorEnv(N, **KW)
    for env in (ours, ref, plain):
        env.reset(seed=10)
        for k in range(10):
            env.step(acts[k])
    o1, i1 = ours.reset(seed=20, options={"reset_mask": mask})
    o2, i2 = ref.reset(seed=20, options={"reset_mask": mask})
    np.testing.assert_array_equal(o1, o2)
    _assert_infos_equal(i1, i2, "masked reset")
    np.testing.assert_array_equal(i1["_s"], mask)
    # row 1 restarts exactly like a single env seeded 20 + 1
    single = LaneNavEnv(**KW)
    np.testing.assert_array_equal(o1[1], single.reset(seed=21)[0])
    for k in range(10, 40):
        a, b, c = ours.step(acts[k]), ref.step(acts[k]), plain.step(acts[k])
        np.testing.assert_array_equal(a[0], b[0], err_msg=f"step {k}")
        # rows outside the mask keep the trajectory they had without the masked reset
        np.testing.assert_array_equal(a[0][~mask], c[0][~mask], err_msg=f"step {k}")


def test_reset_errors_and_render_mode():
    venv = LaneNavVectorEnv(2)
    with pytest.raises(ConfigError, match="reset_mask"):
        venv.reset(options={"reset_msk": np.ones(2, bool)})
    with pytest.raises(ConfigError, match="reset_mask must be a bool array of shape"):
        venv.reset(options={"reset_mask": np.ones(3, bool)})
    with pytest.raises(ConfigError, match="list of 2 seeds"):
        venv.reset(seed=[1, 2, 3])
    with pytest.raises(ConfigError, match="unknown reset option 'x'"):
        LaneNavEnv().reset(options={"x": 1})
    with pytest.raises(ConfigError, match="render_mode must be one of"):
        LaneNavVectorEnv(2, render_mode="human")
    with pytest.raises(ConfigError, match="render_mode must be one of"):
        gym.make_vec("LaneNav-v0", num_envs=2, vectorization_mode="vector_entry_point", render_mode="humna")
    with pytest.raises(ConfigError, match="num_envs"):
        LaneNavVectorEnv(0)
