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
