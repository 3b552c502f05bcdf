"""Tests of the track package: ai-formula geometry and markings, TUM circuits, procedural and user tracks,
Frenet projection and lookahead points."""

from __future__ import annotations

import math
import pickle
from pathlib import Path

import numpy as np
import pytest

from lanenav_gym import tracks
from lanenav_gym.errors import ConfigError, TrackError
from lanenav_gym.track import LineMarking, Markings, StopLine, Track, ZebraCrossing
from lanenav_gym.track import ai_formula, procedural, tum
from lanenav_gym.track.geometry import find_self_intersection, min_branch_clearance, polyline_length

SHARED = Path(__file__).resolve().parents[2] / "shared" / "data"
CSV_1M = SHARED / "ai-formula" / "lane_centre_1m.csv"
if not CSV_1M.exists():                                  # CI lays shared/ beside the clone
    CSV_1M = Path("/work/shared/data/ai-formula/lane_centre_1m.csv")

README_LENGTHS = {"austin": 5507.5, "budapest": 4376.9, "catalunya": 4649.8, "hockenheim": 4569.2,
                  "ims": 4022.3, "melbourne": 5298.7, "mexicocity": 4297.2, "monza": 5790.2,
                  "moscowraceway": 4063.3, "norisring": 2295.8, "nuerburgring": 5144.1,
                  "oschersleben": 3692.3, "sakhir": 5405.7, "saopaulo": 4304.6, "sepang": 5537.4,
                  "shanghai": 5445.2, "silverstone": 5886.8, "spielberg": 4315.4, "suzuka": 5802.9,
                  "zandvoort": 4316.5}


def wrap_ds(a: np.ndarray, length: float) -> np.ndarray:
    return (np.asarray(a) + 0.5 * length) % length - 0.5 * length


@pytest.fixture(scope="module")
def af() -> Track:
    return tracks.load("ai-formula")


@pytest.fixture(scope="module")
def v1() -> Track:
    return tracks.load("ai-formula-v1")


@pytest.fixture(scope="module")
def suzuka() -> Track:
    return tracks.load("suzuka")


# ---------------------------------------------------------------- names and facade
def test_names_lists_ai_formula_and_20_circuits() -> None:
    n = tracks.names()
    assert n[:2] == ["ai-formula", "ai-formula-v1"]
    assert len(n) == 22 and len(set(n)) == 22
    assert set(n[2:]) == set(README_LENGTHS)
    assert all(x == x.lower() for x in n)


def test_load_is_case_insensitive_and_cached() -> None:
    a = tracks.load("Suzuka")
    b = tracks.load("suzuka")
    c = tracks.load("SUZUKA")
    assert a is b is c
    assert a.name == "suzuka"
    assert tracks.load("AI_Formula") is tracks.load("ai-formula")
    assert tracks.load("AI_Formula_V1") is tracks.load("ai-formula-v1") is not tracks.load("ai-formula")
    assert tracks.load("ai-formula", lane_width=3.3) is not tracks.load("ai-formula")


def test_unknown_name_lists_names_and_suggests() -> None:
    with pytest.raises(TrackError) as ei:
        tracks.load("suzka")
    msg = str(ei.value)
    assert "'suzka'" in msg and "Did you mean 'suzuka'" in msg
    for name in tracks.names():
        assert name in msg
    assert tracks.TrackError is TrackError


def test_unknown_option_is_config_error() -> None:
    with pytest.raises(ConfigError, match="lane_wdth"):
        tracks.load("ai-formula", lane_wdth=3.3)
    with pytest.raises(ConfigError, match="direction"):
        tracks.load("ai-formula", direction="up")
    with pytest.raises(ConfigError, match="lane_width"):
        tracks.load("ai-formula", lane_width=9.0)


def test_builds_are_deterministic() -> None:
    """Two builds give the same arrays (build and load times are printed by ``lanenav bench``)."""
    a, b = ai_formula.build(), ai_formula.build()
    np.testing.assert_array_equal(a.xy, b.xy)
    np.testing.assert_array_equal(a.curvature, b.curvature)
    s1, s2 = tum.load_builtin("silverstone"), tum.load_builtin("silverstone")   # the longest circuit
    np.testing.assert_array_equal(s1.xy, s2.xy)
    assert s1.length > 5000.0


# ---------------------------------------------------------------- Track basics
def test_track_is_immutable(af: Track) -> None:
    for arr in (af.s, af.xy, af.heading, af.curvature, af.road_left, af.road_right):
        assert not arr.flags.writeable
        with pytest.raises(ValueError):
            arr[0] = 1.0
    with pytest.raises(AttributeError):
        af.length = 1.0  # type: ignore[misc]


def test_pickle_round_trip(af: Track) -> None:
    b = pickle.loads(pickle.dumps(af))
    assert b.name == af.name and b.length == af.length
    np.testing.assert_array_equal(b.xy, af.xy)
    assert not b.xy.flags.writeable
    s, e, h = b.project(af.xy[:5] + 0.1, af.s[:5])
    np.testing.assert_allclose(s, af.project(af.xy[:5] + 0.1, af.s[:5])[0])


def test_track_rejects_bad_arrays() -> None:
    t = np.linspace(0, 2 * np.pi, 100, endpoint=False)
    xy = np.column_stack([np.cos(t), np.sin(t)]) * 10
    with pytest.raises(TrackError, match="shape"):
        Track("x", xy[:3], t[:3], np.zeros(3))
    bad = xy.copy()
    bad[5] = np.nan
    with pytest.raises(TrackError, match="NaN"):
        Track("x", bad, t + np.pi / 2, np.full(100, 0.1))
    with pytest.raises(TrackError, match="road_left"):
        Track("x", xy, t + np.pi / 2, np.full(100, 0.1), road_left=-1.0)
    with pytest.raises(TrackError, match="uniformly"):
        Track("x", xy[np.r_[0:50, 51:100]], (t + np.pi / 2)[np.r_[0:50, 51:100]], np.full(99, 0.1))


