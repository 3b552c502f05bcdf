"""One source for each rule: track loading, the time limit, the rollout stepping rule."""

from __future__ import annotations

import numpy as np
import pytest

from lanenav_gym import tracks


def test_every_front_end_gets_its_tracks_from_tracks_load():
    from agents.sb3_vec_env import LaneNavSB3VecEnv
    from lanenav_gym.perception import scenes
    from lanenav_gym.sim import SimConfig

    assert scenes.track_by_name("ai-formula-cw") is tracks.load("ai-formula", direction="cw")
    assert scenes.track_by_name("ai-formula-3.3") is tracks.load("ai-formula", lane_width=3.3, line_width=0.2)
    assert scenes.FrameSampler(("ai-formula",), seed=0).tracks[0] is tracks.load("ai-formula")
    cfg = SimConfig(track="random", track_seed=5)
    assert LaneNavSB3VecEnv._track_for(cfg) is tracks.load("random:5")


def test_one_time_limit_formula():
    from lanenav_gym.sim import BatchSim, SimConfig
    from lanenav_gym.sim.config import default_time_limit_s
    from tuning.evaluate import sim_config
    from tuning.objective import Perturbation, Scenarios

    cfg = SimConfig(target_speed=2.0, laps=2)
    sim = BatchSim(cfg, 1)
    assert sim.max_time == cfg.time_limit_s(sim.length) == default_time_limit_s(2 * sim.length, 2.0)
    assert default_time_limit_s(60.0, 2.0) == pytest.approx(60.0 / 0.6 + 30.0, rel=1e-15)
    assert SimConfig(max_time_s=7.0).time_limit_s(100.0) == 7.0
    tr = tracks.load("ai-formula")
    tuned = sim_config(Scenarios(lap_fraction=0.25), tr, Perturbation(), 1.5)
    assert tuned.max_time_s == default_time_limit_s(0.25 * tr.length, 1.5)
