"""Lap metrics: the thesis's eight metrics (method.md section 4) plus what the thesis lacks.

Definitions (per robot, over the steps until the episode ended):

- ``completion_time_s``: time to complete the laps [s] (None if not completed).
- ``mean_speed_mps``: distance driven / time [m/s].
- ``mean_abs_yaw_rate_radps``: mean |omega| [rad/s].
- ``mae_lateral_m``: mean |signed distance to the reference path| [m]; ``max_abs_lateral_m`` its maximum.
- ``mae_heading_rad``: mean |wrap(phi - path heading)| [rad].
- ``speed_std_mps``: standard deviation of v (the thesis's "RMSE v": its values are below |v_t - mean v|).
- ``speed_rmse_to_target_mps``: sqrt(mean (v - v_t)^2), reported separately.
- ``speed_deviation_pct``: (v_t - mean v) / v_t x 100.
- ``accumulated_heading_rad``: sum |delta phi| over the control steps.
- ``lane_departures``: times the robot centre left the driving lane (|e_y| > lane width / 2).
- ``v_limit_hits``, ``omega_limit_hits``, ``accel_limit_hits``: control steps at a speed / yaw-rate bound
  or with an acceleration limit acting.
- ``lines_seen_fraction``: fraction of frames with 2, 1 and 0 lane lines found.
- ``step_time_ms``: wall time per control step and robot (perception + control + simulation) [ms].
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

METRIC_KEYS = (
    "lap_completed", "completion_time_s", "mean_speed_mps", "mean_abs_yaw_rate_radps", "mae_lateral_m",
    "max_abs_lateral_m", "mae_heading_rad", "speed_std_mps", "speed_rmse_to_target_mps",
    "speed_deviation_pct", "accumulated_heading_rad", "lane_departures", "v_limit_hits",
    "omega_limit_hits", "accel_limit_hits", "lines_seen_fraction", "step_time_ms",
)

#: The thesis's metric names (tables 5.2-5.5) mapped to ours.
THESIS_COLUMNS = {
    "time s": "completion_time_s", "mean v": "mean_speed_mps", "mean omega": "mean_abs_yaw_rate_radps",
    "MAE lat m": "mae_lateral_m", "MAE head rad": "mae_heading_rad", "RMSE v": "speed_std_mps",
    "v dev %": "speed_deviation_pct", "accum. heading rad": "accumulated_heading_rad",
}


class LapAccumulator:
    """Running sums of the lap metrics of N robots, updated once per control step (numpy, no traces).

    Args:
        pose: (N, 3) poses at reset (for the accumulated heading).
        target_speed: v_t [m/s] (scalar or (N,)).
        dt: control period [s].
    """

    def __init__(self, pose: NDArray, target_speed: float | NDArray, dt: float) -> None:
        n = pose.shape[0]
        self.n, self.dt = n, dt
        self.v_t = np.broadcast_to(np.asarray(target_speed, dtype=float), (n,)).copy()
        self.prev_phi = pose[:, 2].copy()
        z = lambda: np.zeros(n)  # noqa: E731
        self.steps = np.zeros(n, dtype=np.int64)
        self.sum_v, self.sum_v2, self.sum_dv2, self.sum_abs_w = z(), z(), z(), z()
        self.sum_abs_e, self.max_abs_e, self.sum_abs_psi, self.sum_dphi = z(), z(), z(), z()
        self.departures = np.zeros(n, dtype=np.int64)
        self.was_in_lane = np.ones(n, dtype=bool)
        self.hits = np.zeros((n, 3), dtype=np.int64)
        self.lines = np.zeros((n, 3), dtype=np.int64)  # frames with 0, 1, 2 lines
        self.completed = np.zeros(n, dtype=bool)
        self.completion_time = np.full(n, np.nan)
        self.off_road = np.zeros(n, dtype=bool)
        self.t = z()

    def update(self, info, pose: NDArray, active: NDArray[np.bool_], laps_length: float) -> None:
        """Add one step of ``info`` (a StepInfo) for the rows in ``active``."""
        m = active
        v = info.v
        self.steps += m
        self.sum_v += np.where(m, np.abs(v), 0.0)
        self.sum_v2 += np.where(m, v * v, 0.0)
        self.sum_dv2 += np.where(m, (v - self.v_t) ** 2, 0.0)
        self.sum_abs_w += np.where(m, np.abs(info.omega), 0.0)
        ae = np.abs(info.e_y)
        self.sum_abs_e += np.where(m, ae, 0.0)
        self.max_abs_e = np.where(m, np.maximum(self.max_abs_e, ae), self.max_abs_e)
        self.sum_abs_psi += np.where(m, np.abs(info.e_psi), 0.0)
        phi = pose[:, 2]
        self.sum_dphi += np.where(m, np.abs(phi - self.prev_phi), 0.0)
        self.prev_phi = np.where(m, phi, self.prev_phi)
        in_lane = info.in_lane
        self.departures += m & self.was_in_lane & ~in_lane
        self.was_in_lane = np.where(m, in_lane, self.was_in_lane)
        self.hits += m[:, None] & np.stack((info.v_limit, info.omega_limit, info.accel_limit), axis=1)
        self.lines[np.flatnonzero(m), np.clip(info.lines_seen[m], 0, 2)] += 1
        done_now = m & ~self.completed & (info.progress >= laps_length)
        self.completion_time = np.where(done_now, info.t, self.completion_time)
        self.completed |= done_now
        self.off_road |= m & info.off_road
        self.t = np.where(m, info.t, self.t)

    def results(self, step_time_ms: float = math.nan) -> list[dict[str, Any]]:
        """One metrics dict per robot with the keys of ``METRIC_KEYS``."""
        out = []
        for i in range(self.n):
            k = max(int(self.steps[i]), 1)
            t = max(float(self.t[i]), 1e-12)
            mean_v_time = self.sum_v[i] / k  # time-averaged speed = distance / time
            var = max(self.sum_v2[i] / k - mean_v_time ** 2, 0.0)
            lines = self.lines[i] / k
            vt = float(self.v_t[i])
            out.append({
                "lap_completed": bool(self.completed[i]),
                "completion_time_s": None if math.isnan(self.completion_time[i]) else float(self.completion_time[i]),
                "mean_speed_mps": float(self.sum_v[i] * self.dt / t),
                "mean_abs_yaw_rate_radps": float(self.sum_abs_w[i] / k),
                "mae_lateral_m": float(self.sum_abs_e[i] / k),
                "max_abs_lateral_m": float(self.max_abs_e[i]),
                "mae_heading_rad": float(self.sum_abs_psi[i] / k),
                "speed_std_mps": float(math.sqrt(var)),
                "speed_rmse_to_target_mps": float(math.sqrt(self.sum_dv2[i] / k)),
                "speed_deviation_pct": float((vt - self.sum_v[i] * self.dt / t) / vt * 100.0),
                "accumulated_heading_rad": float(self.sum_dphi[i]),
                "lane_departures": int(self.departures[i]),
                "v_limit_hits": int(self.hits[i, 0]),
                "omega_limit_hits": int(self.hits[i, 1]),
                "accel_limit_hits": int(self.hits[i, 2]),
                "lines_seen_fraction": {"2": float(lines[2]), "1": float(lines[1]), "0": float(lines[0])},
                "step_time_ms": float(step_time_ms),
                "off_road": bool(self.off_road[i]),
                "time_s": float(self.t[i]),
            })
        return out


def mean_metrics(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Average of several robots' metrics (booleans become fractions; None counts as missing)."""
    out: dict[str, Any] = {}
    for key in rows[0]:
        vals = [r[key] for r in rows]
        if isinstance(vals[0], dict):
            out[key] = {k: float(np.mean([v[k] for v in vals])) for k in vals[0]}
        else:
            num = [float(v) for v in vals if v is not None]
            out[key] = float(np.mean(num)) if num else None
    return out
