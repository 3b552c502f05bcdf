"""Scenarios: which objects stand or move where, as frozen data placed by station and lane offset.

A :class:`Scenario` is a tuple of :class:`ObjectSpec` (one object each) plus the ego robot's footprint.
Objects are placed in track coordinates (station ``s`` [m] along the reference, lateral ``offset_m`` [m],
left positive), so one scenario works on any track. Each spec may carry jitter ranges; every episode row
draws its own layout from its own generator (``realise``), so row i of a batch seeded ``seed + i`` is the
single env seeded ``seed + i``.

Kinds (``ObjectSpec.kind``) and their motion:

- ``cone``, ``box``: static (classes ``cone``, ``box``);
- ``parked``: a static AI Formula robot (class ``robot``);
- ``slow-robot``: an AI Formula robot driving ahead at ``speed_mps`` with its own pure-pursuit lane
  follower on the lane at ``offset_m`` (look-ahead 2 m); it passes through other objects (a ghost for
  them, not for the ego robot);
- ``pedestrian``: waits ``CURB_M`` = 2.5 m beyond one road edge, crosses the road at station ``s`` to the
  same place beyond the other edge at ``speed_mps``, waits ``wait_s``, walks back, waits ``wait_s``, ...;
  the first start is at ``phase_s`` (+ jitter) [s] after the reset. A pedestrian does not step off the
  curb while the robot is on the crossing or less than 3 m before it (``world.sim.YIELD_M``; the start
  waits), as people at a zebra do; ``s`` None: the
  centre of the track's first zebra crossing (the course's ``ZebraCrossing``), else half a lap;
- ``signal``: a signal at the stop line station ``s`` (None: the first ``StopLine`` across the driving
  lane, else the start station): red for ``red_s``, then green for ``green_s``, cycle offset ``phase_s``
  (+ jitter). It is not an obstacle (``ObjectClass.blocking`` False); crossing its stop line on red is a
  violation.

Built-ins (``builtin(name)``): ``cones``, ``parked``, ``slow-robot``, ``pedestrian``, ``signal``, ``mixed``;
stations are fractions of the lap (``s_frac``) so they fit any track. TOML files (``load(path)``) give
explicit layouts::

    name = "my-layout"
    [[object]]
    kind = "cone"
    s = 40.0          # [m] (or s_frac = 0.2)
    offset_m = 0.3    # [m], left positive

Validation (``Scenario.check(track)``, run when a simulation is built): objects off the course (centre
beyond the road edge by more than 1 m, or a station outside the lap) and static objects whose footprints
overlap raise a ConfigError naming the objects.
"""

from __future__ import annotations

import dataclasses
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from lanenav_gym.errors import ConfigError, check_known_keys, read_text
from lanenav_gym.spec import check_choice, param, validate
from lanenav_gym.world.objects import (OBJ_CLASS, OBJ_FIELDS, OBJ_H, OBJ_L, OBJ_W, OBJ_X, OBJ_Y, OBJ_YAW,
                                       OBJECT_CLASSES, class_id)

KINDS = ("cone", "box", "parked", "slow-robot", "pedestrian", "signal")
_KIND_CLASS = {"cone": "cone", "box": "box", "parked": "robot", "slow-robot": "robot",
               "pedestrian": "pedestrian", "signal": "signal"}
BUILTINS = ("cones", "parked", "slow-robot", "pedestrian", "signal", "mixed")

# motion rows (one per object): the kernel's view of an object's behaviour
MOT_STATIC, MOT_FOLLOW, MOT_PEDESTRIAN, MOT_SIGNAL = range(4)
# M_S, M_DNOW: the object's current station [m] and lateral offset [m] (moving objects update them)
(M_TYPE, M_SPEED, M_S, M_D, M_D0, M_D1, M_T0, M_PERIOD, M_RED, M_GREEN, M_WAIT, M_DNOW) = range(12)
MOT_FIELDS = 12
#: how far beyond the road edge [m] an object's centre may stand (signals, waiting pedestrians)
OFF_COURSE_M = 1.0
#: where a pedestrian waits between crossings, beyond the road edge [m]
CURB_M = 2.5


