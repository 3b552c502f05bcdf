"""Field fidelity of the core: ideal reproduces the old core bit for bit; actuation, delays, perception timing,
sensor noise and per-row parameters behave as documented (lanenav_gym.robot.drive, lanenav_gym.sim.timing)."""

import math
import sys
from pathlib import Path

import numpy as np
import pytest

import agents
from lanenav_gym.errors import ConfigError
from lanenav_gym.sim import BatchSim, SimConfig
from lanenav_gym.sim.config import REWARD_V0
from lanenav_gym.sim.obs import OBS_OMEGA

DATA = Path(__file__).parent / "data"


def _reference_cases():
    sys.path.insert(0, str(DATA))
    try:
        import record_ideal_reference as rec
    finally:
        sys.path.pop(0)
    return rec


@pytest.mark.parametrize("case", ["monza_thesis", "monza_lat_noise",
                                  pytest.param("vision_classical", marks=pytest.mark.slow)])
def test_ideal_profile_reproduces_the_pre_fidelity_core_bit_for_bit(case):
    """tests/data/ideal_reference.npz was recorded by record_ideal_reference.py before issue 9."""
    rec = _reference_cases()
    kw, steps = rec.CASES[case]
    ref = np.load(DATA / "ideal_reference.npz")
    out = rec.run(case, dict(kw, profile="ideal", reward=REWARD_V0), steps)  # the reward before issue 11
    for key, val in out.items():
        np.testing.assert_array_equal(val, ref[key], err_msg=key)


def _sim(num=1, **kw):
    base = dict(profile="ideal", track="monza", target_speed=1.5)
    base.update(kw)
    return BatchSim(SimConfig.from_dict(base), num)


QUIET = dict(motor_time_constant_s=0.0, max_linear_accel_mps2=1e6, max_linear_decel_mps2=1e6,
             max_angular_accel_radps2=1e6)


def test_yaw_rate_first_order_response_reaches_63_percent_at_tau():
    tau = 0.5
    sim = _sim(dt=0.01, initial_speed=1.0, robot=dict(QUIET, yaw_time_constant_s=tau, physics_dt_s=0.001))
    sim.seed(0)
    sim.reset()
    w = []
    for _ in range(100):
        _, _, _, _, info = sim.step([[1.0, 0.3]])
        w.append(float(info.omega[0]))   # true yaw rate
    t = 0.01 * np.arange(1, 101)
    np.testing.assert_allclose(w, 0.3 * (1.0 - np.exp(-t / tau)), rtol=0, atol=1e-9)
    assert abs(w[49] / 0.3 - (1 - math.exp(-1))) < 1e-9


def test_yaw_gain_bias_and_speed_gain_set_the_steady_state():
    sim = _sim(dt=0.05, initial_speed=1.0, robot=dict(QUIET, yaw_rate_gain=0.9, yaw_rate_bias_radps=0.04,
                                                          speed_gain=0.95))
    sim.seed(0)
    sim.reset()
    for _ in range(5):
        obs, _, _, _, info = sim.step([[1.0, 0.2]])
    assert abs(info.omega[0] - (0.9 * 0.2 + 0.04)) < 1e-12 and abs(info.v[0] - 0.95) < 1e-12


def test_asymmetric_linear_acceleration_limits():
    sim = _sim(dt=0.1, initial_speed=1.0, target_speed=3.0,
               robot=dict(motor_time_constant_s=0.0, max_linear_accel_mps2=2.2, max_linear_decel_mps2=1.5))
    sim.seed(0)
    sim.reset()
    v = []
    for k in range(8):
        _, _, _, _, info = sim.step([[3.25 if k < 4 else 0.6, 0.0]])
        v.append(float(info.v[0]))
    up = np.diff([1.0] + v[:4]) / 0.1
    down = np.diff(v[3:]) / 0.1
    np.testing.assert_allclose(up, 2.2, atol=1e-9)
    np.testing.assert_allclose(down, -1.5, atol=1e-9)
    assert sim.hit_counts[0, 2] == 8


def test_command_latency_shows_the_step_exactly_l_later():
    # dt 0.02 s = 2 substeps of 0.01 s; 0.05 s command latency = 5 substeps
    sim = _sim(dt=0.02, initial_speed=1.0, robot=QUIET, timing=dict(command_latency_s=0.05))
    sim.seed(0)
    sim.reset()
    v = []
    for k in range(8):
        _, _, _, _, info = sim.step([[1.5 if k >= 2 else 1.0, 0.0]])
        v.append(float(info.v[0]))
    # the step is commanded at t = 0.04 s and acts from t = 0.09 s: the period ending at 0.10 s
    np.testing.assert_allclose(v[:4], 1.0, atol=1e-12)
    np.testing.assert_allclose(v[4:], 1.5, atol=1e-12)