def test_pose_at_wraps_and_broadcasts(af: Track) -> None:
    s = np.array([0.0, 10.3, 100.0, af.length - 0.07])  # not a midpoint between samples (model seam below)
    x, y, h = af.pose_at(s)
    x2, y2, h2 = af.pose_at(s + af.length)
    # (at a midpoint between samples of different curvature the two osculating circles meet with a
    # seam of at most kappa ds^2 / 8 = 7.4e-5 m, and s, s + L may round to either side of it)
    np.testing.assert_allclose([x, y], [x2, y2], atol=1e-9)
    # the heading is unwrapped within one lap: compare modulo 2 pi
    np.testing.assert_allclose(np.angle(np.exp(1j * (h - h2))), 0.0, atol=1e-9)
    x3, y3, _ = af.pose_at(s - 2 * af.length)
    np.testing.assert_allclose([x, y], [x3, y3], atol=1e-9)
    xo, yo, _ = af.pose_at(s, 1.0)
    np.testing.assert_allclose(np.hypot(xo - x, yo - y), 1.0, atol=1e-12)
    # offset positive = left of the heading
    np.testing.assert_allclose((xo - x) * -np.sin(h) + (yo - y) * np.cos(h), 1.0, atol=1e-12)
    xa, ya, _ = af.pose_at(s, np.array([0.0, 1.0, 2.0, 3.0]))
    assert xa.shape == (4,)
    xs, ys, hs = af.pose_at(12.0)
    assert np.ndim(xs) == 0 and abs(float(ys) + 12.0) < 1e-12 and abs(float(hs) + math.pi / 2) < 1e-12


def test_sample_and_polyline(af: Track) -> None:
    s, x, y, h = af.sample(1.0, offset=1.75)
    assert len(s) == round(af.length) and s[1] == pytest.approx(1.0, abs=0.002)
    x0, y0, _ = af.pose_at(s, 1.75)
    np.testing.assert_allclose([x, y], [x0, y0])
    p = af.polyline(-1.75)
    assert p.shape == (len(af.s), 2)
    pc = af.polyline(-1.75, closed=True)
    assert pc.shape == (len(af.s) + 1, 2) and np.all(pc[0] == pc[-1])
    np.testing.assert_allclose(af.polyline(0.0), af.xy)
    np.testing.assert_allclose(af.curvature_at(af.s[100:110]), af.curvature[100:110])


# ---------------------------------------------------------------- ai-formula geometry
def _real_loop_road_centre(h: float, step: float = 0.01) -> np.ndarray:
    """course.md section 1, chained with plain numpy from its rounded numbers (no lanenav code): road
    centre from (-h, 0) heading south, W 21.0 -> R 18.5 68 deg -> diagonal 49.26 m at 22 deg below east
    -> R 18.5 112 deg -> E 39.5 -> R 18.5 90 deg -> N 45.65 -> R 18.5 90 deg."""
    segs = [(21.0, 0.0), (18.5 * math.radians(68), 1 / 18.5), (49.26, 0.0),
            (18.5 * math.radians(112), 1 / 18.5), (39.5, 0.0), (18.5 * math.pi / 2, 1 / 18.5), (45.65, 0.0), (18.5 * math.pi / 2, 1 / 18.5)]
    k = np.concatenate([np.full(int(round(ln / step)), c) for ln, c in segs])
    psi = -math.pi / 2 + np.concatenate([[0.0], np.cumsum(k[:-1] * step)]) + 0.5 * k * step   # midpoint rule
    return np.column_stack([-h + np.concatenate([[0.0], np.cumsum(np.cos(psi) * step)]),
                            np.concatenate([[0.0], np.cumsum(np.sin(psi) * step)])])