@dataclass(frozen=True)
class ObjectSpec:
    """One object of a scenario (track coordinates; jitters are uniform half-widths).

    Exactly one of ``s`` [m] and ``s_frac`` (fraction of the lap) places it along the track, except for
    ``pedestrian`` and ``signal``, which default to the course's zebra / stop line when both are None.
    ``length_m``/``width_m``/``height_m`` None take the class defaults (``OBJECT_CLASSES``).
    """

    kind: str
    s: float | None = param(None, kind="float", lo=-1e7, hi=1e7, optional=True, unit="m", doc="station")
    s_frac: float | None = param(None, kind="float", lo=0.0, hi=1.0, optional=True, doc="station / lap length")
    offset_m: float = param(0.0, lo=-50.0, hi=50.0, unit="m", doc="lateral offset, left positive")
    yaw_rad: float = param(0.0, lo=-math.pi, hi=math.pi, unit="rad", doc="yaw relative to the path heading")
    length_m: float | None = param(None, kind="float", lo=0.05, hi=10.0, optional=True, unit="m")
    width_m: float | None = param(None, kind="float", lo=0.05, hi=10.0, optional=True, unit="m")
    height_m: float | None = param(None, kind="float", lo=0.05, hi=10.0, optional=True, unit="m")
    speed_mps: float = param(0.0, lo=0.0, hi=5.0, unit="m/s", doc="slow-robot / pedestrian speed")
    s_jitter_m: float = param(0.0, lo=0.0, hi=1e4, unit="m")
    offset_jitter_m: float = param(0.0, lo=0.0, hi=10.0, unit="m")
    yaw_jitter_rad: float = param(0.0, lo=0.0, hi=math.pi, unit="rad")
    speed_jitter_mps: float = param(0.0, lo=0.0, hi=5.0, unit="m/s")
    phase_s: float = param(0.0, lo=0.0, hi=1e4, unit="s", doc="pedestrian first start / signal cycle offset")
    phase_jitter_s: float = param(0.0, lo=0.0, hi=1e4, unit="s")
    wait_s: float = param(4.0, lo=0.0, hi=1e4, unit="s", doc="pedestrian wait at the curb")
    red_s: float = param(6.0, lo=0.1, hi=1e4, unit="s", doc="signal red phase")
    green_s: float = param(10.0, lo=0.1, hi=1e4, unit="s", doc="signal green phase")
    name: str = ""

    def __post_init__(self) -> None:
        check_choice("ObjectSpec.kind", self.kind, KINDS)
        if not isinstance(self.name, str):
            raise ConfigError(f"ObjectSpec.name must be a string, got {self.name!r}")
        validate(self)
        if self.s is not None and self.s_frac is not None:
            raise ConfigError(f"object {self.label}: give s or s_frac, not both")
        if self.s is None and self.s_frac is None and self.kind not in ("pedestrian", "signal"):
            raise ConfigError(f"object {self.label}: needs a station (s [m] or s_frac)")
        if self.kind in ("slow-robot", "pedestrian") and self.speed_mps <= 0:
            raise ConfigError(f"object {self.label}: speed_mps must be > 0 for a {self.kind}, got {self.speed_mps}")

    @property
    def label(self) -> str:
        """How messages name the object."""
        return repr(self.name) if self.name else f"{self.kind!r}"

    @property
    def cls(self) -> int:
        """Its class id (``lanenav_gym.world.objects``)."""
        return class_id(_KIND_CLASS[self.kind])

    def size(self) -> tuple[float, float, float]:
        c = OBJECT_CLASSES[self.cls]
        return (self.length_m or c.length_m, self.width_m or c.width_m, self.height_m or c.height_m)


