"""The reward does not pay for standing still or circling (scripted policies)."""

import numpy as np

import agents
from lanenav_gym.envs import LaneNavEnv


def episode_return(env, policy, steps=1500, seed=0):
    obs, _ = env.reset(seed=seed)
    total = 0.0
    for _ in range(steps):
        obs, r, term, trunc, _ = env.step(policy(obs))
        total += r
        if term or trunc:
            break
    return total


def test_following_beats_standing_still_and_circling():
    env = LaneNavEnv(target_speed=1.5, v_min=0.0)
    follow = agents.make("thesis")
    r_follow = episode_return(env, lambda o: follow.act(o))
    r_still = episode_return(env, lambda o: np.array([0.0, 0.0]))
    r_circle = episode_return(env, lambda o: np.array([1.0, 0.4]))
    k = iter(range(10**9))
    r_zigzag = episode_return(env, lambda o: np.array([1.5, 0.4 if (next(k) // 25) % 2 else -0.4]))
    assert r_still <= 0.0
    assert r_follow > 0.8 * 1500  # about 1 per step at the target speed
    assert r_circle < 0.1 * r_follow
    assert r_zigzag < r_follow


def test_reward_terms_sum_to_reward():
    env = LaneNavEnv(target_speed=1.5, start_offset_m=1.0)
    env.reset(seed=3)
    for _ in range(20):
        _, r, _, _, info = env.step(np.array([1.5, 0.1]))
        assert abs(sum(info["reward_terms"].values()) - r) < 1e-9


def test_optional_speed_term_penalises_speeding():
    from lanenav_gym.sim import RewardWeights

    env = LaneNavEnv(profile="ideal", target_speed=1.5, reward=RewardWeights(speed=2.0), initial_speed=1.5)
    env.reset(seed=0)
    _, _, _, _, info = env.step(np.array([1.5, 0.0]))
    assert abs(info["reward_terms"]["speed"]) < 1e-3
    for _ in range(100):
        _, _, _, _, info = env.step(np.array([1.75, 0.0]))
    assert info["reward_terms"]["speed"] < -0.04  # ((1.75 - 1.5) / 1.5)^2 * 2 = 0.056
