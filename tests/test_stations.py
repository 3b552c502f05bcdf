"""Wrap-around station intervals: one rule (lanenav_gym.track.stations) for markings, zones, scenes, render."""

import numpy as np

from lanenav_gym import tracks
from lanenav_gym.track.stations import ZEBRA_LEAD_M, in_interval, span_length, unwrap_interval


def test_interval_rule():
    L = 100.0
    s = np.array([-5.0, 0.0, 5.0, 10.0, 90.0, 95.0, 99.9, 150.0, 195.0])
    np.testing.assert_array_equal(in_interval(s, 90.0, 10.0, L),  # wraps through 0, half-open
                                  [True, True, True, False, True, True, True, False, True])
    np.testing.assert_array_equal(in_interval(s, 20.0, 20.0, L), np.ones(s.size, bool))  # equal ends: the loop
    assert span_length(90.0, 10.0, L) == 20.0 and span_length(3.0, 3.0, L) == L
    assert unwrap_interval(90.0, 10.0, L) == (90.0, 110.0) and unwrap_interval(-10.0, 5.0, L) == (90.0, 105.0)
    assert unwrap_interval(3.0, 3.0, L) == (3.0, 103.0)


def test_one_zebra_lead_for_zones_and_scene_tags():
    from lanenav_gym.metrics.zones import ZONES, course_zones
    from lanenav_gym.perception.evaluate import scene_conditions

    tr = tracks.load("ai-formula")
    z = tr.markings.zebras[0]
    for before in (0.5 * ZEBRA_LEAD_M, ZEBRA_LEAD_M - 0.5, -1.0):  # in the lead, and on the crossing
        s = (z.s_start - before) % tr.length
        assert ZONES[int(course_zones(tr, np.array([s]))[0])] == "zebra"
        assert "zebra" in scene_conditions(tr, s, {})
    s = (z.s_start - ZEBRA_LEAD_M - 0.5) % tr.length
    assert ZONES[int(course_zones(tr, np.array([s]))[0])] != "zebra"
    assert "zebra" not in scene_conditions(tr, s, {})
