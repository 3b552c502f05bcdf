"""The built-in course ``ai-formula`` and its first version ``ai-formula-v1`` (docs: course.md).

``ai-formula`` follows the real loop of course.md section 1, defined on the **road centre** (= the painted
centre line), CCW, four left arcs of radius R = 18.5 m joined by four straights:

    S_W  west straight, heading south, 21.00 m   (s = 0 at its start: the start pose, as on the real
         course, just after the NW corner)
    A1   SW corner, left 90 deg - theta          (about 68 deg)
    S_D  diagonal, heading -theta (below east)
    A2   SE corner, left 90 deg + theta          (about 112 deg)
    S_E  east straight, heading north, 39.50 m
    A3   NE corner, left 90 deg
    S_N  north straight, heading west, 45.65 m
    A4   NW corner, left 90 deg

Closure: equal-radius arcs turning 2 pi in total add no net displacement (each arc's chord is
R (sin psi1 - sin psi0, cos psi0 - cos psi1), and these telescope to 0 over a closed heading sequence), so
the straights must close by themselves. With unit vectors south, (cos theta, -sin theta), north, west:

    x:  S_D cos(theta) - S_N = 0         ->  S_D cos(theta) = S_N = 45.65 m
    y: -S_W - S_D sin(theta) + S_E = 0   ->  S_D sin(theta) = S_E - S_W = 18.50 m

so theta = atan(18.50 / 45.65) = 22.06 deg (section 1: "about 22 deg"), S_D = hypot(45.65, 18.50) =
49.256 m (section 1: 49.26 m), A1 = 67.94 deg (21.94 m), A2 = 112.06 deg (36.18 m). Road-centre lap
155.41 m of straights + 2 pi 18.5 m = 271.65 m; box 45.65 + 2R = 82.65 m by 39.50 + 2R = 76.50 m.

The robot drives CCW in the inner (left-hand) lane. The track reference is the centre of that lane,
h = lane_width / 2 to the left (infield) of the road centre: same straights, corner radius R - h, lap
271.65 - 2 pi h m (260.65 m for the thesis's 3.5 m lanes, 261.28 m for the real 3.3 m). It starts at
(0, 0) heading -90 deg (south); the road centre starts at (-h, 0). The physical course therefore moves
by h when the lane width changes; its shape does not.

Cross-section (course.md section 2), offsets d from the driving-lane centre, + left (infield):
inner edge line +h (solid, dotted at the junction mouths), centre line -h (= road centre), opposite-lane
centre -2h, outer edge line -3h, kerbs at +h + 1.25 m and -3h - 1.25 m (road_left / road_right).

Markings (course.md section 1, the 2025 lane-line mesh) are given as *anchors* (element, distance into
the element along the reference [m]); on straights that distance is the same on every line:
centre line solid from the start of A4 round to 8.5 m into S_E, none to 12.5 m, dashed 5 m on / 4 m off
(measured along the centre line itself) from 12.5 m into S_E round A3 to 36.0 m into S_N, none over the
last 9.65 m of S_N (the crossing). Section 1 counts 10 dashes; its 92.06 m stretch holds 10 full 5 / 4
dashes and a 2.06 m eleventh, which we keep (the stretch ends are what perception and the zones see).
Zebra 41.0-45.25 m into S_N (0.4 m before A4), 8 bars parallel to traffic across both lanes. Stop lines:
own lane 27.5 m into S_N (before the T-junction); opposite lane just west of the crossing, 1.7 m past it
(as in section 2). Junction mouths J1-J5 (dotted 1.0 / 0.5 m, 0.30 m wide, 10 m): middle of S_W,
12.73 m into S_D and 24.0 m into S_E (section 1 gives no position: section 2's), 2-12 m and 29-39 m
into S_N. The solid centre line over A4 is inferred: section 1's "none for 9.7 m" after 36 m fills S_N
exactly, so A4 carries the solid line that runs on over S_W.

``ai-formula-v1`` is the first built-in version (course.md section 2): defined on the driving-lane
centre with R = 17 m corners, a 24 m west straight and a 20 deg diagonal, lap 265.0 m whatever the lane
width; its markings are the section-2 stations. It is kept because
``shared/data/ai-formula/lane_centre_1m.csv`` samples it.

``direction="cw"`` drives the outer lane clockwise (reference = CCW lane centre - lane_width), with the
markings mapped onto it. Everything is built analytically from straights and arcs and then sampled.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal, Union

import numpy as np
from numpy.typing import ArrayLike, NDArray

from lanenav_gym.errors import ConfigError, TrackError
from lanenav_gym.track.core import Track
from lanenav_gym.track.markings import LineMarking, Markings, StopLine, ZebraCrossing, span_length

__all__ = ["build", "build_v1", "Path", "Layout", "LAYOUTS", "element_table", "line_path",
           "R_ROAD", "S_W_ROAD", "S_E_ROAD", "S_N_ROAD"]

# ---- the real loop (course.md section 1), road centre
R_ROAD = 18.5            # [m] corner radius of the road centre
S_W_ROAD = 21.00         # [m] west straight
S_E_ROAD = 39.50         # [m] east straight
S_N_ROAD = 45.65         # [m] north straight
# ---- the first version (course.md section 2), driving-lane centre
R_V1 = 17.0              # [m] corner radius of the lane centre
S_W_V1 = 24.0            # [m] west straight
THETA_V1_DEG = 20.0      # [deg] diagonal below east
LAP_V1 = 265.0           # [m] lane-centre lap

SHOULDER = 1.25          # [m] edge line to kerb
DASH_ON, DASH_OFF = 5.0, 4.0
DOT_ON, DOT_OFF, DOT_WIDTH = 1.0, 0.5, 0.30
STOP_WIDTH = 0.30
ZEBRA_BARS, ZEBRA_BAR_W, ZEBRA_MARGIN = 8, 0.45, 0.125
IDS = ("S_W", "A1", "S_D", "A2", "S_E", "A3", "S_N", "A4")

#: (element id, distance [m] into it along the driving-lane reference); may run past the element's end
Anchor = tuple[str, float]


@dataclass(frozen=True)
class Layout:
    """A course variant as data: the element chain and the marking anchors.

    Args:
        name: track name of the CCW variant ("-cw" is appended for direction="cw").
        lengths: element lengths [m] on the defining line, in driving order from s = 0 (ids ``IDS``).
        turns: left turn of each element [rad] (0 = straight); they sum to 2 pi.
        on_road_centre: the defining line is the road centre (the lane centre is lane_width / 2 to its
            left) rather than the driving-lane centre itself.
        centre_solid, zebra: (start, end) anchors; centre_dashed: (start, end anchor or number of dashes).
        stop_own, stop_opposite: stop-line anchors of the driving lane / the opposite lane.
        junctions: (start, end) anchors of the dotted junction mouths of the inner edge line.
        source: provenance text of the Track.
    """

    name: str
    lengths: tuple[float, ...]
    turns: tuple[float, ...]
    on_road_centre: bool
    centre_solid: tuple[Anchor, Anchor]
    centre_dashed: tuple[Anchor, Union[Anchor, int]]
    zebra: tuple[Anchor, Anchor]
    stop_own: Anchor
    stop_opposite: Anchor
    junctions: tuple[tuple[Anchor, Anchor], ...]
    source: str

    def __post_init__(self) -> None:
        if len(self.lengths) != len(IDS) or len(self.turns) != len(IDS):
            raise ConfigError(f"Layout {self.name!r}: need {len(IDS)} elements {IDS}, got "
                              f"{len(self.lengths)} lengths and {len(self.turns)} turns")
        if not all(ln > 0 and math.isfinite(ln) for ln in self.lengths):
            raise ConfigError(f"Layout {self.name!r}: element lengths must be finite and > 0, "
                              f"got {self.lengths}")
        if abs(sum(self.turns) - 2 * math.pi) > 1e-9:
            raise ConfigError(f"Layout {self.name!r}: the turns must sum to 2 pi, got {sum(self.turns)!r}")
        anchors = [*self.centre_solid, self.centre_dashed[0], *self.zebra, self.stop_own, self.stop_opposite,
                   *(a for j in self.junctions for a in j)]
        if not isinstance(self.centre_dashed[1], int):
            anchors.append(self.centre_dashed[1])
        for el, dist in anchors:
            if el not in IDS or not (math.isfinite(dist) and dist >= 0):
                raise ConfigError(f"Layout {self.name!r}: anchor ({el!r}, {dist!r}) needs an element of "
                                  f"{IDS} and a distance >= 0")


def _real_loop() -> Layout:
    th = math.atan2(S_E_ROAD - S_W_ROAD, S_N_ROAD)
    s_d = math.hypot(S_N_ROAD, S_E_ROAD - S_W_ROAD)
    q = math.pi / 2
    turns = (0.0, q - th, 0.0, q + th, 0.0, q, 0.0, q)
    straights = {0: S_W_ROAD, 2: s_d, 4: S_E_ROAD, 6: S_N_ROAD}
    lengths = tuple(straights[i] if t == 0.0 else R_ROAD * t for i, t in enumerate(turns))
    zebra_end = 45.25
    return Layout(
        "ai-formula", lengths, turns, True,
        centre_solid=(("A4", 0.0), ("S_E", 8.5)),
        centre_dashed=(("S_E", 12.5), ("S_N", 36.0)),
        zebra=(("S_N", 41.0), ("S_N", zebra_end)),
        stop_own=("S_N", 27.5),
        stop_opposite=("S_N", zebra_end + 1.7),
        junctions=((("S_W", 5.5), ("S_W", 15.5)), (("S_D", 12.73), ("S_D", 22.73)),
                   (("S_E", 24.0), ("S_E", 34.0)), (("S_N", 2.0), ("S_N", 12.0)),
                   (("S_N", 29.0), ("S_N", 39.0))),
        source="built-in parametric course, the real loop (docs/course.md section 1)")


def _first_version() -> Layout:
    th = math.radians(THETA_V1_DEG)
    s_d = (LAP_V1 - 2.0 * math.pi * R_V1 - 2.0 * S_W_V1) / (1.0 + math.sin(th) + math.cos(th))
    turns = tuple(math.radians(a) for a in (0.0, 70.0, 0.0, 110.0, 0.0, 90.0, 0.0, 90.0))
    straights = {0: S_W_V1, 2: s_d, 4: S_W_V1 + s_d * math.sin(th), 6: s_d * math.cos(th)}
    lengths = tuple(straights[i] if t == 0.0 else R_V1 * t for i, t in enumerate(turns))

    def st(s: float) -> Anchor:                     # section 2 gives lane-centre stations
        return ("S_W", s)

    return Layout(
        "ai-formula-v1", lengths, turns, False,
        centre_solid=(("A4", 0.0), st(132.0)),
        centre_dashed=(st(136.0), 11),
        zebra=(st(233.82), st(237.82)),
        stop_own=st(220.42),
        stop_opposite=st(239.52),
        junctions=tuple((st(a), st(b)) for a, b in ((7.0, 17.0), (57.5, 67.5), (149.7, 159.7), (194.9, 204.9),
                                                    (221.9, 231.9))),
        source="built-in parametric course, first version (docs/course.md section 2)")


LAYOUTS: dict[str, Layout] = {"ai-formula": _real_loop(), "ai-formula-v1": _first_version()}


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


def _layout(variant: str) -> Layout:
    try:
        return LAYOUTS[variant]
    except KeyError:
        raise ConfigError(f"unknown ai-formula variant {variant!r}; allowed: {', '.join(LAYOUTS)}") from None


def line_path(variant: str = "ai-formula", lane_width: float = 3.5, offset: float = 0.0) -> Path:
    """The CCW line at ``offset`` [m] (+ left, infield) from the driving-lane centre, as a Path.

    ``offset=0`` is the track reference (start (0, 0), heading -90 deg); ``offset=-lane_width/2`` the road
    centre = centre line; ``offset=-lane_width`` the opposite-lane centre. Straights keep their lengths, an
    arc of radius r on the lane centre becomes r - offset.
    """
    lay = _layout(variant)
    d = float(offset) + (0.5 * float(lane_width) if lay.on_road_centre else 0.0)   # from the defining line
    lengths, curv = [], []
    for ln, t in zip(lay.lengths, lay.turns):
        if t == 0.0:
            lengths.append(ln)
            curv.append(0.0)
        else:
            r = ln / t - d
            lengths.append(r * t)
            curv.append(1.0 / r)
    return Path(tuple(lengths), tuple(curv), float(offset), 0.0, -math.pi / 2)


def element_table(variant: str = "ai-formula", lane_width: float = 3.5, offset: float = 0.0
                  ) -> list[tuple[str, float, float]]:
    """The loop as (id, length [m], curvature [1/m]) in driving order from s = 0, on the CCW line at
    ``offset`` from the driving-lane centre (see ``line_path``)."""
    p = line_path(variant, lane_width, offset)
    return list(zip(IDS, p.lengths, p.curvatures))


def _cw_path(ccw: Path, lane_width: float) -> Path:
    """Opposite-lane centre (CCW offset -lane_width), driven clockwise, starting abreast of s = 0."""
    lengths, curv = [], []
    for ln, k in zip(reversed(ccw.lengths), reversed(ccw.curvatures)):
        if k == 0.0:
            lengths.append(ln)
            curv.append(0.0)
        else:
            r = 1.0 / k + lane_width
            lengths.append(r * ln * k)
            curv.append(-1.0 / r)
    return Path(tuple(lengths), tuple(curv), ccw.x0 - lane_width, ccw.y0, ccw.psi0 + math.pi)


def _station(path: Path, a: Anchor) -> float:
    """Reference station [m] of an anchor (wrapped into [0, length))."""
    el, dist = a
    return float((path.starts[IDS.index(el)] + dist) % path.length)


def _ccw_markings(lay: Layout, path: Path, lane_width: float, line_width: float, junctions: bool,
                  opposite_lane_markings: bool, centre_line: str) -> Markings:
    lap = path.length
    h = 0.5 * lane_width
    lines: list[LineMarking] = []
    # Inner edge line (+h): solid, broken into dotted junction mouths J1-J5.
    if junctions:
        jun = sorted((_station(path, a), _station(path, b)) for a, b in lay.junctions)
        for a, b in jun:
            lines.append(LineMarking(h, DOT_WIDTH, a, b, "dotted", DOT_ON, DOT_OFF))
        ends = [b for _, b in jun]
        starts = [a for a, _ in jun[1:]] + [jun[0][0]]
        for b, a in zip(ends, starts):
            lines.append(LineMarking(h, line_width, b, a, "solid"))
    else:
        lines.append(LineMarking(h, line_width, 0.0, 0.0, "solid"))
    # Centre line (-h): solid stretch, gap, dashed stretch (5 on / 4 off along the line itself), gap.
    if centre_line == "mixed":
        lines.append(LineMarking(-h, line_width, _station(path, lay.centre_solid[0]),
                                 _station(path, lay.centre_solid[1]), "solid"))
        d0, d1 = lay.centre_dashed
        s0 = _station(path, d0)
        if isinstance(d1, int):
            lam = d1 * DASH_ON + (d1 - 1) * DASH_OFF
            sig0 = float(path.offset_station(s0, -h))
            s1 = float(path.station_of_offset_arclength(sig0 + lam, -h))
        else:
            s1 = _station(path, d1)
        lines.append(LineMarking(-h, line_width, s0, s1, "dashed", DASH_ON, DASH_OFF))
    else:
        lines.append(LineMarking(-h, line_width, 0.0, 0.0, "solid"))
    # Outer edge line (-3h): solid all round.
    lines.append(LineMarking(-3.0 * h, line_width, 0.0, 0.0, "solid"))
    d_min, d_max = -3.0 * h + ZEBRA_MARGIN, h - ZEBRA_MARGIN
    gap = (d_max - d_min - ZEBRA_BARS * ZEBRA_BAR_W) / (ZEBRA_BARS - 1)
    zebras = (ZebraCrossing(_station(path, lay.zebra[0]), _station(path, lay.zebra[1]), d_min, d_max,
                            ZEBRA_BARS, ZEBRA_BAR_W, gap),)
    stops = [StopLine(_station(path, lay.stop_own), -h, h, STOP_WIDTH)]
    if opposite_lane_markings:
        stops.append(StopLine(_station(path, lay.stop_opposite), -3.0 * h, -h, STOP_WIDTH))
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


def _build(variant: str, lane_width: float, line_width: float, junctions: bool, opposite_lane_markings: bool,
           direction: str, centre_line: str, ds: float) -> Track:
    lay = _layout(variant)
    nm = lay.name
    if not (isinstance(lane_width, (int, float)) and 2.5 <= lane_width <= 5.0):
        raise ConfigError(f"{nm} lane_width must be a number in [2.5, 5.0] m, got {lane_width!r}")
    if not (isinstance(line_width, (int, float)) and 0.05 <= line_width <= 0.5):
        raise ConfigError(f"{nm} line_width must be a number in [0.05, 0.5] m, got {line_width!r}")
    if direction not in ("ccw", "cw"):
        raise ConfigError(f"{nm} direction must be 'ccw' or 'cw', got {direction!r}")
    if centre_line not in ("mixed", "solid"):
        raise ConfigError(f"{nm} centre_line must be 'mixed' or 'solid', got {centre_line!r}")
    if not (isinstance(ds, (int, float)) and 0.01 <= ds <= 1.0):
        raise ConfigError(f"{nm} ds must be a number in [0.01, 1.0] m, got {ds!r}")
    for opt, v in (("junctions", junctions), ("opposite_lane_markings", opposite_lane_markings)):
        if not isinstance(v, bool):
            raise ConfigError(f"{nm} {opt} must be True or False, got {v!r}")

    lw = float(lane_width)
    ccw = line_path(variant, lw, 0.0)
    markings = _ccw_markings(lay, ccw, lw, float(line_width), junctions, opposite_lane_markings, centre_line)
    path = ccw
    if direction == "cw":
        path = _cw_path(ccw, lw)
        markings = _reverse_markings(markings, ccw, lw, path.length, opposite_lane_markings)
    err = path.closure_error()
    if err > 1e-9:
        raise TrackError(f"{nm}: analytic loop does not close (error {err:.3g} m)")
    length = path.length
    m = int(round(length / ds))
    s = np.arange(m) * (length / m)
    x, y, psi, k = path.evaluate(s)
    h = 0.5 * lw
    return Track(nm if direction == "ccw" else nm + "-cw", np.column_stack([x, y]), psi, k,
                 length=length, lane_width=lw, road_left=h + SHOULDER,
                 road_right=3.0 * h + SHOULDER, markings=markings, boundaries=None, start_s=0.0,
                 source=lay.source)


def build(*, lane_width: float = 3.5, line_width: float = 0.15, junctions: bool = True,
          opposite_lane_markings: bool = True, direction: Literal["ccw", "cw"] = "ccw",
          centre_line: Literal["mixed", "solid"] = "mixed", ds: float = 0.1) -> Track:
    """Build the ``ai-formula`` course: the real loop of course.md section 1 (see the module docstring).

    Args:
        lane_width: lane width [m] line centre to line centre (thesis 3.5; real course 3.3), 2.5..5.0.
        line_width: painted line width [m] (0.15; real course 0.20), 0.05..0.5.
        junctions: break the inner edge line into dotted junction mouths J1-J5.
        opposite_lane_markings: also paint the opposite lane's stop line (SL2 for ccw, SL1 for cw).
        direction: "ccw" drives the inner lane (271.65 - pi lane_width m: 260.65 m for 3.5 m lanes);
            "cw" drives the outer lane clockwise (271.65 + pi lane_width m) with the markings mapped onto it.
        centre_line: "mixed" = solid / gaps / dashes as on the course, "solid" = solid all round
            (easier curriculum).
        ds: sample spacing [m] (0.01..1.0).
    """
    return _build("ai-formula", lane_width, line_width, junctions, opposite_lane_markings, direction,
                  centre_line, ds)


def build_v1(*, lane_width: float = 3.5, line_width: float = 0.15, junctions: bool = True,
             opposite_lane_markings: bool = True, direction: Literal["ccw", "cw"] = "ccw",
             centre_line: Literal["mixed", "solid"] = "mixed", ds: float = 0.1) -> Track:
    """Build ``ai-formula-v1``, the first version (course.md section 2): lane-centre lap 265.0 m for any
    lane width ("cw": 265 + 2 pi lane_width m); same options as :func:`build`."""
    return _build("ai-formula-v1", lane_width, line_width, junctions, opposite_lane_markings, direction,
                  centre_line, ds)