def test_latency_steps_is_command_latency_in_control_periods():
    traces = []
    for kw in (dict(robot={"latency_steps": 2}), dict(timing={"command_latency_s": 0.04})):
        sim = _sim(**kw)
        sim.seed(3)
        obs = sim.reset()
        pol = agents.make("thesis", dt=sim.dt)
        poses = []
        for _ in range(150):
            obs, *_ = sim.step(pol.act(obs))
            poses.append(sim.pose.copy())
        traces.append(np.array(poses))
    np.testing.assert_array_equal(traces[0], traces[1])


def test_perception_period_and_latency_deliver_the_targets_of_the_pose_l_seconds_ago():
    # captures every 0.1 s (5 control periods), released 0.2 s later; preset mode, no sensor noise
    sim = _sim(dt=0.02, timing=dict(perception_period_s=0.1, perception_latency_s=0.2))
    sim.seed(0)
    obs0 = sim.reset().copy()
    pol = agents.make("thesis", dt=0.02)
    obs = obs0
    poses, stations, observed = [], [], []
    for _ in range(60):
        obs, *_ = sim.step(pol.act(obs))
        poses.append(sim.pose[0].copy())
        stations.append(float(sim.s[0]))
        observed.append(obs[0, :6].copy())
    for j in range(60):
        t = 0.02 * (j + 1)
        newest = math.floor(round((t - 0.2) / 0.1, 9))      # index of the newest released capture
        if newest < 1:
            np.testing.assert_array_equal(observed[j], obs0[0, :6])     # reset observation until then
            continue
        k = 5 * newest - 1                                   # the step that ended at that capture
        exp = sim.track.lookahead_points(poses[k][None], np.array([stations[k]]), sim.cfg.lookahead_m)
        np.testing.assert_array_equal(observed[j], exp.reshape(-1).astype(np.float32))


def test_gyro_noise_is_on_the_observation_only():
    sim = _sim(sensors=dict(gyro_noise_std_radps=0.05))
    sim.seed(1)
    sim.reset()
    d = []
    for _ in range(400):
        obs, _, _, _, info = sim.step([[1.5, 0.0]])
        d.append(float(obs[0, OBS_OMEGA]) - info.omega[0])
    assert 0.04 < np.std(d) < 0.06 and abs(np.mean(d)) < 0.01
    ideal = _sim()
    ideal.seed(1)
    ideal.reset()
    obs, _, _, _, info = ideal.step([[1.5, 0.1]])
    assert obs[0, OBS_OMEGA] == np.float32(info.omega[0])


def test_gnss_noise_perturbs_preset_targets_deterministically():
    def run(seed):
        sim = _sim(sensors=dict(gnss_noise_std_m=0.05, gnss_bias_std_m=0.2, heading_noise_std_rad=0.01))
        sim.seed(seed)
        obs = sim.reset()
        out = []
        for _ in range(50):
            obs, *_ = sim.step([[1.5, 0.0]])
            out.append(obs.copy())
        return np.array(out)

    a, b, c = run(4), run(4), run(5)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    clean = _sim()
    clean.seed(4)
    clean.reset()
    for _ in range(50):
        ob, *_ = clean.step([[1.5, 0.0]])
    assert np.abs(a[-1, 0, :6] - ob[0, :6]).max() > 1e-3


ROW_VALUES = {
    "robot.yaw_time_constant_s": [0.0, 0.3, 0.6],
    "robot.speed_time_constant_s": [0.0, 0.2, 0.0],
    "robot.max_linear_decel_mps2": [1.0, 1.5, 3.0],
    "robot.yaw_rate_bias_radps": [0.0, 0.02, -0.03],
    "robot.wheel_noise_std_mps": [0.0, 0.02, 0.0],
    "timing.command_latency_s": [0.0, 0.04, 0.1],
    "timing.perception_period_s": [0.0, 0.1, 0.3],
    "timing.perception_latency_s": [0.0, 0.1, 0.3],
    "sensors.gyro_noise_std_radps": [0.0, 0.01, 0.02],
    "sensors.gnss_noise_std_m": [0.0, 0.0, 0.05],
    "sensors.gnss_bias_std_m": [0.0, 0.1, 0.0],
}