def _distances(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance [m] from each point of a to the nearest point of the dense polyline b (brute force)."""
    out = np.empty(len(a))
    for i in range(0, len(a), 500):
        d = np.hypot(a[i:i + 500, None, 0] - b[None, :, 0], a[i:i + 500, None, 1] - b[None, :, 1])
        out[i:i + 500] = d.min(axis=1)
    return out


@pytest.mark.parametrize("lane_width", [3.5, 3.3])
def test_ai_formula_road_centre_matches_the_real_loop(lane_width: float) -> None:
    tr = tracks.load("ai-formula", lane_width=lane_width)
    h = lane_width / 2
    ref = _real_loop_road_centre(h)
    assert math.hypot(*(ref[-1] - ref[0])) < 0.1                  # the rounded description nearly closes
    road = tr.polyline(-h)                                         # centre line = road centre
    err = _distances(road[::5], ref)
    assert err.mean() < 0.05 and err.max() < 0.15                  # target: < 0.5 m mean
    assert _distances(ref[::50], road).max() < 0.15                # and no part of the real loop is missed
    assert polyline_length(tr.polyline(-h)) == pytest.approx(271.6, abs=0.06)
    assert polyline_length(tr.polyline(0.0)) == pytest.approx(271.645 - 2 * math.pi * h, abs=0.01)
    box = road.max(axis=0) - road.min(axis=0)
    np.testing.assert_allclose(box, [82.7, 76.5], atol=0.06)
    # the first version is the shape that was superseded: metres off the real loop
    old = tracks.load("ai-formula-v1", lane_width=lane_width).polyline(-h)
    assert _distances(old[::5], ref).max() > 2.0


def test_ai_formula_lap_lengths_of_the_real_course() -> None:
    """course.md section 1: road centre 271.6 m, lane centres 261.2 m (inner) and 282.0 m (outer), 3.3 m."""
    tr = tracks.load("ai-formula", lane_width=3.3)
    assert tr.length == pytest.approx(261.2, abs=0.1)
    assert polyline_length(tr.polyline(-3.3)) == pytest.approx(282.0, abs=0.05)
    assert tracks.load("ai-formula", lane_width=3.3, direction="cw").length == pytest.approx(282.0, abs=0.05)


def test_ai_formula_geometry(af: Track) -> None:
    th = math.atan(18.5 / 45.65)
    assert math.degrees(th) == pytest.approx(22.06, abs=0.005)
    straights = 45.65 + 21.0 + math.hypot(45.65, 18.5) + 39.5
    assert af.length == pytest.approx(straights + 2 * math.pi * 16.75, abs=1e-9)
    assert af.ds == pytest.approx(0.1, abs=1e-3)
    assert ai_formula.line_path().closure_error() < 1e-9
    assert ai_formula.line_path(offset=-1.75).closure_error() < 1e-9
    assert af.xy[0] == pytest.approx([0.0, 0.0], abs=1e-12)
    assert af.heading[0] == pytest.approx(-math.pi / 2)
    assert af.heading[-1] - af.heading[0] == pytest.approx(2 * math.pi, abs=0.01)   # CCW, net 2 pi
    road = {t[0]: t[1] for t in ai_formula.element_table(offset=-1.75)}
    np.testing.assert_allclose([road[k] for k in ai_formula.IDS],
                               [21.0, 18.5 * (math.pi / 2 - th), 49.256, 18.5 * (math.pi / 2 + th), 39.5,
                                18.5 * math.pi / 2, 45.65, 18.5 * math.pi / 2], atol=1e-3)
    assert road["A1"] == pytest.approx(21.9, abs=0.05) and road["A2"] == pytest.approx(36.2, abs=0.05)
    lane = ai_formula.element_table()
    assert {round(c, 9) for _, _, c in lane} == {0.0, round(1 / 16.75, 9)}
    assert af.road_left[0] == pytest.approx(3.0) and af.road_right[0] == pytest.approx(6.5)
    assert af.lane_width == 3.5 and af.start_s == 0.0
    # the road centre is lane_width / 2 to the right (west) of the start
    np.testing.assert_allclose(af.pose_at(0.0, -1.75)[:2], [-1.75, 0.0], atol=1e-12)


def test_ai_formula_v1_geometry(v1: Track) -> None:
    assert v1.length == pytest.approx(265.0, abs=1e-9)
    assert v1.ds == pytest.approx(0.1)
    assert ai_formula.line_path("ai-formula-v1").closure_error() < 1e-9
    assert v1.xy[0] == pytest.approx([0.0, 0.0], abs=1e-12) and v1.heading[0] == pytest.approx(-math.pi / 2)
    tab = ai_formula.element_table("ai-formula-v1")
    starts = np.cumsum([0.0] + [t[1] for t in tab])
    np.testing.assert_allclose(starts, [0.0, 24.0, 44.77, 93.06, 125.70, 166.21, 192.92, 238.30, 265.0],
                               atol=0.006)
    assert dict((t[0], t[1]) for t in tab)["S_D"] == pytest.approx(48.291, abs=1e-3)
    assert set(np.round(np.unique(np.round(v1.curvature, 9)), 6)) == {0.0, round(1 / 17, 6)}
    box = v1.xy.max(axis=0) - v1.xy.min(axis=0)
    np.testing.assert_allclose(box, [79.4, 74.5], atol=0.05)
    assert tracks.load("ai-formula-v1", lane_width=3.3).length == pytest.approx(265.0)


def test_ai_formula_v1_matches_1m_export(v1: Track) -> None:
    """shared/data/ai-formula/lane_centre_1m.csv samples the first version (course.md section 2)."""
    d = np.loadtxt(CSV_1M, delimiter=",", comments="#")
    assert d.shape == (265, 3)
    x, y, _ = v1.pose_at(d[:, 0])
    err = np.hypot(x - d[:, 1], y - d[:, 2])
    assert err.max() < 0.01
    x, y, _ = tracks.load("ai-formula").pose_at(d[:, 0])      # and the new loop is not that shape
    assert np.hypot(x - d[:, 1], y - d[:, 2]).max() > 2.0


def test_ai_formula_matches_its_1m_export(af: Track) -> None:
    """tests/data/ai_formula_lane_centre_1m.csv: the new loop's lane centre (regression guard, 1 mm)."""
    d = np.loadtxt(Path(__file__).parent / "data" / "ai_formula_lane_centre_1m.csv", delimiter=",", comments="#")
    assert d.shape == (261, 3) and d[-1, 0] == 260.0
    x, y, _ = af.pose_at(d[:, 0])
    assert np.hypot(x - d[:, 1], y - d[:, 2]).max() < 2e-3


@pytest.mark.parametrize("offset", [1.75, 0.0, -1.75, -3.5, -5.25])
def test_offset_loop_lengths(af: Track, v1: Track, offset: float) -> None:
    """Offsetting a chain of straights and left arcs turning 2 pi shortens it by 2 pi offset."""
    assert polyline_length(af.polyline(offset)) == pytest.approx(af.length - 2 * math.pi * offset, abs=0.01)
    assert polyline_length(v1.polyline(offset)) == pytest.approx(265.0 - 2 * math.pi * offset, abs=0.01)


def _starts(variant: str = "ai-formula", lane_width: float = 3.5) -> dict[str, float]:
    tab = ai_formula.element_table(variant, lane_width)
    return dict(zip([t[0] for t in tab], np.cumsum([0.0] + [t[1] for t in tab])))


@pytest.mark.parametrize("lane_width", [3.5, 3.3])
def test_ai_formula_markings(lane_width: float) -> None:
    """course.md section 1's markings, as distances into the straights (the same on every line)."""
    tr = tracks.load("ai-formula", lane_width=lane_width, line_width=0.2)
    st, h, m = _starts("ai-formula", lane_width), lane_width / 2, tr.markings
    inner = [ln for ln in m.lines if ln.offset_m == pytest.approx(h)]
    dotted = sorted((ln.s_start, ln.s_end) for ln in inner if ln.pattern == "dotted")
    expect = [(st["S_W"] + 5.5, st["S_W"] + 15.5), (st["S_D"] + 12.73, st["S_D"] + 22.73),
              (st["S_E"] + 24.0, st["S_E"] + 34.0), (st["S_N"] + 2.0, st["S_N"] + 12.0),
              (st["S_N"] + 29.0, st["S_N"] + 39.0)]
    np.testing.assert_allclose(dotted, expect, atol=1e-9)
    assert 21.0 / 2 == pytest.approx((dotted[0][0] + dotted[0][1]) / 2)          # J1 in the middle of S_W
    assert all(ln.on_m == 1.0 and ln.off_m == 0.5 and ln.width_m == 0.30
               for ln in inner if ln.pattern == "dotted")
    assert sum((ln.s_end - ln.s_start) % tr.length for ln in inner) == pytest.approx(tr.length)
    outer = [ln for ln in m.lines if ln.offset_m == pytest.approx(-3 * h)]
    assert len(outer) == 1 and outer[0].pattern == "solid" and outer[0].s_start == outer[0].s_end
    centre = [ln for ln in m.lines if ln.offset_m == pytest.approx(-h)]
    solid = next(ln for ln in centre if ln.pattern == "solid")
    dash = next(ln for ln in centre if ln.pattern == "dashed")
    assert solid.s_start == pytest.approx(st["A4"]) and solid.s_end == pytest.approx(st["S_E"] + 8.5)
    assert dash.s_start == pytest.approx(st["S_E"] + 12.5) and dash.s_end == pytest.approx(st["S_N"] + 36.0)
    assert st["A4"] - dash.s_end == pytest.approx(9.65)                         # "then none for about 9.7 m"
    dp = tr.line_pieces(dash)
    sig = tr.line_arclength(-h)
    on = np.interp(dp[:, 1], tr.s, sig[:-1]) - np.interp(dp[:, 0], tr.s, sig[:-1])
    off = np.interp(dp[1:, 0], tr.s, sig[:-1]) - np.interp(dp[:-1, 1], tr.s, sig[:-1])
    # 92.06 m of centre line (27.0 + 29.06 on the R 18.5 corner + 36.0): 10 dashes of 5 m and a 2.06 m one
    assert len(dp) == 11 and dp[0, 0] == pytest.approx(dash.s_start)
    np.testing.assert_allclose(on[:10], 5.0, atol=0.005)
    assert on[10] == pytest.approx(27.0 + 18.5 * math.pi / 2 + 36.0 - 90.0, abs=0.01)
    np.testing.assert_allclose(off, 4.0, atol=0.005)
    (z,) = m.zebras
    assert z.s_start == pytest.approx(st["S_N"] + 41.0) and z.s_end == pytest.approx(st["S_N"] + 45.25)
    assert st["A4"] - z.s_end == pytest.approx(0.4)
    assert z.n_bars == 8 and z.d_min == pytest.approx(-3 * h + 0.125) and z.d_max == pytest.approx(h - 0.125)
    assert z.bars()[-1][1] == pytest.approx(h - 0.125)
    own, opp = sorted(m.stop_lines, key=lambda x: x.d_max, reverse=True)
    assert own.s == pytest.approx(st["S_N"] + 27.5) and (own.d_min, own.d_max) == (-h, h)
    assert opp.s == pytest.approx(z.s_end + 1.7) and (opp.d_min, opp.d_max) == (-3 * h, -h)


def test_ai_formula_v1_markings(v1: Track) -> None:
    m = v1.markings
    inner = [ln for ln in m.lines if ln.offset_m == pytest.approx(1.75)]
    dotted = [ln for ln in inner if ln.pattern == "dotted"]
    assert {(ln.s_start, ln.s_end) for ln in dotted} == {(7.0, 17.0), (57.5, 67.5), (149.7, 159.7),
                                                          (194.9, 204.9), (221.9, 231.9)}
    assert sum((ln.s_end - ln.s_start) % v1.length for ln in inner) == pytest.approx(v1.length)
    centre = [ln for ln in m.lines if ln.offset_m == pytest.approx(-1.75)]
    solid = next(ln for ln in centre if ln.pattern == "solid")
    dash = next(ln for ln in centre if ln.pattern == "dashed")
    assert solid.s_start == pytest.approx(238.30, abs=0.005) and solid.s_end == 132.0
    pieces = v1.line_pieces(solid)
    assert pieces.shape == (1, 2) and pieces[0, 1] == pytest.approx(265.0 + 132.0)
    assert dash.s_start == 136.0 and dash.s_end == pytest.approx(228.27, abs=0.03)
    dp = v1.line_pieces(dash)
    assert len(dp) == 11 and dp[0, 0] == pytest.approx(136.0)
    # 5 m dashes / 4 m gaps measured along the line itself (longer than s on the A3 arc)
    sig = v1.line_arclength(-1.75)
    on = np.interp(dp[:, 1], v1.s, sig[:-1]) - np.interp(dp[:, 0], v1.s, sig[:-1])
    np.testing.assert_allclose(on, 5.0, atol=0.005)
    off = np.interp(dp[1:, 0], v1.s, sig[:-1]) - np.interp(dp[:-1, 1], v1.s, sig[:-1])
    np.testing.assert_allclose(off, 4.0, atol=0.005)
    on_arc = (dp[:, 0] > 166.3) & (dp[:, 1] < 192.9)
    assert on_arc.any() and np.all(dp[on_arc, 1] - dp[on_arc, 0] < 4.6)
    (z,) = m.zebras
    assert (z.s_start, z.s_end, z.n_bars) == (233.82, 237.82, 8)
    assert z.d_min == pytest.approx(-5.125) and z.d_max == pytest.approx(1.625)
    assert z.gap_m == pytest.approx(0.45) and z.bars()[-1][1] == pytest.approx(1.625)
    sl = {round(x.s, 2): x for x in m.stop_lines}
    assert set(sl) == {220.42, 239.52}
    assert (sl[220.42].d_min, sl[220.42].d_max) == (-1.75, 1.75)
    assert (sl[239.52].d_min, sl[239.52].d_max) == (-5.25, -1.75)
    assert dp[9, 1] < 220.42 < dp[10, 0]                       # SL1 lies between dashes 10 and 11


def test_ai_formula_options() -> None:
    a = ai_formula.build(junctions=False, opposite_lane_markings=False, centre_line="solid")
    assert all(ln.pattern == "solid" for ln in a.markings.lines) and len(a.markings.lines) == 3
    assert len(a.markings.stop_lines) == 1
    b = ai_formula.build(lane_width=3.3, line_width=0.2)
    offs = sorted({ln.offset_m for ln in b.markings.lines})
    np.testing.assert_allclose(offs, [-4.95, -1.65, 1.65])
    assert b.lane_width == 3.3 and b.road_left[0] == pytest.approx(2.9) and b.road_right[0] == pytest.approx(6.2)
    assert b.length == pytest.approx(271.645 - math.pi * 3.3, abs=1e-3)
    with pytest.raises(ConfigError, match="centre_line"):
        ai_formula.build(centre_line="dotted")  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="ai-formula-v1 lane_width"):
        ai_formula.build_v1(lane_width=1.0)
    with pytest.raises(ConfigError, match="lane_wdth"):
        tracks.load("ai-formula-v1", lane_wdth=3.3)


