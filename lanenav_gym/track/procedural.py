"""Procedural random tracks: smooth closed loops from perturbed polar control points.

A periodic interpolating cubic spline goes through ``n`` control points at jittered angles and radii,
is scaled to the target length, and is accepted only if its minimum curve radius is >= ``min_radius_m``
and no two branches come closer than ``2 * road_half_width_m + 1`` m (no self-intersection, road edges
do not overlap); otherwise new control points are drawn from the same seeded generator, so a seed always
gives the same track.
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np

from lanenav_gym.errors import ConfigError, TrackError
from lanenav_gym.track.core import Track
from lanenav_gym.track.geometry import find_self_intersection, min_branch_clearance, resample_closed_spline
from lanenav_gym.track.lanes import check_lane_options, check_option, lane_track

__all__ = ["random_track", "LENGTH_RANGE_M"]

LENGTH_RANGE_M = (300.0, 800.0)


def random_track(seed: int, *, min_radius_m: float = 10.0, length_m: float | None = None,
                 n_control: int | None = None, jitter: float = 0.35, lane_width: float = 3.5,
                 line_width: float = 0.15, road_half_width_m: float = 3.0,
                 centre_line: Literal["solid", "dashed"] = "solid", ds: float = 0.1,
                 max_tries: int = 500) -> Track:
    """A seeded random closed lane track (CCW), name ``"random:<seed>"``.

    Args:
        seed: integer >= 0; the same seed and options give an identical track.
        min_radius_m: minimum radius of curvature of the reference [m], 3..100.
        length_m: target lap [m] (None: drawn uniformly from 300..800 m), 100..5000.
        n_control: control points (None: drawn from 8..14), 5..40.
        jitter: relative radial perturbation of the control points, 0..0.6.
        road_half_width_m: road edge distance each side [m] (> lane_width/2).
        centre_line: "solid" or "dashed" line at -lane_width/2 (left line always solid).
    Raises:
        ConfigError for bad options; TrackError if no valid track was found in max_tries draws.
    """
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ConfigError(f"random track seed must be an int >= 0, got {seed!r}")
    check_lane_options("random track", lane_width, line_width, centre_line, ds)
    check_option("random track", "min_radius_m", min_radius_m, 3.0, 100.0, "m")
    check_option("random track", "length_m", length_m, 100.0, 5000.0, "m", optional=True)
    check_option("random track", "n_control", n_control, 5, 40, kind="int", optional=True)
    check_option("random track", "jitter", jitter, 0.0, 0.6)
    check_option("random track", "road_half_width_m", road_half_width_m, 0.5 * lane_width, 20.0, "m",
                 lo_open=True)
    check_option("random track", "max_tries", max_tries, 1, 10000, kind="int")
    n_control = None if n_control is None else int(n_control)
    max_tries = int(max_tries)

    rng = np.random.default_rng(int(seed))
    clearance = 2.0 * road_half_width_m + 1.0
    for _ in range(max_tries):
        target = float(rng.uniform(*LENGTH_RANGE_M)) if length_m is None else float(length_m)
        n = int(rng.integers(8, 15)) if n_control is None else n_control
        ang = 2.0 * math.pi * (np.arange(n) + rng.uniform(-0.3, 0.3, n)) / n
        rad = 1.0 + rng.uniform(-jitter, jitter, n)
        pts = np.column_stack([rad * np.cos(ang), rad * np.sin(ang)])
        if find_self_intersection(pts) is not None:
            continue
        try:
            unit = resample_closed_spline(pts, 2.0 * math.pi / 2000.0, 0.0)   # ~2000 samples at unit size
        except ValueError:
            continue
        scale = target / unit.length
        if np.abs(unit.curvature).max() / scale > 1.0 / min_radius_m:
            continue
        coarse_xy = unit.xy * scale
        if find_self_intersection(coarse_xy) is not None:
            continue
        if min_branch_clearance(coarse_xy, target, clearance) < clearance:
            continue
        res = resample_closed_spline(pts * scale, ds, 0.0)
        if np.abs(res.curvature).max() > 1.0 / min_radius_m:
            continue
        return lane_track(f"random:{int(seed)}", res, lane_width=float(lane_width),
                          line_width=float(line_width), centre_line=centre_line,
                          road_left=float(road_half_width_m), road_right=float(road_half_width_m),
                          source=f"procedural random_track(seed={int(seed)})")
    raise TrackError(f"random track seed {seed}: no track with min radius >= {min_radius_m} m and "
                     f"clearance >= {clearance} m found in {max_tries} draws (relax min_radius_m or jitter)")
