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
    env = LaneNavEnv(profile="ideal", target_speed=1.5, v_min=0.0)
    follow = agents.make("thesis")
    r_follow = episode_return(env, lambda o: follow.act(o))
    r_still = episode_return(env, lambda o: np.array([0.0, 0.0]))
    r_circle = episode_return(env, lambda o: np.array([1.0, 0.4]))
    k = iter(range(10**9))
    r_zigzag = episode_return(env, lambda o: np.array([1.5, 0.4 if (next(k) // 25) % 2 else -0.4]))
    assert r_still <= 0.0
    assert r_follow > 0.7 * 1500  # about 1 per step at the target speed, less its speed penalty (+9 %)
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
    assert info["reward_terms"]["speed"] < -0.3  # |1.75 - 1.5| / 1.5 * 2 = 0.33


def _lap(env, policy, transform=lambda o: o):
    """Return, MAE lateral [m] and mean speed [m/s] of one lap (seed 0)."""
    obs, _ = env.reset(seed=0)
    policy.reset()
    total, ey, v = 0.0, [], []
    while True:
        obs, r, term, trunc, info = env.step(policy.act(transform(obs)))
        total += r
        ey.append(abs(info["lateral_error"]))
        v.append(info["v"])
        if term or trunc:
            assert info["lap_completed"]
            return total, float(np.mean(ey)), float(np.mean(v))


def test_lap_return_ranks_lane_keeping_and_speed_tracking_like_the_lap_metrics():
    """pure pursuit (on the line, at v_t) > thesis (0.06 m off, +9 % fast) > a speeding pure pursuit
    (v = 1.2 v_t) > an offset pure pursuit (0.5 m off centre): the order of their lap metrics."""
    from lanenav_gym.sim.obs import OBS_A_Y, OBS_B_Y, OBS_C_Y, OBS_VT

    vt = 1.5
    env = LaneNavEnv(profile="ideal", target_speed=vt, v_max_offset=1.0)  # room for the speeding policy

    def speeding(o):
        o = o.copy()
        o[OBS_VT] *= 1.2
        return o

    def offset(o):
        o = o.copy()
        o[[OBS_A_Y, OBS_B_Y, OBS_C_Y]] += 0.5   # aim 0.5 m left of the centre line
        return o

    runs = {"pure-pursuit": _lap(env, agents.make("pure-pursuit")),
            "thesis": _lap(env, agents.make("thesis")),
            "speeding": _lap(env, agents.make("pure-pursuit"), speeding),
            "offset": _lap(env, agents.make("pure-pursuit"), offset)}
    ret = {k: r[0] for k, r in runs.items()}
    lat = {k: r[1] for k, r in runs.items()}
    dev = {k: abs(r[2] - vt) / vt for k, r in runs.items()}
    # the metrics behind the order
    assert lat["pure-pursuit"] < lat["thesis"] < 0.1 < 0.4 < lat["offset"]
    assert lat["speeding"] < 0.01 and dev["speeding"] > 0.15 > dev["thesis"] > dev["pure-pursuit"]
    assert ret["pure-pursuit"] > ret["thesis"] > ret["speeding"] > ret["offset"], ret


def test_progress_is_capped_at_the_target_speed():
    env = LaneNavEnv(profile="ideal", target_speed=1.0, v_max_offset=1.0, initial_speed=2.0)
    env.reset(seed=0)
    for _ in range(5):
        _, _, _, _, info = env.step(np.array([2.0, 0.0]))
    assert info["reward_terms"]["progress"] == 1.0