@pytest.mark.parametrize("name", ["ai-formula", "ai-formula-v1"])
def test_ai_formula_cw_maps_markings_onto_the_same_paint(name: str) -> None:
    af = tracks.load(name)
    cw = tracks.load(name, direction="cw")
    assert cw.name == name + "-cw"
    assert cw.length == pytest.approx(af.length + 2 * math.pi * 3.5, abs=1e-9)  # v1: 287.0 m (rounded)
    assert cw.xy[0] == pytest.approx([-3.5, 0.0], abs=1e-12)
    assert cw.heading[0] == pytest.approx(math.pi / 2)
    assert cw.heading[-1] - cw.heading[0] == pytest.approx(-2 * math.pi, abs=0.01)
    assert np.all(cw.curvature <= 0)
    assert cw.road_left[0] == pytest.approx(3.0) and cw.road_right[0] == pytest.approx(6.5)
    # the same zebra corners, stop lines and dash ends land on the same world points
    (zc,), (zw,) = af.markings.zebras, cw.markings.zebras
    for (s1, d1), (s2, d2) in [((zc.s_start, zc.d_min), (zw.s_end, zw.d_max)),
                               ((zc.s_end, zc.d_max), (zw.s_start, zw.d_min))]:
        np.testing.assert_allclose(af.pose_at(s1, d1)[:2], cw.pose_at(s2, d2)[:2], atol=1e-6)
    for a, b in zip(af.markings.stop_lines, cw.markings.stop_lines):
        np.testing.assert_allclose(af.pose_at(a.s, a.d_min)[:2], cw.pose_at(b.s, b.d_max)[:2], atol=1e-6)
    dash_ccw = next(ln for ln in af.markings.lines if ln.pattern == "dashed")
    dash_cw = next(ln for ln in cw.markings.lines if ln.pattern == "dashed")
    assert dash_cw.offset_m == pytest.approx(-1.75)
    p1 = af.line_pieces(dash_ccw)
    p2 = cw.line_pieces(dash_cw)
    assert len(p1) == len(p2) == 11
    # (a dash end within half a sample of a straight/arc joint sees the osculating-circle seam of
    # pose_at: kappa ds / 2 |d| = 5.2 mm at d = -1.75 m; the new loop's 4th dash starts 3 mm before A3)
    ends_ccw = np.array(af.pose_at(p1[:, 0], -1.75)[:2])
    err = np.hypot(*(ends_ccw - np.array(cw.pose_at(p2[::-1, 1], -1.75)[:2])))
    assert np.median(err) < 1e-4 and err.max() < 6e-3
    outer = [ln for ln in cw.markings.lines if ln.offset_m == pytest.approx(1.75)]
    assert len(outer) == 1 and outer[0].s_start == outer[0].s_end                  # old outer edge, unbroken


