"""Lap metrics (the thesis's eight, plus completion, departures, limit hits, lines seen, step time)."""

from lanenav_gym.metrics.lap import METRIC_KEYS, THESIS_COLUMNS, LapAccumulator, mean_metrics

__all__ = ["METRIC_KEYS", "THESIS_COLUMNS", "LapAccumulator", "mean_metrics"]