@dataclass(frozen=True)
class Scenario:
    """A set of objects and the ego robot's footprint (rectangle ``robot_length_m`` x ``robot_width_m``
    centred on the robot frame origin)."""

    name: str
    objects: tuple[ObjectSpec, ...] = field(default_factory=tuple)
    robot_length_m: float = param(1.0, lo=0.1, hi=5.0, unit="m", doc="ego footprint length (issue 12)")
    robot_width_m: float = param(0.7, lo=0.1, hi=5.0, unit="m", doc="ego footprint width (issue 12)")

    def __post_init__(self) -> None:
        validate(self)
        objs = tuple(self.objects)
        for o in objs:
            if not isinstance(o, ObjectSpec):
                raise ConfigError(f"Scenario.objects must hold ObjectSpec entries, got {o!r}")
        if len(objs) > 64:
            raise ConfigError(f"scenario {self.name!r}: at most 64 objects, got {len(objs)}")
        object.__setattr__(self, "objects", objs)

    def __len__(self) -> int:
        return len(self.objects)

    # -------------------------------------------------------------- placement
    def check(self, track) -> None:
        """ConfigError for an object off the course or overlapping another (nominal layout, no jitter)."""
        L = float(track.length)
        rows = []
        for k, o in enumerate(self.objects):
            if o.s is not None and not 0.0 <= o.s < L:
                raise ConfigError(f"scenario {self.name!r}: object {o.label} (#{k}) at s = {o.s} m is off the "
                                  f"course: stations are in [0, {L:.2f}) m on track {track.name!r}")
            s, d0, d1 = _nominal(o, track)
            for d in (() if o.kind == "pedestrian" else (d0,)):   # pedestrians wait beyond the curbs
                j = int(s / track.ds) % len(track.s)
                left, right = float(track.road_left[j]), float(track.road_right[j])
                if d > left + OFF_COURSE_M + 1e-9 or -d > right + OFF_COURSE_M + 1e-9:
                    raise ConfigError(
                        f"scenario {self.name!r}: object {o.label} (#{k}) at s = {s:.2f} m, offset {d:.2f} m is "
                        f"off the course: the road spans offsets [{-right:.2f}, {left:.2f}] m there (up to "
                        f"{OFF_COURSE_M} m beyond an edge is allowed)")
            if o.kind in ("cone", "box", "parked"):
                rows.append((k, o, s, d0))
        for a in range(len(rows)):
            for b in range(a + 1, len(rows)):
                ka, oa, sa, da = rows[a]
                kb, ob, sb, db = rows[b]
                gap = abs((sa - sb + 0.5 * L) % L - 0.5 * L)
                ra = 0.5 * min(oa.size()[:2])
                rb = 0.5 * min(ob.size()[:2])
                if math.hypot(gap, da - db) < ra + rb:
                    raise ConfigError(f"scenario {self.name!r}: objects {oa.label} (#{ka}, s = {sa:.2f} m) and "
                                      f"{ob.label} (#{kb}, s = {sb:.2f} m) overlap; move them apart")

    def realise(self, track, rng: np.random.Generator | None,
                table: tuple[NDArray, NDArray, NDArray] | None = None) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """One layout: ``(objects (K, 7) world state rows, motion (K, MOT_FIELDS))``. The jitters are one
        draw ``rng.uniform(-1, 1, (K, 5))`` (station, offset, yaw, speed, phase; None: the nominal layout).
        ``table``: ``self.table(track)``, precomputed (what a simulation does once)."""
        st, mot = self.realise_many(track, [rng], table)
        return st[0], mot[0]

    def realise_many(self, track, rngs: list[np.random.Generator | None],
                     table: tuple[NDArray, NDArray, NDArray] | None = None) -> tuple[NDArray, NDArray]:
        """Layouts for several rows at once, ``(n, K, 7)`` and ``(n, K, MOT_FIELDS)``; row r draws from
        ``rngs[r]`` exactly what ``realise(track, rngs[r])`` draws."""
        st0, mot0, jit_w = self.table(track) if table is None else table
        n, K = len(rngs), st0.shape[0]
        st = np.repeat(st0[None], n, axis=0)
        mot = np.repeat(mot0[None], n, axis=0)
        if K == 0:
            return st, mot
        u = np.stack([np.zeros((K, 5)) if rng is None else rng.uniform(-1.0, 1.0, (K, 5)) for rng in rngs])
        j = u * jit_w
        L = float(track.length)
        typ = mot[..., M_TYPE]
        mot[..., M_S] = (mot[..., M_S] + j[..., 0]) % L
        mot[..., M_D] += j[..., 1]
        ped = typ == MOT_PEDESTRIAN
        sig = typ == MOT_SIGNAL
        mot[..., M_DNOW] = np.where(ped, mot[..., M_D0], mot[..., M_D])
        st[..., OBJ_YAW] += j[..., 2]
        moving = (typ == MOT_FOLLOW) | ped
        mot[..., M_SPEED] = np.where(moving, np.maximum(0.05, mot[..., M_SPEED] + j[..., 3]), 0.0)
        cyc = np.where(sig, mot[..., M_RED] + mot[..., M_GREEN], 1.0)
        mot[..., M_T0] = np.where(ped, np.maximum(0.0, mot[..., M_T0] + j[..., 4]),
                                  np.where(sig, (mot[..., M_T0] + j[..., 4]) % cyc, 0.0))
        cross = np.abs(mot[..., M_D1] - mot[..., M_D0]) / np.where(ped, mot[..., M_SPEED], 1.0)
        mot[..., M_PERIOD] = np.where(ped, 2.0 * (cross + mot[..., M_WAIT]), 0.0)
        x, y, h = track.pose_at(mot[..., M_S].ravel(), mot[..., M_DNOW].ravel())
        st[..., OBJ_X] = x.reshape(n, K)
        st[..., OBJ_Y] = y.reshape(n, K)
        st[..., OBJ_YAW] += h.reshape(n, K)
        return st, mot

    def table(self, track) -> tuple[NDArray, NDArray, NDArray]:
        """The nominal layout on ``track`` before placement: (state rows (K, 7) with size, class and the
        yaw relative to the path; motion rows (K, MOT_FIELDS); jitter widths (K, 5))."""
        K = len(self.objects)
        st = np.zeros((K, OBJ_FIELDS))
        mot = np.zeros((K, MOT_FIELDS))
        jw = np.zeros((K, 5))
        for k, o in enumerate(self.objects):
            s, d0, d1 = _nominal(o, track)
            m = mot[k]
            m[M_S], m[M_D], m[M_DNOW] = s, d0, d0
            jw[k] = (o.s_jitter_m, 0.0 if o.kind in ("pedestrian", "signal") else o.offset_jitter_m,
                     o.yaw_jitter_rad, o.speed_jitter_mps, o.phase_jitter_s)
            yaw = o.yaw_rad
            m[M_SPEED] = o.speed_mps
            if o.kind == "slow-robot":
                m[M_TYPE] = MOT_FOLLOW
            elif o.kind == "pedestrian":
                m[M_TYPE] = MOT_PEDESTRIAN
                m[M_D0], m[M_D1] = d0, d1
                m[M_T0] = o.phase_s
                m[M_WAIT] = o.wait_s
                yaw = math.pi / 2 if d1 > d0 else -math.pi / 2
                jw[k, 2] = 0.0
            elif o.kind == "signal":
                m[M_TYPE] = MOT_SIGNAL
                m[M_RED], m[M_GREEN] = o.red_s, o.green_s
                m[M_T0] = o.phase_s
            st[k, OBJ_YAW] = yaw
            st[k, OBJ_L], st[k, OBJ_W], st[k, OBJ_H] = o.size()
            st[k, OBJ_CLASS] = o.cls
        return st, mot, jw

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, "robot_length_m": self.robot_length_m, "robot_width_m": self.robot_width_m,
                "objects": [{k: v for k, v in dataclasses.asdict(o).items() if v != _DEFAULTS[k]} | {"kind": o.kind}
                            for o in self.objects]}


