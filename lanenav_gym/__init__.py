"""lanenav_gym: vision-based lane navigation of a differential-drive robot (Honda AI Formula).

Importing this package registers ``LaneNav-v0`` with Gymnasium; it loads no torch, cvxpy, OpenCV or
stable-baselines3 (those are imported lazily where needed).

Example:
    >>> import gymnasium as gym, lanenav_gym
    >>> env = gym.make("LaneNav-v0", target_speed=2.0)
    >>> obs, info = env.reset(seed=0)
    >>> obs.shape
    (11,)
"""

from __future__ import annotations

from gymnasium.envs.registration import register, registry

from lanenav_gym import tracks
from lanenav_gym.errors import ConfigError, LanenavError, TrackError

__version__ = "0.1.0"

if "LaneNav-v0" not in registry:
    register(
        id="LaneNav-v0",
        entry_point="lanenav_gym.envs.lanenav:LaneNavEnv",
        vector_entry_point="lanenav_gym.envs.lanenav:LaneNavVectorEnv",
        disable_env_checker=False,
    )

__all__ = ["ConfigError", "LanenavError", "TrackError", "__version__", "tracks"]