# ---------------------------------------------------------------- projection
@pytest.mark.parametrize("name", ["ai-formula", "suzuka"])
def test_project_round_trip(name: str) -> None:
    tr = tracks.load(name)
    rng = np.random.default_rng(7)
    n = 4000
    s = rng.uniform(0, tr.length, n)
    d = rng.uniform(-2.99, 2.99, n)
    x, y, h = tr.pose_at(s, d)
    xy = np.column_stack([x, y])
    guess = (s + rng.uniform(-1.0, 1.0, n)) % tr.length
    for g in (guess, None) if name == "ai-formula" else (guess,):
        s2, e2, h2 = tr.project(xy, g)
        assert s2.shape == e2.shape == h2.shape == (n,)
        assert np.all((s2 >= 0) & (s2 < tr.length))
        # exact except within half a sample of a curvature jump (ai-formula straight/arc joints)
        assert np.abs(wrap_ds(s2 - s, tr.length)).max() < 1e-4
        assert np.abs(e2 - d).max() < 1e-4
        assert np.median(np.abs(e2 - d)) < 1e-9
        assert np.abs(np.angle(np.exp(1j * (h2 - h)))).max() < 1e-6
    # small batches take the single-stage path: same answers
    s3, e3, _ = tr.project(xy[:3], guess[:3])
    np.testing.assert_allclose(s3, tr.project(xy, guess)[0][:3], atol=1e-9)
    np.testing.assert_allclose(e3, d[:3], atol=1e-4)


@pytest.mark.parametrize("name", ["ai-formula", "ai-formula-v1"])
def test_project_exact_on_the_sw_arc(name: str) -> None:
    """Points on the true circles of arc A1 (lane radius R, centre (R, -S_W)): sub-millimetre."""
    tr = tracks.load(name)
    (_, s_w, _), (_, a1, k) = ai_formula.element_table(name)[:2]
    rad = 1.0 / k
    rng = np.random.default_rng(3)
    phi = math.pi + rng.uniform(0.01, a1 * k - 0.01, 3000)
    r = rad + rng.uniform(-3.0, 3.0, 3000)
    q = np.column_stack([rad + r * np.cos(phi), -s_w + r * np.sin(phi)])
    s_true = s_w + (phi - math.pi) * rad
    for guess in (s_true + rng.uniform(-4, 4, 3000), None):
        s, e, h = tr.project(q, guess)
        assert np.abs(s - s_true).max() < 1e-3
        assert np.abs(e - (rad - r)).max() < 1e-3
        assert np.abs(h - (phi + math.pi / 2 - 2 * math.pi)).max() < 1e-4


def test_project_wraps_at_seam(af: Track) -> None:
    end = af.length - 0.1
    x, y, _ = af.pose_at(np.array([0.2, end]), 0.5)
    s, e, _ = af.project(np.column_stack([x, y]), np.array([end - 0.1, 0.3]))
    np.testing.assert_allclose(s, [0.2, end], atol=1e-6)
    np.testing.assert_allclose(e, 0.5, atol=1e-6)
    # a window wider than the internal padding still works
    s, e, _ = af.project(np.column_stack([x, y]), np.array([end - 15.0, 20.0]), window_m=40.0)
    np.testing.assert_allclose(s, [0.2, end], atol=1e-6)
    s1, e1, _ = af.project([x[0], y[0]], [0.0])
    assert s1.shape == (1,) and s1[0] == pytest.approx(0.2, abs=1e-6)
    s2, _, _ = af.project(np.column_stack([x, y]), 0.0)          # a scalar guess broadcasts
    np.testing.assert_allclose(s2, [0.2, end], atol=1e-6)
    with pytest.raises(TrackError, match="s_guess"):
        af.project(np.column_stack([x, y]), np.zeros(3))
    with pytest.raises(TrackError, match="s_guess"):
        af.project([x[0], y[0]], np.zeros(2))


