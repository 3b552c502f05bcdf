"""Where on the course things happen: course zones from the track's markings, events counted per zone.

Zones (first match wins, by station s of the robot): ``zebra`` (from ``ZEBRA_LEAD_M`` = 12 m before a
zebra crossing to its end: the camera sees it ahead; ``lanenav_gym.track.stations``), ``no line`` (a stretch of the ego lane where one of its two lines is not
painted, e.g. the gap at a crossing), ``dashed`` (an ego-lane line is dashed), ``junction`` (an ego-lane
line is dotted: a junction mouth), ``solid`` (everything else).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from lanenav_gym.track.stations import ZEBRA_LEAD_M, in_interval, zebra_interval

__all__ = ["ZONES", "ZEBRA_LEAD_M", "course_zones", "events_by_zone"]

ZONES = ("zebra", "no line", "dashed", "junction", "solid")


def course_zones(track, s: NDArray) -> NDArray[np.int64]:
    """Zone index (into ZONES) of each station s [m]."""
    s = np.asarray(s, dtype=float) % track.length
    zone = np.full(s.shape, ZONES.index("solid"))
    half = 0.5 * float(track.lane_width)
    ego = [ln for ln in track.markings.lines if abs(abs(ln.offset_m) - half) < 0.3]
    painted = {side: np.zeros(s.shape, bool) for side in (1, -1)}
    for ln in ego:
        painted[1 if ln.offset_m > 0 else -1] |= in_interval(s, ln.s_start, ln.s_end, track.length)
    for pattern, name in (("dotted", "junction"), ("dashed", "dashed")):
        for ln in ego:
            if ln.pattern == pattern:
                zone[in_interval(s, ln.s_start, ln.s_end, track.length)] = ZONES.index(name)
    if ego:
        zone[~(painted[1] & painted[-1])] = ZONES.index("no line")
    for z in track.markings.zebras:
        zone[in_interval(s, *zebra_interval(z), track.length)] = ZONES.index("zebra")
    return zone


def events_by_zone(track, trace: dict[str, NDArray], lane_width: float | None = None) -> dict[str, dict[str, Any]]:
    """Per zone: steps, v / omega / acceleration limit hits, frames with fewer than 2 lines seen, lane
    departures (entries into |e_y| > lane width / 2), and mean |e_y| [m]."""
    zone = course_zones(track, trace["s"])
    half = 0.5 * float(lane_width if lane_width is not None else track.lane_width)
    out_lane = np.abs(trace["e_y"]) > half
    entries = out_lane & ~np.concatenate([[False], out_lane[:-1]])
    res: dict[str, dict[str, Any]] = {}
    for k, name in enumerate(ZONES):
        m = zone == k
        n = int(m.sum())
        if n == 0:
            continue
        res[name] = {
            "steps": n,
            "v_limit_hits": int(np.sum(trace["v_limit"][m])),
            "omega_limit_hits": int(np.sum(trace["omega_limit"][m])),
            "accel_limit_hits": int(np.sum(trace["accel_limit"][m])),
            "frames_lt2_lines": int(np.sum(np.asarray(trace["lines_seen"])[m] < 2)),
            "lane_departures": int(np.sum(entries[m])),
            "mae_lateral_m": float(np.mean(np.abs(trace["e_y"][m]))),
        }
    return res
