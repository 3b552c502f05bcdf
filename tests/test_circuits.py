"""Every built-in circuit: a lap at 2.0 m/s with the default controller, without leaving the road.

On the exact robot (`ideal`): this checks the circuits' geometry and the core, not the controller's
robustness (under `field` the thesis gains leave the road on tight circuits at 2.0 m/s; README, "Gains for
the real robot")."""

import pytest

import agents
from lanenav_gym import tracks
from lanenav_gym.sim import SimConfig
from lanenav_gym.sim.rollout import run_episodes


@pytest.mark.slow
@pytest.mark.parametrize("name", tracks.names())
def test_lap_at_2mps_without_leaving_the_road(name):
    roll = run_episodes(agents.make("thesis"), SimConfig(track=name, target_speed=2.0, profile="ideal"), num=1, seed=0)
    m = roll.metrics[0]
    assert m["lap_completed"] and not m["off_road"], m
    assert m["lane_departures"] == 0, m