def test_project_local_search_keeps_the_branch_at_suzuka_bridge(suzuka: Track) -> None:
    from scipy.spatial import cKDTree

    tr = suzuka
    step = 10                                              # 1 m
    pts = tr.xy[::step]
    pairs = cKDTree(pts).query_pairs(r=2.0, output_type="ndarray")
    sep = np.abs(pairs[:, 0] - pairs[:, 1]) * step * tr.ds
    sep = np.minimum(sep, tr.length - sep)
    far = pairs[sep > 200.0]
    assert len(far), "Suzuka's figure-8 crossing was not found"
    i, j = far[0] * step
    s_a, s_b = tr.s[i], tr.s[j]
    # a point on branch B, 1.5 m past the crossing: nearest to B in 2-D, but we are driving on A
    qx, qy, _ = tr.pose_at(s_b + 1.5)
    q = np.array([[float(qx), float(qy)]])
    s_glob, e_glob, _ = tr.project(q)
    assert abs(wrap_ds(s_glob[0] - (s_b + 1.5), tr.length)) < 0.5 and abs(e_glob[0]) < 1e-3
    s_loc, e_loc, _ = tr.project(q, np.array([s_a]))
    assert abs(wrap_ds(s_loc[0] - s_a, tr.length)) < 5.0
    assert 0.1 < abs(e_loc[0]) < 3.0                        # offset from A, not 0 as on B
    bx, by, _ = tr.pose_at(s_loc, e_loc)                    # and it is an exact foot point on A
    assert math.hypot(float(bx[0]) - qx, float(by[0]) - qy) < 1e-5


# ---------------------------------------------------------------- lookahead
def _brute_lookahead(tr: Track, pose: np.ndarray, s: float, dists: tuple[float, ...]) -> np.ndarray:
    u = np.arange(0.0, 2 * max(dists) + 2.0, 0.0005)
    x, y, _ = tr.pose_at(s + u)
    c, sn = math.cos(pose[2]), math.sin(pose[2])
    xr = (x - pose[0]) * c + (y - pose[1]) * sn
    yr = -(x - pose[0]) * sn + (y - pose[1]) * c
    out = []
    for d in dists:
        k = int(np.argmax(xr >= d))
        assert k > 0
        lam = (d - xr[k - 1]) / (xr[k] - xr[k - 1])
        out.append([d, yr[k - 1] + lam * (yr[k] - yr[k - 1])])
    return np.array(out)


@pytest.mark.parametrize("name", ["ai-formula", "random:5"])
def test_lookahead_points_match_brute_force(name: str) -> None:
    tr = tracks.load(name)
    rng = np.random.default_rng(11)
    n = 300
    s = rng.uniform(0, tr.length, n)
    x, y, h = tr.pose_at(s, rng.uniform(-1.5, 1.5, n))
    pose = np.column_stack([x, y, h + rng.uniform(-0.5, 0.5, n)])
    s_r, _, _ = tr.project(pose[:, :2], s)
    dists = (2.0, 2.5, 3.0)
    pts = tr.lookahead_points(pose, s_r, dists)
    assert pts.shape == (n, 3, 2) and pts.dtype == np.float64
    np.testing.assert_allclose(pts[..., 0], np.broadcast_to(dists, (n, 3)), atol=1e-9)
    for i in range(0, n, 15):
        ref = _brute_lookahead(tr, pose[i], s_r[i], dists)
        np.testing.assert_allclose(pts[i], ref, atol=2e-3)
    # one robot (scalar path), small and large batches (work-buffer path) give the same answers
    # bit-identical: the simulator checks that a batch equals N single-robot runs exactly
    s_n, e_n, h_n = tr.project(pose[:, :2], s)
    for i in range(0, n, 7):
        np.testing.assert_array_equal(tr.lookahead_points(pose[i], s_r[i:i + 1], dists)[0], pts[i])
        s1, e1, h1 = tr.project(pose[i, :2], s[i:i + 1])
        np.testing.assert_array_equal([s1[0], e1[0], h1[0]], [s_n[i], e_n[i], h_n[i]])
    # large batches (work-buffer path) give the same answer as small ones
    np.testing.assert_allclose(tr.lookahead_points(pose[:2], s_r[:2], dists), pts[:2], atol=1e-12)
    big = np.repeat(pose, 8, axis=0)
    np.testing.assert_allclose(tr.lookahead_points(big, np.repeat(s_r, 8), dists)[::8], pts, atol=1e-12)


def test_lookahead_far_crossings_beyond_the_search_prefix(af: Track) -> None:
    """Robots at 60-75 deg to the reference meet x = 3 m only 6-11 m down the line: full-span search."""
    rng = np.random.default_rng(5)
    n = 600
    s = rng.uniform(0, af.length, n)
    x, y, h = af.pose_at(s, rng.uniform(-0.5, 0.5, n))
    pose = np.column_stack([x, y, h + rng.choice([-1, 1], n) * rng.uniform(1.05, 1.3, n)])
    dists = (2.0, 3.0)
    pts = af.lookahead_points(pose, s, dists)
    for i in range(0, n, 40):
        u = np.arange(0.0, 2 * 3.0 + 2.0, 0.0005)
        px, py, _ = af.pose_at(s[i] + u)
        c, sn = math.cos(pose[i, 2]), math.sin(pose[i, 2])
        xr = (px - pose[i, 0]) * c + (py - pose[i, 1]) * sn
        yr = -(px - pose[i, 0]) * sn + (py - pose[i, 1]) * c
        for k, d in enumerate(dists):
            hit = np.flatnonzero(xr >= d)
            if len(hit) and hit[0] > 0:
                np.testing.assert_allclose(pts[i, k], [d, yr[hit[0]]], atol=1e-2)   # shallow crossing angle
            else:                                          # no crossing: the point at s + d
                fx, fy, _ = af.pose_at(s[i] + d)
                ref = [(fx - pose[i, 0]) * c + (fy - pose[i, 1]) * sn, -(fx - pose[i, 0]) * sn + (fy - pose[i, 1]) * c]
                np.testing.assert_allclose(pts[i, k], ref, atol=1e-9)
    np.testing.assert_allclose(af.lookahead_points(pose[:5], s[:5], dists), pts[:5], atol=1e-12)