def _rollout(sim, seed, steps=120):
    sim.seed(seed)
    obs = sim.reset()
    pol = agents.make("thesis", dt=sim.dt)
    out = []
    for _ in range(steps):
        obs, r, *_ = sim.step(pol.act(obs))
        out.append(np.concatenate([sim.pose.reshape(-1), obs.reshape(-1).astype(np.float64), r]))
    return np.array(out)


def test_per_row_parameters_equal_single_sims():
    batch = _sim(3, profile="field")
    batch.set_row_params(ROW_VALUES)
    np.testing.assert_array_equal(batch.row_params("timing.perception_latency_s"), [0.0, 0.1, 0.3])
    tb = _rollout(batch, 10)
    for i in range(3):
        sections: dict = {}
        for name, vals in ROW_VALUES.items():
            sec, key = name.split(".")
            sections.setdefault(sec, {})[key] = vals[i]
        one = _sim(1, profile="field", **sections)
        t1 = _rollout(one, 10 + i)
        n = 3
        pose = tb[:, 3 * i:3 * i + 3]
        obs = tb[:, 3 * n + 11 * i:3 * n + 11 * i + 11]
        rew = tb[:, 3 * n + 11 * n + i]
        np.testing.assert_array_equal(pose, t1[:, :3])
        np.testing.assert_array_equal(obs, t1[:, 3:14])
        np.testing.assert_array_equal(rew, t1[:, 14])


def test_set_row_params_validates():
    sim = _sim(2)
    with pytest.raises(ConfigError, match="did you mean robot.yaw_time_constant_s"):
        sim.set_row_params({"robot.yaw_time_constant": [0.1, 0.2]})
    with pytest.raises(ConfigError, match="timing.perception_latency_s"):
        sim.set_row_params({"timing.perception_latency_s": [0.1, -1.0]})


def test_field_batch_row_equals_single_env_seeded_seed_plus_i():
    import gymnasium as gym

    venv = gym.make_vec("LaneNav-v0", num_envs=2, vectorization_mode="vector_entry_point", profile="field")
    obs_v, _ = venv.reset(seed=7)
    env = gym.make("LaneNav-v0", profile="field", disable_env_checker=True)
    obs_1, _ = env.reset(seed=8)
    a = np.array([1.5, 0.05], dtype=np.float32)
    for _ in range(30):
        obs_v, *_ = venv.step(np.tile(a, (2, 1)))
        obs_1, *_ = env.step(a)
    np.testing.assert_array_equal(obs_v[1], obs_1)


@pytest.mark.slow
def test_vision_mode_runs_with_the_field_profile():
    sim = BatchSim(SimConfig(profile="field", track="monza", mode="vision", perception="classical",
                             sensors={"camera_yaw_offset_rad": 0.02, "frame_drop_prob": 0.2}), 2)
    sim.seed(0)
    obs0 = sim.reset().copy()
    pol = agents.make("thesis", dt=sim.dt)
    obs = obs0
    changed = False
    for _ in range(10):
        obs, _, term, trunc, info = sim.step(pol.act(obs))
        assert np.isfinite(obs).all() and not term.any()
        changed |= not np.array_equal(obs[:, :6], obs0[:, :6])
    assert changed and sim.images is not None


class _PythonGroundTruth:
    """The preset perception as a separate (Python) stage: exercises the vision-mode capture path."""

    def __init__(self):
        from lanenav_gym.perception.base import GroundTruthPerception

        self.inner = GroundTruthPerception()
        self.distances = self.inner.distances

    def reset(self, mask):
        return None

    def observe(self, track, pose, s, rngs):
        return self.inner.observe(track, pose, s, rngs)


def test_python_perception_path_batches_captures_like_the_compiled_one():
    timing = {"perception_period_s": [0.0, 0.06, 0.3], "perception_latency_s": [0.0, 0.3, 0.14]}
    quiet = {f"sensors.{k}": 0.0 for k in ("gyro_noise_std_radps", "gnss_noise_std_m", "gnss_bias_std_m", "heading_bias_rad",
                                           "heading_noise_std_rad", "target_noise_std_m", "frame_drop_prob")}
    values = {**quiet, **{f"timing.{k}": v for k, v in timing.items()}}
    cfg = SimConfig(profile="field", track="monza")
    runs = []
    for stage in (None, _PythonGroundTruth()):
        sim = BatchSim(cfg, 3, perception=stage)
        assert sim._fused == (stage is None)
        sim.set_row_params(values)
        runs.append(_rollout(sim, 2, steps=60))
    np.testing.assert_array_equal(runs[0], runs[1])