_DEFAULTS = {f.name: f.default for f in dataclasses.fields(ObjectSpec)}


def _road(track, s: float) -> tuple[float, float]:
    j = int((s % track.length) / track.ds) % len(track.s)
    return float(track.road_left[j]), float(track.road_right[j])


def _driving_lane_stop_line(track):
    for sl in track.markings.stop_lines:
        if sl.d_min <= 0.0 <= sl.d_max:
            return sl
    return None


def _nominal(o: ObjectSpec, track) -> tuple[float, float, float]:
    """(station [m] in [0, L), offset [m], second offset [m]: the far curb of a pedestrian)."""
    L = float(track.length)
    if o.s is not None:
        s = float(o.s) % L
    elif o.s_frac is not None:
        s = (float(track.start_s) + o.s_frac * L) % L
    elif o.kind == "pedestrian":
        z = track.markings.zebras[0] if track.markings.zebras else None
        s = (0.5 * (z.s_start + z.s_end)) % L if z is not None else (track.start_s + 0.5 * L) % L
    else:  # signal
        sl = _driving_lane_stop_line(track)
        s = float(sl.s) % L if sl is not None else float(track.start_s) % L
    d0 = float(o.offset_m)
    d1 = d0
    if o.kind == "pedestrian":
        left, right = _road(track, s)
        d0, d1 = (left + CURB_M, -right - CURB_M) if o.offset_m >= 0 else (-right - CURB_M, left + CURB_M)
    elif o.kind == "signal" and o.offset_m == 0.0:
        left, _ = _road(track, s)
        d0 = d1 = left + 0.5
    return s, d0, d1