def test_lookahead_straight_ahead_and_fallback(af: Track) -> None:
    # on the W straight heading south, on the reference: points straight ahead
    pose = np.array([[0.0, -5.0, -math.pi / 2]])
    pts = af.lookahead_points(pose, np.array([5.0]), (1.0, 2.0))
    np.testing.assert_allclose(pts[0], [[1.0, 0.0], [2.0, 0.0]], atol=1e-9)
    # facing backwards: no crossing ahead -> the reference point at s + d, in the robot frame
    back = np.array([[0.5, -5.0, math.pi / 2]])
    pts = af.lookahead_points(back, np.array([5.0]), (2.0, 3.0))
    np.testing.assert_allclose(pts[0], [[-2.0, 0.5], [-3.0, 0.5]], atol=1e-9)
    many = af.lookahead_points(np.repeat(back, 3000, axis=0), np.full(3000, 5.0), (2.0, 3.0))
    np.testing.assert_array_equal(many, np.broadcast_to(pts, (3000, 2, 2)))
    with pytest.raises(TrackError, match="distances"):
        af.lookahead_points(pose, np.array([5.0]), (0.0,))


# ---------------------------------------------------------------- TUM circuits
def test_all_tum_circuits_load_smooth() -> None:
    for name in tracks.names()[2:]:
        tr = tracks.load(name)
        assert tr.name == name
        assert tr.length == pytest.approx(README_LENGTHS[name], rel=0.01)
        assert tr.ds == pytest.approx(0.1, rel=1e-3)
        jump = np.abs(np.diff(np.r_[tr.curvature, tr.curvature[:1]])).max()
        assert jump < 0.01, f"{name}: curvature jump {jump}"
        dh = np.abs(np.diff(tr.heading)).max()
        assert dh < 0.1 * 0.25, f"{name}: heading step {dh}"
        assert np.all(tr.road_left >= 2.25 - 1e-12) and np.all(tr.road_right >= 2.25 - 1e-12)
        left, right = tr.boundaries  # type: ignore[misc]
        assert left.shape == right.shape == tr.xy.shape
        offs = sorted(ln.offset_m for ln in tr.markings.lines)
        assert offs == [-1.75, 1.75] and tr.lane_width == 3.5
        assert "LGPL" in tr.source


def test_tum_widths_and_boundaries(suzuka: Track) -> None:
    raw = np.loadtxt(Path(tum.__file__).parents[1] / "data/racetrack-database/tracks/Suzuka.csv",
                     comments="#", delimiter=",")
    s, e, _ = suzuka.project(raw[:, :2], None)
    assert np.abs(e).max() < 0.5                           # light smoothing only
    left, right = suzuka.boundaries  # type: ignore[misc]
    sl, el, _ = suzuka.project(left[::500], suzuka.s[::500])
    np.testing.assert_allclose(el, np.interp(suzuka.s[::500], s[np.argsort(s)], raw[np.argsort(s), 3]),
                               atol=0.3)
    assert np.all(el > 0)
    _, er, _ = suzuka.project(right[::500], suzuka.s[::500])
    assert np.all(er < 0)


def test_package_data_and_provenance() -> None:
    root = Path(tum.__file__).parents[1] / "data" / "racetrack-database"
    assert len(list((root / "tracks").glob("*.csv"))) == 20
    for f in ("LICENSE", "COPYING.GPL-3", "README.md", "SOURCE.md", "PROVENANCE.md"):
        assert (root / f).is_file()
    prov = (root / "PROVENANCE.md").read_text()
    assert "LGPL-3.0" in prov and "unmodified" in prov.lower() or "byte-identical" in prov


# ---------------------------------------------------------------- procedural
def test_random_track_is_deterministic() -> None:
    a = procedural.random_track(42)
    b = procedural.random_track(42)
    np.testing.assert_array_equal(a.xy, b.xy)
    assert a.length == b.length and a.name == "random:42"
    c = procedural.random_track(43)
    assert c.length != a.length
    assert tracks.load("random") is tracks.load("random:0")
    np.testing.assert_array_equal(tracks.load("Random:42").xy, a.xy)


def test_random_tracks_are_valid() -> None:
    for seed in range(20):
        tr = tracks.load(f"random:{seed}")
        assert 300.0 - 1e-6 <= tr.length <= 800.0 + 1e-6
        assert 1.0 / np.abs(tr.curvature).max() >= 10.0
        coarse = tr.xy[::5]
        assert find_self_intersection(coarse) is None
        assert min_branch_clearance(coarse, tr.length, 7.0) >= 7.0
        assert np.all(tr.road_left == 3.0) and np.all(tr.road_right == 3.0)
        assert tr.heading[-1] - tr.heading[0] == pytest.approx(2 * math.pi, abs=0.05)


def test_random_track_options_and_errors() -> None:
    tr = procedural.random_track(1, min_radius_m=15.0, length_m=500.0, centre_line="dashed")
    assert tr.length == pytest.approx(500.0, rel=1e-3) and 1 / np.abs(tr.curvature).max() >= 15.0
    assert any(ln.pattern == "dashed" and ln.offset_m == -1.75 for ln in tr.markings.lines)
    with pytest.raises(ConfigError, match="seed"):
        procedural.random_track(-1)
    with pytest.raises(TrackError, match="seed"):
        tracks.load("random:abc")
    with pytest.raises(TrackError, match="no track"):
        procedural.random_track(0, min_radius_m=100.0, length_m=200.0, max_tries=3)


# ---------------------------------------------------------------- user files
def _ellipse(n: int = 60, a: float = 40.0, b: float = 25.0) -> np.ndarray:
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    return np.column_stack([a * np.cos(t), b * np.sin(t)])


def _write(path: Path, rows: list[str]) -> Path:
    path.write_text("\n".join(rows) + "\n")
    return path


