"""The batched simulation core (one physics for every front end)."""

from lanenav_gym.sim.config import RewardWeights, SimConfig
from lanenav_gym.sim.core import BatchSim, StepInfo
from lanenav_gym.sim.obs import OBS_NAMES, OBS_SIZE
from lanenav_gym.sim.timing import SensorParams, TimingParams

__all__ = ["BatchSim", "OBS_NAMES", "OBS_SIZE", "RewardWeights", "SensorParams", "SimConfig", "StepInfo",
           "TimingParams"]