def builtin(name: str) -> Scenario:
    """A built-in scenario by name (``BUILTINS``); stations as fractions of the lap, seeded jitter."""
    check_choice("obstacle scenario", name, BUILTINS)
    C = ObjectSpec
    cones = (C("cone", s_frac=0.12, offset_m=0.0, s_jitter_m=4.0, offset_jitter_m=0.6, name="cone-1"),
             C("cone", s_frac=0.30, offset_m=0.2, s_jitter_m=4.0, offset_jitter_m=0.6, name="cone-2"),
             C("box", s_frac=0.50, offset_m=-0.2, s_jitter_m=4.0, offset_jitter_m=0.5, yaw_jitter_rad=0.8,
               name="box-1"),
             C("cone", s_frac=0.50, offset_m=2.6, s_jitter_m=4.0, offset_jitter_m=0.2, name="cone-beside"))
    parked = (C("parked", s_frac=0.25, offset_m=0.3, s_jitter_m=10.0, offset_jitter_m=0.4, yaw_jitter_rad=0.2,
                name="parked-1"),)
    slow = (C("slow-robot", s_frac=0.08, offset_m=0.0, s_jitter_m=3.0, speed_mps=1.0, speed_jitter_mps=0.2,
              name="slow-1"),)
    ped = (C("pedestrian", speed_mps=1.2, speed_jitter_mps=0.2, phase_s=20.0, phase_jitter_s=20.0, wait_s=4.0,
             name="pedestrian-1"),)
    sig = (C("signal", red_s=6.0, green_s=10.0, phase_jitter_s=8.0, name="signal-1"),)
    table = {
        "cones": cones,
        "parked": parked,
        "slow-robot": slow,
        "pedestrian": ped,
        "signal": sig,
        "mixed": (slow[0],
                  C("cone", s_frac=0.22, offset_m=0.0, s_jitter_m=3.0, offset_jitter_m=0.6, name="cone-1"),
                  C("box", s_frac=0.36, offset_m=0.0, s_jitter_m=3.0, offset_jitter_m=0.5, yaw_jitter_rad=0.8,
                    name="box-1"),
                  C("parked", s_frac=0.50, offset_m=0.2, s_jitter_m=3.0, offset_jitter_m=0.3,
                    yaw_jitter_rad=0.15, name="parked-1"),
                  C("cone", s_frac=0.62, offset_m=0.0, s_jitter_m=3.0, offset_jitter_m=0.6, name="cone-2"),
                  C("cone", s_frac=0.62, offset_m=2.7, s_jitter_m=3.0, offset_jitter_m=0.1, name="cone-beside"),
                  C("cone", s_frac=0.74, offset_m=0.1, s_jitter_m=3.0, offset_jitter_m=0.5, name="cone-3"),
                  ped[0], sig[0]),
    }
    return Scenario(name, table[name])


_SPEC_KEYS = [f.name for f in dataclasses.fields(ObjectSpec)]


def from_dict(data: dict[str, Any], source: str = "scenario", default_name: str | None = None) -> Scenario:
    """A Scenario from a mapping (the TOML layout); unknown keys raise ConfigError naming them.
    ``default_name``: the name when the mapping has none (``source`` if None)."""
    check_known_keys(f"{source}: key", data, ("name", "object", "robot_length_m", "robot_width_m"))
    objs = data.get("object", [])
    if not isinstance(objs, list):
        raise ConfigError(f"{source}: 'object' must be an array of tables ([[object]]), got {objs!r}")
    specs = []
    for k, o in enumerate(objs):
        if not isinstance(o, dict) or "kind" not in o:
            raise ConfigError(f"{source}: object #{k} must be a table with a 'kind' ({', '.join(KINDS)})")
        check_known_keys(f"{source}: object #{k} key", o, _SPEC_KEYS)
        try:
            specs.append(ObjectSpec(**o))
        except ConfigError as e:
            raise ConfigError(f"{source}: object #{k}: {e}") from None
    extra = {k: data[k] for k in ("robot_length_m", "robot_width_m") if k in data}
    name = data.get("name", default_name or source)
    if not isinstance(name, str):
        raise ConfigError(f"{source}: name must be a string, got {name!r}")
    try:
        return Scenario(name, tuple(specs), **extra)
    except ConfigError as e:
        raise ConfigError(f"{source}: {e}") from None


def load(path: str | os.PathLike) -> Scenario:
    """A scenario TOML file (format in the module docstring)."""
    import tomllib

    p = os.fspath(path)
    try:
        data = tomllib.loads(read_text(p, "scenario TOML file"))
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"scenario file {p}: not valid TOML ({e})") from None
    return from_dict(data, f"scenario file {p}", Path(p).stem)


def resolve(obstacles: Any) -> Scenario | None:
    """None, a Scenario, a built-in name or a TOML path -> Scenario (or None)."""
    if obstacles is None or isinstance(obstacles, Scenario):
        return obstacles
    if isinstance(obstacles, (str, os.PathLike)):
        text = os.fspath(obstacles)
        if text in BUILTINS:
            return builtin(text)
        if text.endswith(".toml") or os.path.sep in text:
            return load(text)
        from lanenav_gym.errors import close_matches

        close = close_matches(text, BUILTINS)
        hint = f" Did you mean {close[0]!r}?" if close else ""
        raise ConfigError(f"unknown obstacle scenario {text!r}.{hint} Allowed: {', '.join(BUILTINS)} or a "
                          f".toml file")
    raise ConfigError(f"obstacles must be None, a scenario name ({', '.join(BUILTINS)}), a .toml path or a "
                      f"Scenario, got {obstacles!r}")