def test_user_tum_and_xy_files(tmp_path: Path) -> None:
    e = _ellipse()
    tum_rows = [f"{x:.6f},{y:.6f},4.0,5.0" for x, y in e]
    t1 = tracks.load(_write(tmp_path / "oval_tum.csv", ["# x_m,y_m,w_tr_right_m,w_tr_left_m", *tum_rows]))
    t2 = tracks.load(str(_write(tmp_path / "oval_tum_nohdr.csv", tum_rows)))
    assert t1.name == "oval_tum" and t1.boundaries is not None
    assert t1.road_left.min() == pytest.approx(5.0, abs=1e-6) and t1.road_right.min() == pytest.approx(4.0)
    np.testing.assert_allclose(t1.xy, t2.xy)
    xy_rows = [f"{x:.6f} , {y:.6f}" for x, y in e]
    t3 = tracks.load(_write(tmp_path / "oval_xy.csv", ["x,y", *xy_rows]))
    t4 = tracks.load(_write(tmp_path / "oval_xy_closed.csv", [*xy_rows, xy_rows[0]]), lane_width=3.3)
    assert t3.boundaries is None and t3.road_left[0] == 3.0
    assert t3.length == pytest.approx(t4.length, rel=1e-9) and t4.lane_width == 3.3
    perim = math.pi * (3 * 65 - math.sqrt((3 * 40 + 25) * (40 + 3 * 25)))      # Ramanujan
    assert t3.length == pytest.approx(perim, rel=2e-3)
    s, e_y, _ = t3.project(e, None)
    assert np.abs(e_y).max() < 1e-6                         # x,y files are interpolated, not smoothed


@pytest.mark.parametrize("rows, line, reason", [
    (["0,0", "10,0", "10,10"], None, "at least 4"),
    (["0,0", "10,0", "nan,10", "0,10"], 3, "non-finite"),
    (["0,0", "10,0", "10,inf", "0,10"], 3, "non-finite"),
    (["0,0", "10,0", "10,0", "10,10", "0,10"], 3, "duplicates"),
    (["0,0,1", "10,0,1", "10,10,1", "0,10,1"], 1, "2 columns"),
    (["x,y", "0,0", "10,0", "10,10,3", "0,10"], 4, "expected 2 columns"),
    (["0,0", "10,0", "abc,10", "0,10"], 3, "cannot parse"),
    (["0,0,2,2", "10,0,2,-1", "10,10,2,2", "0,10,2,2"], 2, "widths"),
    (["0,0", "20,20", "20,0", "0,20", "-5,10"], 3, "intersects itself"),
])
def test_malformed_user_files(tmp_path: Path, rows: list[str], line: int | None, reason: str) -> None:
    f = _write(tmp_path / "bad_track.csv", rows)
    with pytest.raises(TrackError) as ei:
        tracks.load(f)
    msg = str(ei.value)
    assert "bad_track.csv" in msg and reason in msg
    if line is not None:
        assert f"bad_track.csv:{line}:" in msg


def test_missing_and_unreadable_files(tmp_path: Path) -> None:
    with pytest.raises(TrackError, match="nope.csv: track file not found"):
        tracks.load(tmp_path / "nope.csv")
    d = tmp_path / "dir.csv"
    d.mkdir()
    with pytest.raises(TrackError, match="dir.csv"):
        tracks.load(d)
    b = tmp_path / "binary.csv"
    b.write_bytes(b"\xff\xfe\x00\x81garbage")
    with pytest.raises(TrackError, match="binary.csv"):
        tracks.load(b)


def test_self_intersection_can_be_allowed(tmp_path: Path) -> None:
    t = np.linspace(0, 2 * np.pi, 80, endpoint=False)
    eight = np.column_stack([60 * np.sin(t), 30 * np.sin(2 * t)])           # a figure-8
    f = _write(tmp_path / "eight.csv", [f"{x:.6f},{y:.6f}" for x, y in eight])
    with pytest.raises(TrackError, match="intersects itself"):
        tracks.load(f)
    tr = tracks.load(f, allow_self_intersection=True)
    assert tr.length > 200


# ---------------------------------------------------------------- markings dataclasses
def test_marking_validation() -> None:
    with pytest.raises(ConfigError, match="pattern"):
        LineMarking(1.0, pattern="wavy")  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="on_m"):
        LineMarking(1.0, pattern="dashed", on_m=0.0, off_m=1.0)
    with pytest.raises(ConfigError, match="bars"):
        ZebraCrossing(0.0, 4.0, 0.0, 1.0, n_bars=8, bar_width_m=0.45, gap_m=0.45)
    with pytest.raises(ConfigError, match="d_max"):
        StopLine(1.0, 2.0, 1.0)
    with pytest.raises(ConfigError, match="LineMarking"):
        Markings(lines=(StopLine(1.0, -1.0, 1.0),))  # type: ignore[arg-type]
    m = Markings(lines=[LineMarking(1.0)])  # type: ignore[arg-type]
    assert isinstance(m.lines, tuple)
    with pytest.raises(ConfigError, match="outside"):
        m2 = Markings(stop_lines=(StopLine(500.0, -1.0, 1.0),))
        m2.validate_for(265.0)


def test_line_pieces_dash_phase_and_wrap() -> None:
    tr = tracks.load("random:3", centre_line="dashed")
    dash = next(ln for ln in tr.markings.lines if ln.pattern == "dashed")
    p = tr.line_pieces(dash)
    assert np.all(p[:, 1] > p[:, 0]) and np.all(p[:, 0] >= 0) and np.all(p[:, 0] < tr.length)
    lap = tr.line_arclength(dash.offset_m)[-1]
    expected = math.floor(lap / 9.0) + (1 if lap % 9.0 > 1e-9 else 0)
    assert len(p) == expected
    # phase 7: painted where (sigma - 7) mod 9 < 5, i.e. a 3 m partial dash at the start, then 4 m off
    shifted = LineMarking(dash.offset_m, dash.width_m, 10.0, 10.0, "dashed", 5.0, 4.0, phase_m=7.0)
    q = tr.line_pieces(shifted)
    sig = tr.line_arclength(dash.offset_m)[:-1]
    along = np.interp(q[:2].ravel(), tr.s, sig).reshape(2, 2)
    assert q[0, 0] == pytest.approx(10.0)
    np.testing.assert_allclose(np.diff(along, axis=1).ravel(), [3.0, 5.0], atol=0.01)
    assert along[1, 0] - along[0, 1] == pytest.approx(4.0, abs=0.01)


def test_ai_formula_layout_is_validated() -> None:
    import dataclasses

    lay = ai_formula.LAYOUTS["ai-formula"]
    with pytest.raises(ConfigError, match="sum to 2 pi"):
        dataclasses.replace(lay, turns=lay.turns[:-1] + (1.0,))
    with pytest.raises(ConfigError, match="'S_X'"):
        dataclasses.replace(lay, zebra=(("S_X", 1.0), ("S_N", 2.0)))
    with pytest.raises(ConfigError, match="unknown ai-formula variant 'v9'"):
        ai_formula.line_path("v9")
