"""Course zones from the markings of ai-formula (course.md): dashed stretch, zebra, junctions."""

import numpy as np
import pytest

from lanenav_gym import tracks
from lanenav_gym.metrics.zones import ZEBRA_LEAD_M, ZONES, course_zones, events_by_zone


def _stations(tr):
    """Stations [m] read from the track's marking data (no hard-coded course numbers)."""
    half = tr.lane_width / 2
    dash = next(ln for ln in tr.markings.lines if ln.pattern == "dashed")
    jun = sorted((ln.s_start, ln.s_end) for ln in tr.markings.lines
                 if ln.pattern == "dotted" and ln.offset_m == pytest.approx(half))
    (z,) = tr.markings.zebras
    solid = next(ln for ln in tr.markings.lines
                 if ln.pattern == "solid" and ln.offset_m == pytest.approx(-half))
    return dash, jun, z, solid


@pytest.mark.parametrize("name", ["ai-formula", "ai-formula-v1"])
def test_ai_formula_zones(name):
    tr = tracks.load(name)
    dash, jun, z, solid = _stations(tr)
    zone = lambda s: ZONES[int(course_zones(tr, np.array([s]))[0])]  # noqa: E731
    assert zone(dash.s_start + 0.3 * (dash.s_end - dash.s_start)) == "dashed"
    assert zone(z.s_start + 1.0) == "zebra" and zone(z.s_start - ZEBRA_LEAD_M + 0.5) == "zebra"
    assert zone(0.5 * (jun[0][0] + jun[0][1])) == "junction"            # J1, dotted inner edge on S_W
    assert zone(solid.s_end - 1.0) == "solid"              # the solid centre line before S_E's gap
    assert zone(0.5 * (solid.s_end + dash.s_start)) == "no line"        # the 4 m gap between solid and dashed


def test_events_by_zone_counts():
    tr = tracks.load("ai-formula")
    dash, _, z, solid = _stations(tr)
    mid = 0.5 * (dash.s_start + dash.s_end)
    s = np.array([solid.s_end - 1.0, mid, mid + 1.0, z.s_start + 1.0])
    trace = {"s": s, "e_y": np.array([0.0, 2.0, 0.0, 0.0]), "v_limit": np.array([0, 1, 1, 0]),
             "omega_limit": np.zeros(4), "accel_limit": np.zeros(4), "lines_seen": np.array([2, 1, 2, 0])}
    ev = events_by_zone(tr, trace)
    assert ev["dashed"]["v_limit_hits"] == 2 and ev["dashed"]["lane_departures"] == 1
    assert ev["zebra"]["frames_lt2_lines"] == 1 and ev["solid"]["steps"] == 1
