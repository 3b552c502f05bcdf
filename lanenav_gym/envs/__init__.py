"""Gymnasium front ends of the simulation core."""

from lanenav_gym.envs.lanenav import LaneNavEnv, LaneNavVectorEnv

__all__ = ["LaneNavEnv", "LaneNavVectorEnv"]
