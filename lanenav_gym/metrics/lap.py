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
from numba import njit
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


# columns of LapAccumulator.sums (floats) and .counts (ints)
_SV, _SV2, _SDV2, _SW, _SE, _ME, _SPSI, _SDPHI, _PPHI, _T, _TDONE = range(11)
_NSTEP, _DEP, _INLANE, _HV, _HW, _HA, _L0, _L1, _L2, _DONE, _OFF = range(11)


class LapAccumulator:
    """Running sums of the lap metrics of N robots, updated once per control step (compiled, no traces).

    Args:
        pose: (N, 3) poses at reset (for the accumulated heading).
        target_speed: v_t [m/s] (scalar or (N,)).
        dt: control period [s].
    """

    def __init__(self, pose: NDArray, target_speed: float | NDArray, dt: float) -> None:
        n = pose.shape[0]
        self.n, self.dt = n, dt
        self.v_t = np.broadcast_to(np.asarray(target_speed, dtype=float), (n,)).copy()
        self.sums = np.zeros((n, 11))
        self.sums[:, _PPHI] = pose[:, 2]
        self.sums[:, _TDONE] = np.nan
        self.counts = np.zeros((n, 11), dtype=np.int64)
        self.counts[:, _INLANE] = 1

    def update(self, info, pose: NDArray, active: NDArray[np.bool_], laps_length: float) -> None:
        """Add one step of ``info`` (a StepInfo) for the rows in ``active``."""
        _update_kernel(self.sums, self.counts, self.v_t, active, info.v, info.omega, info.e_y, info.e_psi,
                       pose[:, 2], info.in_lane, info.v_limit, info.omega_limit, info.accel_limit,
                       info.lines_seen, info.progress, info.t, info.off_road, laps_length)

    @property
    def completed(self) -> NDArray[np.bool_]:
        """(N,) bool: the laps were completed."""
        return self.counts[:, _DONE].astype(bool)

    def results(self, step_time_ms: float = math.nan) -> list[dict[str, Any]]:
        """One metrics dict per robot with the keys of ``METRIC_KEYS``."""
        out = []
        for i in range(self.n):
            sm, ct = self.sums[i], self.counts[i]
            k = max(int(ct[_NSTEP]), 1)
            t = max(float(sm[_T]), 1e-12)
            mean_v_time = sm[_SV] / k  # time-averaged speed = distance / time
            var = max(sm[_SV2] / k - mean_v_time ** 2, 0.0)
            vt = float(self.v_t[i])
            mean_v = float(sm[_SV] * self.dt / t)
            done_t = float(sm[_TDONE])
            out.append({
                "lap_completed": bool(ct[_DONE]),
                "completion_time_s": None if math.isnan(done_t) else done_t,
                "mean_speed_mps": mean_v,
                "mean_abs_yaw_rate_radps": float(sm[_SW] / k),
                "mae_lateral_m": float(sm[_SE] / k),
                "max_abs_lateral_m": float(sm[_ME]),
                "mae_heading_rad": float(sm[_SPSI] / k),
                "speed_std_mps": float(math.sqrt(var)),
                "speed_rmse_to_target_mps": float(math.sqrt(sm[_SDV2] / k)),
                "speed_deviation_pct": float((vt - mean_v) / vt * 100.0),
                "accumulated_heading_rad": float(sm[_SDPHI]),
                "lane_departures": int(ct[_DEP]),
                "v_limit_hits": int(ct[_HV]),
                "omega_limit_hits": int(ct[_HW]),
                "accel_limit_hits": int(ct[_HA]),
                "lines_seen_fraction": {"2": ct[_L2] / k, "1": ct[_L1] / k, "0": ct[_L0] / k},
                "step_time_ms": float(step_time_ms),
                "off_road": bool(ct[_OFF]),
                "time_s": float(sm[_T]),
            })
        return out


@njit(cache=True, nogil=True, error_model="numpy")
def _update_kernel(sums, counts, v_t, active, v, omega, e_y, e_psi, phi, in_lane, v_lim, w_lim, a_lim, lines,
                   progress, t, off_road, goal):  # pragma: no cover - compiled
    for i in range(sums.shape[0]):
        if not active[i]:
            continue
        sm = sums[i]
        ct = counts[i]
        ct[_NSTEP] += 1
        sm[_SV] += abs(v[i])
        sm[_SV2] += v[i] * v[i]
        sm[_SDV2] += (v[i] - v_t[i]) ** 2
        sm[_SW] += abs(omega[i])
        ae = abs(e_y[i])
        sm[_SE] += ae
        if ae > sm[_ME]:
            sm[_ME] = ae
        sm[_SPSI] += abs(e_psi[i])
        sm[_SDPHI] += abs(phi[i] - sm[_PPHI])
        sm[_PPHI] = phi[i]
        if ct[_INLANE] == 1 and not in_lane[i]:
            ct[_DEP] += 1
        ct[_INLANE] = 1 if in_lane[i] else 0
        ct[_HV] += v_lim[i]
        ct[_HW] += w_lim[i]
        ct[_HA] += a_lim[i]
        ln = min(max(lines[i], 0), 2)
        ct[_L0 + ln] += 1
        if ct[_DONE] == 0 and progress[i] >= goal:
            ct[_DONE] = 1
            sm[_TDONE] = t[i]
        if off_road[i]:
            ct[_OFF] = 1
        sm[_T] = t[i]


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
