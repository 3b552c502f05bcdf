"""Course zones from the markings of ai-formula (course.md): dashed stretch, zebra, junctions."""

import numpy as np

from lanenav_gym import tracks
from lanenav_gym.metrics.zones import ZONES, course_zones, events_by_zone


def test_ai_formula_zones():
    tr = tracks.load("ai-formula")
    z = lambda s: ZONES[int(course_zones(tr, np.array([s]))[0])]  # noqa: E731
    assert z(150.0) != "solid" and z(180.0) == "dashed"      # the dashed centre line (136.0 -> 228.25)
    assert z(235.0) == "zebra" and z(222.5) == "zebra"      # Z1 at 233.82 and the 12 m before it
    assert z(221.0) != "zebra" and z(238.0) != "zebra"
    assert z(10.0) == "junction"                            # J1, dotted inner edge 7.0 -> 17.0
    assert z(100.0) == "solid"


def test_events_by_zone_counts():
    tr = tracks.load("ai-formula")
    s = np.array([100.0, 180.0, 181.0, 235.0])
    trace = {"s": s, "e_y": np.array([0.0, 2.0, 0.0, 0.0]), "v_limit": np.array([0, 1, 1, 0]),
             "omega_limit": np.zeros(4), "accel_limit": np.zeros(4), "lines_seen": np.array([2, 1, 2, 0])}
    ev = events_by_zone(tr, trace)
    assert ev["dashed"]["v_limit_hits"] == 2 and ev["dashed"]["lane_departures"] == 1
    assert ev["zebra"]["frames_lt2_lines"] == 1 and ev["solid"]["steps"] == 1
