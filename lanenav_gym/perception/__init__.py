"""Perception stages: ground truth (preset mode) and the vision pipeline (vision mode)."""

from lanenav_gym.perception.base import GroundTruthPerception, PerceptionResult, PerceptionStage

__all__ = ["GroundTruthPerception", "PerceptionResult", "PerceptionStage"]
