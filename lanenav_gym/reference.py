"""The thesis's reported results (tables 5.2-5.5), for side-by-side comparison with reproductions.

Columns: completion time [s], mean v [m/s], mean |omega| [rad/s], MAE lateral [m], MAE heading [rad],
"RMSE v" [m/s] (the standard deviation of v, see lanenav_gym.metrics), speed deviation [%],
accumulated heading [rad]. "proposed" is the thesis's controller, "comparative" Huang et al. 2009.
"""

from __future__ import annotations

COLUMNS = ("completion_time_s", "mean_speed_mps", "mean_abs_yaw_rate_radps", "mae_lateral_m",
           "mae_heading_rad", "speed_std_mps", "speed_deviation_pct", "accumulated_heading_rad")

#: (table, mode, v_t, controller) -> values in COLUMNS order
THESIS_RESULTS: dict[tuple[str, str, float, str], tuple[float, ...]] = {
    ("5.2", "preset", 1.5, "proposed"): (183.60, 1.45, 0.032, 0.20, 0.069, 0.014, 3.33, 7.43),
    ("5.2", "preset", 1.5, "comparative"): (191.70, 1.35, 0.035, 1.13, 0.31, 0.090, 10.00, 19.71),
    ("5.3", "preset", 2.0, "proposed"): (136.60, 1.93, 0.042, 0.26, 0.079, 0.013, 3.50, 7.83),
    ("5.3", "preset", 2.0, "comparative"): (148.90, 1.80, 0.062, 0.49, 0.11, 0.15, 10.00, 8.22),
    ("5.4", "vision", 1.5, "proposed"): (206.54, 1.35, 0.037, 0.51, 0.15, 0.091, 10.00, 20.36),
    ("5.4", "vision", 1.5, "comparative"): (207.00, 1.31, 0.038, 0.61, 0.23, 0.13, 12.67, 26.02),
    ("5.5", "vision", 2.0, "proposed"): (165.25, 1.70, 0.046, 0.68, 0.20, 0.51, 15.00, 28.64),
    ("5.5", "vision", 2.0, "comparative"): (185.51, 1.51, 0.037, 0.99, 0.29, 0.70, 23.50, 31.61),
}

#: our controller names -> the thesis's row names
THESIS_ROW = {"thesis": "proposed", "thesis-as-printed": "proposed", "huang2009": "comparative",
              "huang2009-as-printed": "comparative"}


def thesis_row(mode: str, v_t: float, controller: str) -> dict[str, float] | None:
    """The thesis's values for a (mode, speed, controller), or None if the thesis has no such row."""
    name = THESIS_ROW.get(controller)
    for (table, m, v, c), vals in THESIS_RESULTS.items():
        if m == mode and abs(v - v_t) < 1e-9 and c == name:
            return dict(zip(COLUMNS, vals), table=table)
    return None
