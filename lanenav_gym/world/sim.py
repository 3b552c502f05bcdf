"""The objects of a batch: per-row layouts, their motion, collision checks and the obstacle observation.

``ObjectWorld`` belongs to a ``BatchSim`` built with ``SimConfig(obstacles=...)`` (None: no world and no
cost). After each control period the core calls ``step``: one compiled pass per row that moves the objects
to the new time (slow robots: pure pursuit at 2 m on their lane, 2 Euler substeps per period;
pedestrians and signals: closed-form functions of time), measures the clearance between the robot
footprint (``Scenario.robot_length_m`` x ``robot_width_m``, centred on the robot frame origin, oriented
with the heading) and each blocking object's footprint (``lanenav_gym.world.geometry``), ends the episode
on contact (terminated, the departure penalty as reward term), detects stop-line crossings on red, and
fills the observation parts.

Observation parts (float32):

- ``obstacles`` (N, K_OBS, OBSTACLE_FIELDS): the ``K_OBS`` nearest blocking objects (by centre distance),
  rows ``[x, y, yaw, length, width, class, seen, speed, ds, d, age_s]``: centre (x forward, y left) [m] and
  yaw [rad] in the robot frame (for a moving object its direction of motion), footprint [m], class id, seen
  flag (0: empty row, all zeros), speed [m/s], station distance ahead of the robot ``ds`` [m] (wrapped to
  (-L/2, L/2]), the object's lateral offset ``d`` from the reference [m] (left positive) and the age of
  the information ``age_s`` [s] (0 here; a detection sensor's time since the object was last detected);
- ``scene`` (N, SCENE_FIELDS): ``[signal_present, signal_red, stop_dist_m, signal_switch_s, zebra_present,
  zebra_dist_m, zebra_occupied, alt_lane_m]``: distances [m] from the robot's front (s + half length) to
  the stop line and to the start of the zebra (negative once passed), time [s] to the next signal change,
  ``zebra_occupied`` 1 when a pedestrian is on the road at the crossing or walking within OCCUPY_M = 2 m
  of it, ``alt_lane_m`` the offset [m] of
  the neighbouring lane 8 m ahead (-lane width for a lane on the right, +lane width on the left; on a road
  without a second lane the shift towards the wider side that keeps the robot centre SQUEEZE_EDGE_M = 1 m
  inside the edge; 0: no room).

A signal violation is the robot's front crossing the stop line's station while the signal is red, with the
robot in the stop line's lateral span.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from numpy.typing import NDArray

from lanenav_gym.sim.core import (_EY, _NB, _NF, _NP, _P_DT, _P_HALFLANE, _P_WDEP, _PHI, _R_DEP, _REWARD, _S,
                                  _T, _TERM, _TRUNC, _X, _Y)
from lanenav_gym.track.kernels import kernel_arrays, point_at, project_row
from lanenav_gym.world.geometry import BLOCKING, SHAPE_IS_CIRCLE, footprint_distance
from lanenav_gym.world.objects import OBJ_FIELDS
from lanenav_gym.world.scenario import (M_D, M_D0, M_D1, M_DNOW, M_GREEN, M_PERIOD, M_RED, M_S, M_SPEED, M_T0,
                                        M_TYPE, M_WAIT, MOT_FIELDS, MOT_FOLLOW, MOT_PEDESTRIAN, MOT_SIGNAL,
                                        Scenario)

K_OBS = 8
OBSTACLE_FIELDS = 11
OBSTACLE_NAMES = ("x", "y", "yaw", "length", "width", "class", "seen", "speed", "ds", "d", "age_s")
(SC_SIGNAL, SC_RED, SC_STOP_DIST, SC_SWITCH, SC_ZEBRA, SC_ZEBRA_DIST, SC_ZEBRA_OCC, SC_ALT_LANE) = range(8)
SCENE_FIELDS = 8
SCENE_NAMES = ("signal_present", "signal_red", "stop_dist_m", "signal_switch_s", "zebra_present",
               "zebra_dist_m", "zebra_occupied", "alt_lane_m")
FOLLOW_LOOKAHEAD_M = 2.0
FOLLOW_SUBSTEPS = 2
NONE_DIST = 1000.0
#: a walking pedestrian this close to the road [m] (or on it) occupies the crossing
OCCUPY_M = 2.0
#: how far inside the road edge [m] a lane-change target stays on a road without a second lane
SQUEEZE_EDGE_M = 1.0
#: a pedestrian does not start to cross while the robot's front is less than this before the zebra [m] or on it
YIELD_M = 3.0   # distance reported when there is no stop line / zebra


class ObjectWorld:
    """The objects of N rows (every row has the scenario's K objects, each row its own seeded layout)."""

    def __init__(self, scenario: Scenario, track, num: int, k_obs: int = K_OBS, sensor=None) -> None:
        from lanenav_gym.world.sensor import GroundTruthObstacleSensor

        scenario.check(track)
        #: where the obstacle part comes from (lanenav_gym.world.sensor); None = the kernel's ground truth
        self.sensor = None if sensor is None or isinstance(sensor, GroundTruthObstacleSensor) else sensor
        self.scenario = scenario
        self._table = scenario.table(track)
        self.images = None   # the camera frames of the period (set by the core in vision mode), for a sensor
        self.frames = None   # (N, H, W, 3) each row's newest camera frame at the camera's size (``capture``)
        self.frame_pose = np.zeros((num, 3))   # the world pose [m, m, rad] each row's frame was taken at
        #: (N,) [s] each row's time of the object states (after reset / the last step; camera frames captured
        #: during a period show the objects as at its start, i.e. at this time)
        self.time = np.zeros(num)
        self.track = track
        self.num = n = num
        self.k = K = len(scenario)
        # packed buffers (few kernel arguments); the public attributes are views of them
        self._all = np.zeros((n, K, OBJ_FIELDS + MOT_FIELDS + 1))
        self.objects = self._all[:, :, :OBJ_FIELDS]                         # (N, K, 7) world state rows
        self.motion = self._all[:, :, OBJ_FIELDS:OBJ_FIELDS + MOT_FIELDS]   # (N, K, MOT_FIELDS)
        self.speed = self._all[:, :, -1]                                    # (N, K) [m/s]
        self.obstacles = np.zeros((n, k_obs, OBSTACLE_FIELDS), dtype=np.float32)
        self.scene = np.zeros((n, SCENE_FIELDS), dtype=np.float32)
        self._cl = np.full((n, 2), np.inf)
        self.clearance, self.min_clearance = self._cl[:, 0], self._cl[:, 1]
        self._flags = np.zeros((n, 2), dtype=bool)
        self.collision, self.violation = self._flags[:, 0], self._flags[:, 1]
        self.violations = np.zeros(n, dtype=np.int64)
        self._geo = kernel_arrays(track)
        self._road = (np.ascontiguousarray(track.road_left, dtype=np.float64),
                      np.ascontiguousarray(track.road_right, dtype=np.float64))
        W = float(track.lane_width)
        left, right = self._road
        # a full neighbouring lane (right first, as on the course); else a shift towards the wider side that
        # keeps the robot centre SQUEEZE_EDGE_M inside the road edge (none if that is under 1 m)
        squeeze = np.where(right >= left, -(right - SQUEEZE_EDGE_M), left - SQUEEZE_EDGE_M)
        squeeze = np.where(np.abs(squeeze) >= 1.0, squeeze, 0.0)
        alt = np.where(right >= 1.5 * W - 0.05, -W, np.where(left >= 1.5 * W - 0.05, W, squeeze))
        self._alt = np.ascontiguousarray(alt, dtype=np.float64)
        z = track.markings.zebras[0] if track.markings.zebras else None
        if z is not None:
            self._zebra = np.array([1.0, float(z.s_start) % track.length, float(z.s_end) % track.length])
        else:
            peds = [o for o in scenario.objects if o.kind == "pedestrian"]
            if peds:
                s0 = scenario.realise(track, None)[1][scenario.objects.index(peds[0]), M_S]
                self._zebra = np.array([1.0, (s0 - 2.0) % track.length, (s0 + 2.0) % track.length])
            else:
                self._zebra = np.zeros(3)
        self._circle = SHAPE_IS_CIRCLE.copy()
        self._blocking = BLOCKING.copy()
        self._robot = np.array([0.5 * scenario.robot_length_m, 0.5 * scenario.robot_width_m])
        geo = np.ascontiguousarray(np.stack(list(self._geo) + [self._road[0], self._road[1], self._alt]))
        consts = np.concatenate([self._robot, [float(track.ds), float(track.length)], self._zebra, self._circle,
                                 self._blocking])
        self._args = (self._all, geo, consts, self._cl, self._flags, self.violations, self.obstacles, self.scene,
                      np.zeros((2, self.k)))
        self._info = {"collision": self.collision, "clearance_m": self.clearance,
                      "min_clearance_m": self.min_clearance, "signal_violation": self.violation,
                      "signal_violations": self.violations}

    def reset(self, idx: NDArray[np.int64], rngs: list[np.random.Generator], state: NDArray) -> None:
        """New layouts for rows ``idx`` (drawn from their generators) and their reset observation."""
        idx = np.asarray(idx, dtype=np.int64)
        self.objects[idx], self.motion[idx] = self.scenario.realise_many(self.track, list(rngs), self._table)
        self.speed[idx] = 0.0
        self.clearance[idx] = np.inf
        self.min_clearance[idx] = np.inf
        self.collision[idx] = False
        self.violation[idx] = False
        self.violations[idx] = 0
        self.time[idx] = state[idx, _T]
        self._run(np.asarray(idx, dtype=np.int64), state, state[:, _S].copy(), None, None, None, False)
        if self.sensor is not None and hasattr(self.sensor, "forget"):
            self.sensor.forget(self, idx)   # a detector's memory of the old episode
        if self.sensor is not None:
            self.sensor.observe(self, state, np.asarray(idx, dtype=np.int64), self.images)

    def step(self, rows: NDArray[np.int64], state: NDArray, s_prev: NDArray, params: NDArray, f: NDArray,
             b: NDArray) -> None:
        """Objects to the new time, collisions (terminate), violations, observation parts (rows only;
        ``s_prev`` (N,) the stations before the step)."""
        _world_kernel(rows, state, s_prev, params, f, b, True, *self._args)
        self.time[rows] = state[rows, _T]
        if self.sensor is not None:
            self.sensor.observe(self, state, rows, self.images)

    def _run(self, rows, state, s_prev, params, f, b, move) -> None:
        if params is None:
            params = np.zeros((self.num, _NP))
            f = np.zeros((self.num, _NF))
            b = np.zeros((self.num, _NB), dtype=np.bool_)
        _world_kernel(rows, state, s_prev, params, f, b, move, *self._args)

    def camera_objects(self, rows: NDArray[np.int64], t: NDArray[np.float64]) -> dict[str, NDArray]:
        """What the camera of frames of ``rows`` (M,) sees: ``objects`` (M, K, 7) world-frame state rows (as they
        are now: in a step, at the start of the control period) and ``signal_green`` (M, K) bool, each
        signal's lamp at time ``t`` (M,) [s]; the keyword arguments of ``VisionPerception.observe``."""
        rows = np.asarray(rows, dtype=np.int64)
        mot = self.motion[rows]
        cyc = mot[:, :, M_RED] + mot[:, :, M_GREEN]
        with np.errstate(divide="ignore", invalid="ignore"):
            ph = np.mod(np.asarray(t, dtype=float)[:, None] + mot[:, :, M_T0], np.where(cyc > 0, cyc, 1.0))
        green = (mot[:, :, M_TYPE] == MOT_SIGNAL) & (ph >= mot[:, :, M_RED])
        return {"objects": self.objects[rows], "signal_green": green}

    def capture(self, rows: NDArray[np.int64], poses: NDArray[np.float64], result, state: NDArray | None = None,
                release_s: NDArray[np.float64] | None = None) -> None:
        """The camera frames of a perception call (``rows`` (M,), capture poses (M, 3) world, the
        PerceptionResult): kept in :attr:`frames` / :attr:`frame_pose` (a row's newest wins) and handed to a
        sensor with ``on_frames`` (a detector), with ``release_s`` (M,) the times [s] (state column ``_T``)
        their results reach the controller (capture + perception latency; None: at once). With ``state``
        (the reset observation) the sensor then also fills the obstacle part of those rows."""
        ex = result.extras or {}
        frames = ex.get("frames", result.image)
        if frames is None:
            return
        rows = np.asarray(rows, dtype=np.int64)
        if self.frames is None or self.frames.shape[1:] != frames.shape[1:]:
            self.frames = np.zeros((self.num,) + frames.shape[1:], dtype=np.uint8)
        self.frames[rows] = frames
        self.frame_pose[rows] = poses
        if self.sensor is not None and hasattr(self.sensor, "on_frames"):
            self.sensor.on_frames(self, rows, np.asarray(poses, dtype=float), frames, release_s=release_s)
            if state is not None:
                self.sensor.observe(self, state, np.unique(rows), None)

    def info(self) -> dict[str, NDArray]:
        """Per-row step diagnostics (views): collision, clearance_m, min_clearance_m (episode),
        signal_violation (this step), signal_violations (episode count)."""
        return self._info


def obs_parts(sim, rows=slice(None)) -> dict[str, NDArray]:
    """The observation parts of a BatchSim's rows (views): ``vector`` (11), and with a world ``obstacles``
    (K_OBS, OBSTACLE_FIELDS) and ``scene`` (SCENE_FIELDS); ``image`` when the sim renders frames.
    This dict is what ``obs="dict"`` returns and what a policy with ``obs_kind = "dict"`` receives."""
    out: dict[str, NDArray] = {"vector": sim.obs[rows]}
    if sim.images is not None:
        out["image"] = sim.images[rows]
    if sim.world is not None:
        out["obstacles"] = sim.world.obstacles[rows]
        out["scene"] = sim.world.scene[rows]
    return out


def extended_size(k_obs: int = K_OBS) -> int:
    """Length of the ``obs="extended"`` vector with objects: 18 (``lanenav_gym.sim.obs.OBS_EXT_SIZE``)
    + k_obs * OBSTACLE_FIELDS + SCENE_FIELDS."""
    from lanenav_gym.sim.obs import OBS_EXT_SIZE

    return OBS_EXT_SIZE + k_obs * OBSTACLE_FIELDS + SCENE_FIELDS


def extended(sim, rows=slice(None)) -> NDArray[np.float32]:
    """``obs="extended"``: (N, extended_size()) float32, the vector then the flattened obstacles and scene."""
    w = sim.world
    obs = sim.obs[rows]
    n = obs.shape[0]
    return np.concatenate([obs, w.obstacles[rows].reshape(n, -1), w.scene[rows]], axis=1)


@njit(cache=True, nogil=True, inline="always")
def _wrap(x, length):  # pragma: no cover - compiled
    return (x + 0.5 * length) % length - 0.5 * length


@njit(cache=True, nogil=True, error_model="numpy")
def _world_kernel(rows, st, s_prev, P, f, b, move, allo, geo, consts, cl, flags, nviol, obs,
                  scene, scratch):  # pragma: no cover - compiled
    """Unpack the packed buffers (ObjectWorld.__init__) and run the rows."""
    nf = OBJ_FIELDS + MOT_FIELDS
    nc = (consts.shape[0] - 7) // 2
    _world_rows(rows, st, s_prev, allo[:, :, :OBJ_FIELDS], allo[:, :, OBJ_FIELDS:nf], allo[:, :, nf], consts[0:2],
                consts[7:7 + nc], consts[7 + nc:7 + 2 * nc], geo,
                consts[2], consts[3], geo[6], geo[7], geo[8], consts[4:7], P, f, b, move, cl[:, 0], cl[:, 1],
                flags[:, 0], flags[:, 1], nviol, obs, scene, scratch[0], scratch[1])


@njit(cache=True, nogil=True, error_model="numpy")
def _world_rows(rows, st, s_prev, objs, mot, speed, robot, circle, blocking, G, ds, length,
                road_l, road_r, alt, zebra, P, f, b, move, clear, min_clear, coll, viol, nviol, obs, scene, dist,
                taken):  # pragma: no cover - compiled
    X, Y, PHI, S, T, EY = _X, _Y, _PHI, _S, _T, _EY   # core state / output columns (lanenav_gym.sim.core)
    REWARD, R_DEP, TERM, TRUNC, P_DT, P_WDEP, P_HALFLANE = _REWARD, _R_DEP, _TERM, _TRUNC, _P_DT, _P_WDEP, _P_HALFLANE
    m = road_l.shape[0]
    K = objs.shape[1]
    KO = obs.shape[1]
    a_r, b_r = robot[0], robot[1]
    r_robot = math.hypot(a_r, b_r)
    pa = np.empty((4, 2))
    pb = np.empty((4, 2))
    for r in range(rows.shape[0]):
        i = rows[r]
        t = st[i, T]
        x, y, phi, s_r = st[i, X], st[i, Y], st[i, PHI], st[i, S]
        dt = P[i, P_DT]
        # ---- objects to time t
        for k in range(K):
            typ = int(mot[i, k, M_TYPE])
            if typ == MOT_FOLLOW and move:
                v = mot[i, k, M_SPEED]
                h = dt / FOLLOW_SUBSTEPS
                for _ in range(FOLLOW_SUBSTEPS):
                    px, py, ph = point_at(G, 0, m, ds, length, mot[i, k, M_S] + FOLLOW_LOOKAHEAD_M)
                    tx = px - math.sin(ph) * mot[i, k, M_D] - objs[i, k, 0]
                    ty = py + math.cos(ph) * mot[i, k, M_D] - objs[i, k, 1]
                    yl = -math.sin(objs[i, k, 2]) * tx + math.cos(objs[i, k, 2]) * ty
                    d2 = tx * tx + ty * ty
                    kap = 2.0 * yl / max(d2, 1e-6)
                    objs[i, k, 2] += v * kap * h
                    objs[i, k, 0] += v * math.cos(objs[i, k, 2]) * h
                    objs[i, k, 1] += v * math.sin(objs[i, k, 2]) * h
                    mot[i, k, M_S] += v * h   # station estimate for the next look-ahead point; projected below
                s_o, e_o, _h = project_row(objs[i, k, 0], objs[i, k, 1], mot[i, k, M_S], G, 0, m, ds, length, 20)
                mot[i, k, M_S] = s_o
                mot[i, k, M_DNOW] = e_o
                speed[i, k] = v
            elif typ == MOT_PEDESTRIAN:
                v = mot[i, k, M_SPEED]
                d0, d1 = mot[i, k, M_D0], mot[i, k, M_D1]
                tc = abs(d1 - d0) / v
                tau = t - mot[i, k, M_T0]
                if move and zebra[0] > 0 and tau >= 0.0:
                    # a pedestrian does not step off the curb while the robot is on the crossing or less
                    # than YIELD_M before it: the start is put off by one period
                    zd = _wrap(zebra[1] - (s_r + a_r), length)
                    if -((zebra[2] - zebra[1]) % length) - 2.0 * a_r < zd < YIELD_M:
                        tm = tau % mot[i, k, M_PERIOD]
                        if tm < dt or (tc + mot[i, k, M_WAIT] <= tm < tc + mot[i, k, M_WAIT] + dt):
                            mot[i, k, M_T0] += dt
                            tau -= dt
                sp = 0.0
                if tau < 0.0:
                    d = d0
                    sgn = 1.0
                else:
                    tau = tau % mot[i, k, M_PERIOD]
                    w = mot[i, k, M_WAIT]
                    if tau < tc:
                        d = d0 + (d1 - d0) * tau / tc
                        sp = v
                        sgn = 1.0
                    elif tau < tc + w:
                        d = d1
                        sgn = -1.0
                    elif tau < 2.0 * tc + w:
                        d = d1 + (d0 - d1) * (tau - tc - w) / tc
                        sp = v
                        sgn = -1.0
                    else:
                        d = d0
                        sgn = 1.0
                px, py, ph = point_at(G, 0, m, ds, length, mot[i, k, M_S])
                objs[i, k, 0] = px - math.sin(ph) * d
                objs[i, k, 1] = py + math.cos(ph) * d
                objs[i, k, 2] = ph + (0.5 * math.pi if (d1 - d0) * sgn > 0 else -0.5 * math.pi)
                mot[i, k, M_DNOW] = d
                speed[i, k] = sp
        # ---- clearance and collision
        best = 1e300
        for k in range(K):
            cid = int(objs[i, k, 6])
            dist[k] = math.hypot(objs[i, k, 0] - x, objs[i, k, 1] - y)
            if blocking[cid] == 0.0:
                continue
            bound = dist[k] - r_robot - 0.5 * math.hypot(objs[i, k, 3], objs[i, k, 4])
            if bound >= best:
                continue
            dd = footprint_distance(x, y, phi, a_r, b_r, objs[i, k, 0], objs[i, k, 1], objs[i, k, 2], objs[i, k, 3], objs[i, k, 4], circle[cid] > 0.0, pa, pb)
            if dd < best:
                best = dd
        clear[i] = best if best < 1e300 else np.inf
        if clear[i] < min_clear[i]:
            min_clear[i] = clear[i]
        hit = move and best <= 0.0
        coll[i] = hit
        if hit:
            if not b[i, TERM]:
                f[i, R_DEP] = -P[i, P_WDEP]
                f[i, REWARD] -= P[i, P_WDEP]
            b[i, TERM] = True
            b[i, TRUNC] = False
        # ---- signals
        scene[i, SC_SIGNAL] = 0.0
        scene[i, SC_RED] = 0.0
        scene[i, SC_STOP_DIST] = NONE_DIST
        scene[i, SC_SWITCH] = 0.0
        viol[i] = False
        front = s_r + a_r
        best_d = 1e300
        for k in range(K):
            if int(mot[i, k, M_TYPE]) != MOT_SIGNAL:
                continue
            cyc = mot[i, k, M_RED] + mot[i, k, M_GREEN]
            ph_t = (t + mot[i, k, M_T0]) % cyc
            red = ph_t < mot[i, k, M_RED]
            d_new = _wrap(mot[i, k, M_S] - front, length)
            if move and red and abs(st[i, EY]) <= P[i, P_HALFLANE] + 0.5:
                d_old = _wrap(mot[i, k, M_S] - (s_prev[i] + a_r), length)
                if d_old > 0.0 and d_new <= 0.0 and d_old - d_new < 0.25 * length:
                    viol[i] = True
                    nviol[i] += 1
            key = d_new if d_new > -2.0 else d_new + length
            if key < best_d:
                best_d = key
                scene[i, SC_SIGNAL] = 1.0
                scene[i, SC_RED] = 1.0 if red else 0.0
                scene[i, SC_STOP_DIST] = d_new
                scene[i, SC_SWITCH] = (mot[i, k, M_RED] - ph_t) if red else (cyc - ph_t)
        # ---- zebra
        scene[i, SC_ZEBRA] = zebra[0]
        scene[i, SC_ZEBRA_DIST] = _wrap(zebra[1] - front, length) if zebra[0] > 0 else NONE_DIST
        occ = 0.0
        if zebra[0] > 0:
            span = (zebra[2] - zebra[1]) % length
            for k in range(K):
                if int(mot[i, k, M_TYPE]) != MOT_PEDESTRIAN:
                    continue
                j = int(mot[i, k, M_S] / ds) % m
                dn = mot[i, k, M_DNOW]
                on_road = -road_r[j] - 0.3 <= dn <= road_l[j] + 0.3
                coming = speed[i, k] > 0.0 and -road_r[j] - OCCUPY_M <= dn <= road_l[j] + OCCUPY_M
                if (mot[i, k, M_S] - zebra[1]) % length <= span + 1.0 and (on_road or coming):
                    occ = 1.0
        scene[i, SC_ZEBRA_OCC] = occ
        scene[i, SC_ALT_LANE] = alt[int(((s_r + 8.0) % length) / ds) % m]
        # ---- the K_OBS nearest blocking objects, robot frame
        c, sn = math.cos(phi), math.sin(phi)
        for q in range(KO):
            for j in range(obs.shape[2]):
                obs[i, q, j] = 0.0
        used = 0
        for k in range(K):
            taken[k] = 0.0
        while used < KO:
            kb = -1
            for k in range(K):
                if taken[k] > 0.0 or blocking[int(objs[i, k, 6])] == 0.0:
                    continue
                if kb < 0 or dist[k] < dist[kb]:
                    kb = k
            if kb < 0:
                break
            taken[kb] = 1.0
            dx, dy = objs[i, kb, 0] - x, objs[i, kb, 1] - y
            obs[i, used, 0] = c * dx + sn * dy
            obs[i, used, 1] = -sn * dx + c * dy
            obs[i, used, 2] = (objs[i, kb, 2] - phi + math.pi) % (2.0 * math.pi) - math.pi
            obs[i, used, 3] = objs[i, kb, 3]
            obs[i, used, 4] = objs[i, kb, 4]
            obs[i, used, 5] = objs[i, kb, 6]
            obs[i, used, 6] = 1.0
            obs[i, used, 7] = speed[i, kb]
            obs[i, used, 8] = _wrap(mot[i, kb, M_S] - s_r, length)
            obs[i, used, 9] = mot[i, kb, M_DNOW]
            used += 1
