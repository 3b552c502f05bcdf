"""Scenes for training and evaluating lane perception: procedural marked tracks and random robot poses.

A *procedural marked track* is a smooth random closed loop (Fourier-perturbed circle, minimum radius
checked) with the two-lane cross-section of the ``ai-formula`` course: a left edge line (solid, with
dotted junction mouths), a centre line mixing solid and dashed stretches, an outer edge line, and a few
zebra crossings and stop lines. The robot drives the left lane; the reference line is its centre.
Everything is a deterministic function of the seed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from lanenav_gym.errors import ConfigError
from lanenav_gym.track.stations import ZEBRA_LEAD_M
from lanenav_gym.spec import param, validate


def procedural_track(seed: int, ds: float = 0.1):
    """A random two-lane marked track (length ~200-500 m) as a :class:`lanenav_gym.track.core.Track`."""
    from lanenav_gym.track.core import Track
    from lanenav_gym.track.geometry import resample_closed_spline
    from lanenav_gym.track.markings import LineMarking, Markings, StopLine, ZebraCrossing

    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 2024]))
    for _ in range(50):
        r0 = rng.uniform(30.0, 70.0)
        th = np.linspace(0.0, 2 * np.pi, 720, endpoint=False)
        r = np.ones_like(th)
        for k in range(2, 6):
            r += rng.uniform(0.0, 0.22 / k) * np.cos(k * th + rng.uniform(0, 2 * np.pi))
        pts = np.column_stack((r0 * r * np.cos(th), r0 * r * np.sin(th)))
        res = resample_closed_spline(pts, ds)
        if np.min(1.0 / np.maximum(np.abs(res.curvature), 1e-9)) >= 14.0:
            break
    else:  # pragma: no cover - the loop practically always succeeds
        raise ConfigError(f"procedural_track: no valid loop for seed {seed}")
    L = res.length
    w = float(rng.uniform(3.2, 3.7))
    lw = float(rng.uniform(0.12, 0.2))
    lines: list = []
    # left edge: solid with 0-3 dotted junction mouths
    n_j = int(rng.integers(0, 4))
    starts = np.sort(rng.uniform(0, L - 15, n_j)) if n_j else np.zeros(0)
    cur = 0.0
    for a in starts:
        if a - cur > 3.0:
            lines.append(LineMarking(w / 2, lw, cur, a))
            lines.append(LineMarking(w / 2, 2 * lw, a, a + 10.0, "dotted", 1.0, 0.5))
            cur = a + 10.0
    lines.append(LineMarking(w / 2, lw, cur, 0.0))  # to the end of the lap (whole lap when cur == 0)
    # centre line: alternating solid / dashed stretches with short gaps
    s = 0.0
    while s < L - 20.0:
        seg = float(rng.uniform(20.0, 90.0))
        end = min(s + seg, L - 1.0)
        if rng.random() < 0.55:
            on = float(rng.uniform(3.0, 6.0))
            lines.append(LineMarking(-w / 2, lw, s, end, "dashed", on, float(rng.uniform(3.0, 6.0))))
        else:
            lines.append(LineMarking(-w / 2, lw, s, end))
        s = end + (float(rng.uniform(2.0, 8.0)) if rng.random() < 0.3 else 0.0)
    lines.append(LineMarking(-1.5 * w, lw))  # outer edge
    zebras, stops = [], []
    for _ in range(int(rng.integers(0, 3))):
        a = float(rng.uniform(0, L - 6))
        d_min, d_max = -1.5 * w + 0.125, w / 2 - 0.125
        nb = int((d_max - d_min + 0.45) // 0.9)
        zebras.append(ZebraCrossing(a, a + 4.0, d_min, d_max, nb, 0.45, 0.45))
        if rng.random() < 0.5 and a > 3.0:
            stops.append(StopLine(a - 2.0, -w / 2, w / 2, 0.3))
    road_left = w / 2 + float(rng.uniform(0.8, 1.6))
    road_right = 1.5 * w + float(rng.uniform(0.8, 1.6))
    markings = Markings(lines=tuple(lines), zebras=tuple(zebras), stop_lines=tuple(stops))
    return Track(f"marked:{seed}", res.xy, res.heading, res.curvature, length=L, lane_width=w,
                 road_left=road_left, road_right=road_right, markings=markings, source="procedural")


def track_by_name(name: str):
    """``"ai-formula"``, ``"ai-formula-cw"``, ``"ai-formula-solid"``, ``"marked:<seed>"`` or any name
    ``lanenav_gym.tracks.load`` accepts."""
    if name.startswith("marked:"):
        return procedural_track(int(name.split(":", 1)[1]))
    from lanenav_gym import tracks  # loads and caches every built-in track

    return tracks.load("ai-formula", **AI_FORMULA_VARIANTS[name]) if name in AI_FORMULA_VARIANTS else tracks.load(name)


#: the ai-formula variants of the training scenes: name -> options of ``tracks.load("ai-formula", ...)``
AI_FORMULA_VARIANTS: dict[str, dict[str, Any]] = {
    "ai-formula-cw": {"direction": "cw"},
    "ai-formula-solid": {"centre_line": "solid", "junctions": False},
    "ai-formula-3.3": {"lane_width": 3.3, "line_width": 0.2},
}


@dataclass(frozen=True)
class PoseSampling:
    """Random robot poses around the reference line: uniform station, lateral offset +-offset_m [m],
    heading error +-heading_rad [rad]."""

    offset_m: float = param(0.7, kind="float", lo=0.0, hi=10.0, unit="m")
    heading_rad: float = param(0.15, kind="float", lo=0.0, hi=3.14159, unit="rad")

    def __post_init__(self) -> None:
        validate(self)
        for name in ("offset_m", "heading_rad"):
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
                raise ConfigError(f"PoseSampling.{name} must be a finite number >= 0, got {v!r}")

    def sample(self, track, rng: np.random.Generator, n: int = 1) -> tuple[NDArray, NDArray]:
        """(n, 3) world poses and their stations (n,)."""
        s = rng.uniform(0.0, track.length, n)
        e = rng.uniform(-self.offset_m, self.offset_m, n)
        x, y, h = track.pose_at(s, e)
        phi = np.asarray(h) + rng.uniform(-self.heading_rad, self.heading_rad, n)
        return np.column_stack((x, y, phi)), s


@dataclass(frozen=True)
class ObjectSampling:
    """Random world objects placed on and beside the road ahead of the robot, for detection training.

    Per frame ``n`` objects, n uniform in [0, max_objects]; each at a station uniform in
    [s + ahead_min_m, s + ahead_max_m] (s: the robot's station) and a lateral offset uniform over the road
    surface (signals: beside the road edge), with a class drawn by ``class_weights`` (order of
    ``world.objects.OBJECT_CLASSES``: cone, box, robot, pedestrian, signal), its default size scaled by
    1 +- size_jitter, and a yaw along the track (robots, signals; robots sometimes reversed) or uniform
    (cones, boxes, pedestrians). Footprints do not overlap each other or the robot (rejection).
    """

    max_objects: int = param(6, kind="int", lo=0, hi=64)
    ahead_min_m: float = param(1.5, kind="float", lo=-50.0, hi=100.0, unit="m")
    ahead_max_m: float = param(28.0, kind="float", lo=0.0, hi=200.0, unit="m")
    size_jitter: float = param(0.15, kind="float", lo=0.0, hi=0.5)
    class_weights: tuple[float, ...] = (0.3, 0.2, 0.2, 0.2, 0.1)

    def __post_init__(self) -> None:
        validate(self)
        from lanenav_gym.world.objects import OBJECT_CLASSES

        w = tuple(float(v) for v in self.class_weights)
        if len(w) != len(OBJECT_CLASSES) or min(w) < 0 or sum(w) <= 0 or not all(map(math.isfinite, w)):
            raise ConfigError(f"ObjectSampling.class_weights must be {len(OBJECT_CLASSES)} finite weights >= 0 "
                              f"with a positive sum, got {self.class_weights!r}")
        object.__setattr__(self, "class_weights", w)
        if self.ahead_max_m <= self.ahead_min_m:
            raise ConfigError(f"ObjectSampling.ahead_max_m ({self.ahead_max_m!r}) must exceed ahead_min_m "
                              f"({self.ahead_min_m!r})")

    def sample(self, track, rng: np.random.Generator, pose: NDArray, s: float) -> NDArray[np.float64]:
        """A (n, 7) object array (``world.objects`` rows, world frame) around the robot at ``pose``."""
        from lanenav_gym.world.objects import OBJECT_CLASSES, OBJ_FIELDS

        n = int(rng.integers(0, self.max_objects + 1))
        p = np.asarray(self.class_weights) / sum(self.class_weights)
        rows: list[list[float]] = []
        taken = [(float(pose[0]), float(pose[1]), 1.0)]
        for _ in range(n):
            for _try in range(10):
                cls = int(rng.choice(len(OBJECT_CLASSES), p=p))
                oc = OBJECT_CLASSES[cls]
                f = 1.0 + rng.uniform(-self.size_jitter, self.size_jitter, 3)
                ln, wd, ht = oc.length_m * f[0], oc.width_m * f[1], oc.height_m * f[2]
                ahead = self.ahead_min_m + (self.ahead_max_m - self.ahead_min_m) * rng.random() ** 1.7
                st = (s + ahead) % track.length
                i = int(st / track.ds) % len(track.s)
                left, right = float(track.road_left[i]), float(track.road_right[i])
                if oc.shape == "signal":
                    off = left + rng.uniform(0.2, 0.8) if rng.random() < 0.5 else -right - rng.uniform(0.2, 0.8)
                else:
                    off = rng.uniform(-right + 0.5 * wd, left - 0.5 * wd)
                x, y, hd = track.pose_at(np.array([st]), np.array([off]))
                if oc.shape in ("robot", "signal"):
                    yaw = float(hd[0]) + rng.normal(0.0, 0.1) + (math.pi if rng.random() < 0.25 else 0.0)
                else:
                    yaw = rng.uniform(-math.pi, math.pi)
                r = 0.5 * math.hypot(ln, wd)
                if all(math.hypot(x[0] - a, y[0] - b) > r + rb + 0.1 for a, b, rb in taken):
                    taken.append((float(x[0]), float(y[0]), r))
                    rows.append([float(x[0]), float(y[0]), yaw, ln, wd, ht, float(cls)])
                    break
        return np.asarray(rows, dtype=float).reshape(-1, OBJ_FIELDS)


TRAIN_TRACKS: tuple[str, ...] = ("ai-formula", "ai-formula-cw", "ai-formula-solid", "ai-formula-3.3") + tuple(
    f"marked:{i}" for i in range(12))
HELDOUT_TRACKS: tuple[str, ...] = tuple(f"marked:{i}" for i in range(100, 106)) + ("random:7", "suzuka")


class FrameSampler:
    """Random labelled camera frames from a set of tracks (renderers built once per track).

    Args:
        tracks: track names (see :func:`track_by_name`) or Track objects.
        effects: Effects preset name or Effects (default: domain randomisation).
        poses: PoseSampling of ordinary frames; ``hard_fraction`` of frames use 2x the ranges.
        zebra_fraction: fraction of frames placed up to ``stations.ZEBRA_LEAD_M`` (12 m) before a zebra
            crossing or stop line (hard negatives).
        camera_pool: number of randomised cameras drawn once (``Effects.camera_randomisation``) and reused;
            0 = the nominal camera only.
        seed: seed of the camera pool and scene layouts.
        objects: random world objects per frame (None: none, the frames are exactly those without it);
            the (K, 7) array is ``tags["objects"]``, the labels and boxes ``frame.objects``, and the signal
            lamps are green with probability 1/2 (``tags["signal_green"]``).
    """

    def __init__(self, tracks=TRAIN_TRACKS, effects="dr", poses: PoseSampling | None = None,
                 hard_fraction: float = 0.2, zebra_fraction: float = 0.1, camera_pool: int = 24,
                 seed: int = 0, camera_config=None, objects: ObjectSampling | None = None) -> None:
        from lanenav_gym.camera.model import Camera, CameraConfig
        from lanenav_gym.camera.render import Effects, Renderer

        fx = Effects.preset(effects) if isinstance(effects, str) else effects
        self.effects = fx
        self.poses = poses if poses is not None else PoseSampling()
        self.hard_fraction = float(hard_fraction)
        self.zebra_fraction = float(zebra_fraction)
        if objects is not None and not isinstance(objects, ObjectSampling):
            raise ConfigError(f"FrameSampler: objects must be an ObjectSampling or None, got {objects!r}")
        self.objects = objects
        base = camera_config if camera_config is not None else CameraConfig()
        rng = np.random.default_rng(np.random.SeedSequence([int(seed), 99]))
        self.cameras = [Camera(base)]
        if camera_pool and fx.p_camera > 0:
            self.cameras += [Camera(fx.camera_randomisation.sample(base, rng)) for _ in range(int(camera_pool))]
        import dataclasses as _dc

        self._fx_no_cam = _dc.replace(fx, p_camera=0.0)
        self.tracks = [track_by_name(t) if isinstance(t, str) else t for t in tracks]
        self.renderers = [Renderer(t, self.cameras[0], effects=self._fx_no_cam, seed=int(seed) + i)
                          for i, t in enumerate(self.tracks)]
        self._hazards = []
        for t in self.tracks:
            m = t.markings
            self._hazards.append(np.array([z.s_start for z in m.zebras] + [st.s for st in m.stop_lines], float))

    def sample(self, rng: np.random.Generator, track_index: int | None = None):
        """One random frame: (Frame, track index, pose (3,), station, tags dict)."""
        k = int(rng.integers(len(self.tracks))) if track_index is None else int(track_index)
        tr, rd = self.tracks[k], self.renderers[k]
        tags = {}
        u = rng.random()
        if u < self.zebra_fraction and self._hazards[k].size:
            s0 = float(rng.choice(self._hazards[k])) - float(rng.uniform(0.0, ZEBRA_LEAD_M))
            e = rng.uniform(-self.poses.offset_m, self.poses.offset_m)
            x, y, h = tr.pose_at(np.array([s0 % tr.length]), np.array([e]))
            pose = np.array([x[0], y[0], h[0] + rng.uniform(-self.poses.heading_rad, self.poses.heading_rad)])
            s = s0 % tr.length
            tags["hazard"] = True
        else:
            ps = self.poses
            if u < self.zebra_fraction + self.hard_fraction:
                ps = PoseSampling(2 * ps.offset_m, 2 * ps.heading_rad)
                tags["hard"] = True
            p, sv = ps.sample(tr, rng, 1)
            pose, s = p[0], float(sv[0])
        use_pool = self.effects.p_camera > 0 and len(self.cameras) > 1 and rng.random() < self.effects.p_camera
        cam = self.cameras[int(rng.integers(1, len(self.cameras)))] if use_pool else self.cameras[0]
        if self.objects is None:
            frame = rd.render(pose, rng, self._fx_no_cam, camera=cam)
        else:
            objs = self.objects.sample(tr, rng, pose, s)
            green = bool(rng.random() < 0.5)
            tags["objects"], tags["signal_green"] = objs, green
            frame = rd.render(pose, rng, self._fx_no_cam, camera=cam, objects=objs, signal_green=green)
        return frame, k, pose, s, tags


def stadium_track(straight: float = 60.0, radius: float = 20.0, lane_width: float = 3.5, ds: float = 0.1,
                  dashed: bool = True, zebra: bool = True):
    """A small analytic test track: two straights joined by semicircles (CCW), start at the first straight.

    Markings: solid left edge (+w/2), centre line (-w/2) dashed 5 m / 4 m over the first straight
    (``dashed``) and solid elsewhere, solid outer edge (-3w/2), a zebra crossing 40-44 m (``zebra``)."""
    from lanenav_gym.track.core import Track
    from lanenav_gym.track.markings import LineMarking, Markings, ZebraCrossing

    S, R = float(straight), float(radius)
    L = 2 * S + 2 * np.pi * R
    m = int(round(L / ds))
    s = np.arange(m) * (L / m)
    x, y, h, k = (np.empty(m) for _ in range(4))
    a = s < S
    x[a], y[a], h[a], k[a] = s[a], 0.0, 0.0, 0.0
    b = (s >= S) & (s < S + np.pi * R)
    t = (s[b] - S) / R
    x[b], y[b], h[b], k[b] = S + R * np.sin(t), R - R * np.cos(t), t, 1.0 / R
    c = (s >= S + np.pi * R) & (s < 2 * S + np.pi * R)
    u = s[c] - S - np.pi * R
    x[c], y[c], h[c], k[c] = S - u, 2 * R, np.pi, 0.0
    d = s >= 2 * S + np.pi * R
    t = (s[d] - 2 * S - np.pi * R) / R
    x[d], y[d], h[d], k[d] = -R * np.sin(t), R + R * np.cos(t), np.pi + t, 1.0 / R
    w = float(lane_width)
    lines = [LineMarking(w / 2, 0.15), LineMarking(-1.5 * w, 0.15)]
    if dashed:
        lines += [LineMarking(-w / 2, 0.15, 0.0, S, "dashed", 5.0, 4.0), LineMarking(-w / 2, 0.15, S, 0.0)]
    else:
        lines.append(LineMarking(-w / 2, 0.15))
    zebras = (ZebraCrossing(40.0, 44.0, -1.5 * w + 0.125, w / 2 - 0.125, int((2 * w - 0.25 + 0.45) // 0.9),
                            0.45, 0.45),) if zebra and S > 45 else ()
    return Track("stadium", np.column_stack((x, y)), h, k, length=L, lane_width=w, road_left=w / 2 + 1.25,
                 road_right=1.5 * w + 1.25, markings=Markings(lines=tuple(lines), zebras=zebras),
                 source="test")
