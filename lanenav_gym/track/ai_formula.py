"""The built-in default course ``ai-formula`` (docs: shared/docs/course.md section 2).

A parametric design resembling the Honda AI Formula course: CCW loop of four straights and four
left arcs of radius 17 m, reference = centre of the inner (left-hand) lane, lap 265.0 m, start (0, 0)
heading -90 deg. The reference is built analytically from straights and arcs and then sampled.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from lanenav_gym.errors import ConfigError, TrackError
from lanenav_gym.track.core import Track
from lanenav_gym.track.markings import LineMarking, Markings, StopLine, ZebraCrossing, span_length

__all__ = ["build", "Path", "R", "S_W", "THETA_DEG", "LAP", "element_table"]

R = 17.0                 # [m] corner radius of the reference (inner-lane centre)
S_W = 24.0               # [m] west straight
THETA_DEG = 20.0         # [deg] diagonal below east
LAP = 265.0              # [m] reference lap
SHOULDER = 1.25          # [m] edge line to kerb
DASH_ON, DASH_OFF, N_DASHES = 5.0, 4.0, 11
DOT_ON, DOT_OFF, DOT_WIDTH = 1.0, 0.5, 0.30
STOP_WIDTH = 0.30
ZEBRA_BARS, ZEBRA_BAR_W, ZEBRA_MARGIN = 8, 0.45, 0.125

# Marking stations (course.md section 2 table), reference stations [m].
C_SOLID_END = 132.0
C_DASH_START = 136.0
Z1 = (233.82, 237.82)
SL1 = 220.42
SL2 = 239.52
JUNCTIONS = ((7.0, 17.0), (57.5, 67.5), (149.7, 159.7), (194.9, 204.9), (221.9, 231.9))


def element_table() -> list[tuple[str, float, float]]:
    """The loop as (id, length [m], curvature [1/m]) in driving order from s = 0."""
    th = math.radians(THETA_DEG)
    s_d = (LAP - 2.0 * math.pi * R - 2.0 * S_W) / (1.0 + math.sin(th) + math.cos(th))
    s_n = s_d * math.cos(th)
    s_e = S_W + s_d * math.sin(th)
    k = 1.0 / R
    return [("S_W", S_W, 0.0), ("A1", R * math.radians(70.0), k), ("S_D", s_d, 0.0),
            ("A2", R * math.radians(110.0), k), ("S_E", s_e, 0.0), ("A3", R * math.radians(90.0), k),
            ("S_N", s_n, 0.0), ("A4", R * math.radians(90.0), k)]


@dataclass(frozen=True)
class Path:
    """A closed path of straights and arcs evaluated analytically.

    lengths/curvatures per element; x0, y0 [m], psi0 [rad] the start pose.
    """

    lengths: tuple[float, ...]
    curvatures: tuple[float, ...]
    x0: float
    y0: float
    psi0: float

    @property
    def starts(self) -> NDArray[np.float64]:
        return np.concatenate([[0.0], np.cumsum(self.lengths)])

    @property
    def length(self) -> float:
        return float(self.starts[-1])

    def _element_poses(self) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        xs, ys, ps = [self.x0], [self.y0], [self.psi0]
        for ln, k in zip(self.lengths, self.curvatures):
            x, y, p = xs[-1], ys[-1], ps[-1]
            if k == 0.0:
                xs.append(x + ln * math.cos(p))
                ys.append(y + ln * math.sin(p))
                ps.append(p)
            else:
                p1 = p + k * ln
                xs.append(x + (math.sin(p1) - math.sin(p)) / k)
                ys.append(y - (math.cos(p1) - math.cos(p)) / k)
                ps.append(p1)
        return np.array(xs), np.array(ys), np.array(ps)

    def closure_error(self) -> float:
        """Distance [m] between the end and the start point."""
        xs, ys, _ = self._element_poses()
        return float(math.hypot(xs[-1] - xs[0], ys[-1] - ys[0]))

    def evaluate(self, s: ArrayLike) -> tuple[NDArray[np.float64], ...]:
        """(x, y, heading, curvature) at stations s in [0, length]."""
        s_a = np.asarray(s, dtype=np.float64)
        st = self.starts
        e = np.clip(np.searchsorted(st, s_a, side="right") - 1, 0, len(self.lengths) - 1)
        xs, ys, ps = self._element_poses()
        k = np.asarray(self.curvatures)[e]
        u = s_a - st[e]
        p0 = ps[e]
        p = p0 + k * u
        straight = k == 0.0
        ksafe = np.where(straight, 1.0, k)
        x = xs[e] + np.where(straight, u * np.cos(p0), (np.sin(p) - np.sin(p0)) / ksafe)
        y = ys[e] + np.where(straight, u * np.sin(p0), -(np.cos(p) - np.cos(p0)) / ksafe)
        return x, y, p, k

    def turn(self, s: ArrayLike) -> NDArray[np.float64]:
        """Accumulated heading change [rad] from station 0 to s (piecewise linear, exact)."""
        s_a = np.asarray(s, dtype=np.float64)
        st = self.starts
        k = np.asarray(self.curvatures)
        cum = np.concatenate([[0.0], np.cumsum(k * np.asarray(self.lengths))])
        e = np.clip(np.searchsorted(st, s_a, side="right") - 1, 0, len(self.lengths) - 1)
        return cum[e] + k[e] * (s_a - st[e])

    def offset_station(self, s: ArrayLike, d: float) -> NDArray[np.float64]:
        """Arc length [m] along the line at offset d (left +) from station 0 to station s."""
        s_a = np.asarray(s, dtype=np.float64)
        return s_a - d * self.turn(s_a)

    def station_of_offset_arclength(self, sigma: ArrayLike, d: float) -> NDArray[np.float64]:
        """Inverse of ``offset_station`` (piecewise linear, exact at element boundaries)."""
        st = self.starts
        return np.interp(np.asarray(sigma, dtype=np.float64), self.offset_station(st, d), st)


def _ccw_path() -> Path:
    tab = element_table()
    return Path(tuple(t[1] for t in tab), tuple(t[2] for t in tab), 0.0, 0.0, -math.pi / 2)


def _cw_path(lane_width: float) -> Path:
    """Opposite-lane centre (CCW offset -lane_width), driven clockwise, starting abreast of s = 0."""
    tab = element_table()
    lengths, curv = [], []
    for _, ln, k in reversed(tab):
        if k == 0.0:
            lengths.append(ln)
            curv.append(0.0)
        else:
            r = 1.0 / k + lane_width
            lengths.append(r * ln * k)
            curv.append(-1.0 / r)
    return Path(tuple(lengths), tuple(curv), -lane_width, 0.0, math.pi / 2)


def _ccw_markings(path: Path, lane_width: float, line_width: float, junctions: bool,
                  opposite_lane_markings: bool, centre_line: str) -> Markings:
    lap = path.length
    h = 0.5 * lane_width
    a4_start = float(path.starts[-2])
    lines: list[LineMarking] = []
    # Inner edge line (+h): solid, broken into dotted junction mouths J1-J5.
    if junctions:
        for a, b in JUNCTIONS:
            lines.append(LineMarking(h, DOT_WIDTH, a, b, "dotted", DOT_ON, DOT_OFF))
        ends = [b for _, b in JUNCTIONS]
        starts = [a for a, _ in JUNCTIONS[1:]] + [JUNCTIONS[0][0]]
        for b, a in zip(ends, starts):
            lines.append(LineMarking(h, line_width, b, a, "solid"))
    else:
        lines.append(LineMarking(h, line_width, 0.0, 0.0, "solid"))
    # Centre line (-h): solid A4..A2 + 6.3 m of S_E, gap, 11 dashes (5 on / 4 off along the line), gap.
    if centre_line == "mixed":
        lines.append(LineMarking(-h, line_width, a4_start, C_SOLID_END, "solid"))
        lam = N_DASHES * DASH_ON + (N_DASHES - 1) * DASH_OFF
        sig0 = float(path.offset_station(C_DASH_START, -h))
        dash_end = float(path.station_of_offset_arclength(sig0 + lam, -h))
        lines.append(LineMarking(-h, line_width, C_DASH_START, dash_end, "dashed", DASH_ON, DASH_OFF))
    else:
        lines.append(LineMarking(-h, line_width, 0.0, 0.0, "solid"))
    # Outer edge line (-3h): solid all round.
    lines.append(LineMarking(-3.0 * h, line_width, 0.0, 0.0, "solid"))
    d_min, d_max = -3.0 * h + ZEBRA_MARGIN, h - ZEBRA_MARGIN
    gap = (d_max - d_min - ZEBRA_BARS * ZEBRA_BAR_W) / (ZEBRA_BARS - 1)
    zebras = (ZebraCrossing(Z1[0], Z1[1], d_min, d_max, ZEBRA_BARS, ZEBRA_BAR_W, gap),)
    stops = [StopLine(SL1, -h, h, STOP_WIDTH)]
    if opposite_lane_markings:
        stops.append(StopLine(SL2, -3.0 * h, -h, STOP_WIDTH))
    m = Markings(tuple(lines), zebras, tuple(stops))
    m.validate_for(lap)
    return m


def _reverse_markings(m: Markings, ccw: Path, lane_width: float, cw_length: float,
                      opposite_lane_markings: bool) -> Markings:
    """Map CCW markings (station s, offset d) onto the CW outer-lane reference (s', d')."""
    lw = lane_width

    def sp(s: float) -> float:
        # CW station: arc length along the CCW line at d = -lw, measured backwards from s = 0.
        return float((cw_length - ccw.offset_station(s, -lw)) % cw_length)

    def dp(d: float) -> float:
        return -(d + lw)

    lines = []
    for ln in m.lines:
        full = ln.s_start == ln.s_end
        a, b = sp(ln.s_end), sp(ln.s_start)
        if full:
            a = b = 0.0
        phase = ln.phase_m
        if ln.pattern != "solid":
            lam = span_length(float(ccw.offset_station(ln.s_start, ln.offset_m)),
                              float(ccw.offset_station(ln.s_end, ln.offset_m)),
                              float(ccw.offset_station(ccw.length, ln.offset_m)))
            phase = (lam - ln.phase_m - ln.on_m) % ln.period_m
        lines.append(LineMarking(dp(ln.offset_m), ln.width_m, a, b, ln.pattern, ln.on_m, ln.off_m, phase))
    zebras = tuple(ZebraCrossing(sp(z.s_end), sp(z.s_start), dp(z.d_max), dp(z.d_min), z.n_bars,
                                 z.bar_width_m, z.gap_m) for z in m.zebras)
    stops = []
    for st in m.stop_lines:
        own_ccw_lane = st.d_max > -0.5 * lw     # SL1: the CCW driving lane = the CW opposite lane
        if own_ccw_lane and not opposite_lane_markings:
            continue
        stops.append(StopLine(sp(st.s), dp(st.d_max), dp(st.d_min), st.width_m))
    return Markings(tuple(lines), zebras, tuple(stops))


def build(*, lane_width: float = 3.5, line_width: float = 0.15, junctions: bool = True,
          opposite_lane_markings: bool = True, direction: Literal["ccw", "cw"] = "ccw",
          centre_line: Literal["mixed", "solid"] = "mixed", ds: float = 0.1) -> Track:
    """Build the ``ai-formula`` course (course.md section 2).

    Args:
        lane_width: lane width [m] line centre to line centre (thesis 3.5; real course 3.3), 2.5..5.0.
        line_width: painted line width [m] (0.15; real course 0.20), 0.05..0.5.
        junctions: break the inner edge line into dotted junction mouths J1-J5.
        opposite_lane_markings: also paint the opposite lane's stop line (SL2 for ccw, SL1 for cw).
        direction: "ccw" drives the inner lane (265.0 m); "cw" drives the outer lane clockwise
            (265 + 2*pi*lane_width m, 287.0 m for 3.5 m lanes) with the markings mapped onto it.
        centre_line: "mixed" = solid / gaps / 11 dashes as on the course, "solid" = solid all round
            (easier curriculum).
        ds: sample spacing [m] (0.01..1.0).
    """
    if not (isinstance(lane_width, (int, float)) and 2.5 <= lane_width <= 5.0):
        raise ConfigError(f"ai-formula lane_width must be a number in [2.5, 5.0] m, got {lane_width!r}")
    if not (isinstance(line_width, (int, float)) and 0.05 <= line_width <= 0.5):
        raise ConfigError(f"ai-formula line_width must be a number in [0.05, 0.5] m, got {line_width!r}")
    if direction not in ("ccw", "cw"):
        raise ConfigError(f"ai-formula direction must be 'ccw' or 'cw', got {direction!r}")
    if centre_line not in ("mixed", "solid"):
        raise ConfigError(f"ai-formula centre_line must be 'mixed' or 'solid', got {centre_line!r}")
    if not (isinstance(ds, (int, float)) and 0.01 <= ds <= 1.0):
        raise ConfigError(f"ai-formula ds must be a number in [0.01, 1.0] m, got {ds!r}")
    for nm, v in (("junctions", junctions), ("opposite_lane_markings", opposite_lane_markings)):
        if not isinstance(v, bool):
            raise ConfigError(f"ai-formula {nm} must be True or False, got {v!r}")

    ccw = _ccw_path()
    markings = _ccw_markings(ccw, float(lane_width), float(line_width), junctions, opposite_lane_markings,
                             centre_line)
    path = ccw
    if direction == "cw":
        path = _cw_path(float(lane_width))
        markings = _reverse_markings(markings, ccw, float(lane_width), path.length, opposite_lane_markings)
    err = path.closure_error()
    if err > 1e-9:
        raise TrackError(f"ai-formula: analytic loop does not close (error {err:.3g} m)")
    length = path.length
    m = int(round(length / ds))
    s = np.arange(m) * (length / m)
    x, y, psi, k = path.evaluate(s)
    h = 0.5 * float(lane_width)
    return Track("ai-formula" if direction == "ccw" else "ai-formula-cw", np.column_stack([x, y]), psi, k,
                 length=length, lane_width=float(lane_width), road_left=h + SHOULDER,
                 road_right=3.0 * h + SHOULDER, markings=markings, boundaries=None, start_s=0.0,
                 source="built-in parametric course (docs/course.md section 2)")
