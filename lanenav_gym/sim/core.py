"""The one simulation core: a batch of N robots on one track, stepped together with numpy.

Every front end uses this class: the single Gymnasium env is a batch of one, the vector env a batch of N,
the evaluation runner, the tuning toolkit and the RL adapter run batches directly. No physics or geometry
lives anywhere else.

Per control period ``step(actions)``:

1. validate the commands (NaN/inf raise ``ValueError``), clip them to the action bounds and count hits;
2. advance the differential drive (``lanenav_gym.robot.drive_step``: acceleration limits, wheel limits,
   motor lag, substeps, optional noise and latency);
3. project onto the track (Frenet s, e_y left positive, e_psi), accumulate progress and laps;
4. perceive (ground truth in preset mode, camera + lane pipeline in vision mode) and build observations;
5. reward, termination (robot centre beyond the road edge) and truncation (laps done or time limit).

Rows are independent: each has its own ``numpy.random.Generator`` (row i of a batch seeded ``seed + i``
behaves exactly like a batch of one seeded ``seed + i``). There is no autoreset here; front ends call
``reset(mask)`` as their autoreset mode requires.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import os

import numpy as np
from numpy.typing import NDArray

from numba import njit

from lanenav_gym.errors import ConfigError
from lanenav_gym.geometry import wrap_angle
from lanenav_gym.perception.base import GroundTruthPerception, PerceptionResult, PerceptionStage
from lanenav_gym.robot import DriveState
from lanenav_gym.robot.drive import drive_row
from lanenav_gym.track.core import check_drivable
from lanenav_gym.track.kernels import lookahead_row, project_row
from lanenav_gym.sim.config import SimConfig
from lanenav_gym.sim.obs import OBS_SIZE


@dataclass
class StepInfo:
    """Per-row diagnostics of one control period (arrays of shape (N,))."""

    s: NDArray              # station on the reference [m]
    lap: NDArray            # completed laps
    progress: NDArray       # progress along the reference since reset [m]
    e_y: NDArray            # lateral offset, left positive [m]
    e_psi: NDArray          # heading error phi - path heading [rad]
    rho: NDArray            # distance to target A [m]
    alpha: NDArray          # bearing of A relative to the heading [rad]
    beta: NDArray           # bearing of A relative to the path heading at A [rad]
    v: NDArray              # measured speed [m/s]
    omega: NDArray          # measured yaw rate [rad/s]
    v_cmd: NDArray          # commanded speed after clipping [m/s]
    omega_cmd: NDArray      # commanded yaw rate after clipping [rad/s]
    v_limit: NDArray        # bool: v command at/over its bounds
    omega_limit: NDArray    # bool: omega command at/over its bound
    accel_limit: NDArray    # bool: an acceleration limit acted
    wheel_limit: NDArray    # bool: the wheel-speed limit acted
    off_road: NDArray       # bool: robot centre beyond the road edge
    in_lane: NDArray        # bool: |e_y| <= lane width / 2
    lines_seen: NDArray     # int 0/1/2
    t: NDArray              # time since reset [s]
    reward_terms: dict[str, NDArray]


def make_perception(cfg: SimConfig) -> PerceptionStage:
    """The perception stage a config asks for (vision stages are imported lazily)."""
    if cfg.mode == "preset":
        return GroundTruthPerception(cfg.lookahead_m)
    from lanenav_gym.errors import require_extra

    with require_extra("vision", f"mode='vision' (perception={cfg.perception!r})"):
        from lanenav_gym.perception.vision import VisionPerception  # lazy: torch/cv2

        return VisionPerception(perception=cfg.perception, distances=cfg.lookahead_m, render_images=True)


def resolve_track(cfg: SimConfig):
    """The Track object of a config (name, path or Track)."""
    if isinstance(cfg.track, (str, os.PathLike)):
        from lanenav_gym import tracks

        if cfg.track == "random" and cfg.track_seed is not None:
            return tracks.load(f"random:{cfg.track_seed}")
        return tracks.load(cfg.track)
    return cfg.track


#: robots in one batch at most (2^18: a few hundred MB of state and traces, not gigabytes)
MAX_ROBOTS = 1 << 18


class BatchSim:
    """N robots on one track. Arrays are (N, ...) numpy, world frame, SI units."""

    def __init__(self, config: SimConfig | None = None, num: int = 1,
                 perception: PerceptionStage | None = None, track=None) -> None:
        if isinstance(num, bool) or not isinstance(num, (int, np.integer)) or not 1 <= num <= MAX_ROBOTS:
            raise ConfigError(f"num (robots in the batch) must be an integer in [1, {MAX_ROBOTS}], got {num!r}")
        self.cfg = cfg = config if config is not None else SimConfig()
        self.num = n = int(num)
        self.track = track if track is not None else resolve_track(cfg)
        check_drivable(self.track, cfg.v_min, cfg.omega_max)   # TrackError: corner tighter than v_min/omega_max
        self.perception = perception if perception is not None else make_perception(cfg)
        self.dt = cfg.dt
        self.length = float(self.track.length)
        self.half_lane = 0.5 * float(self.track.lane_width)
        self.max_time = (cfg.max_time_s if cfg.max_time_s is not None
                         else cfg.laps * self.length / (0.3 * cfg.target_speed) + 30.0)
        self.act_low = np.array([cfg.v_min, -cfg.omega_max])
        self.act_high = np.array([cfg.v_max, cfg.omega_max])
        self._tol = 1e-9 + 1e-9 * np.abs(self.act_high)
        # one state matrix; the attributes below are views of its columns
        self.state = np.zeros((n, _NS))
        st = self.state
        lat = cfg.robot.latency_steps
        self.queue = np.zeros((lat + 1, n, 2))          # actuation delay line (ring buffer per row)
        self.qpos = np.zeros(n, dtype=np.int64)
        self.drive = DriveState(st[:, _X:_X + 3], st[:, _VREF:_VREF + 2], st[:, _VL:_VL + 2],
                                np.zeros((0, n, 2)))
        self.s = st[:, _S]
        self.progress = st[:, _PROG]
        self.t = st[:, _T]
        self.e_y = st[:, _EY]
        self.e_psi = st[:, _EPSI]
        self.prev_cmd = st[:, _PV:_PV + 2]
        self.steps = np.zeros(n, dtype=np.int64)
        self._rows = np.arange(n)
        self._f = np.zeros((n, _NF))
        self._b = np.zeros((n, _NB), dtype=np.bool_)
        self._cmd = np.zeros((n, 2))
        self._lim = np.zeros((n, 3), dtype=np.bool_)
        self._noise = np.zeros((n, 2))
        rb = cfg.robot
        n_sub = rb.substeps(cfg.dt)
        h = cfg.dt / n_sub
        lag = 1.0 - math.exp(-h / rb.motor_time_constant_s) if rb.motor_time_constant_s > 0 else 1.0
        rw = cfg.reward
        self._params = np.array([
            n_sub, h, rb.max_linear_accel_mps2 * h, rb.max_angular_accel_radps2 * h, rb.half_tread_m,
            rb.max_wheel_speed_mps, lag, cfg.dt, cfg.target_speed, cfg.omega_max, cfg.laps * self.length,
            self.max_time, rw.progress, rw.lateral, rw.heading, rw.smoothness, rw.departure,
            0.5 * float(self.track.lane_width), cfg.v_min, cfg.v_max, max(1, int(round(2.0 / self.track.ds))),
            rw.speed,
        ])
        from lanenav_gym.track.kernels import LOOKAHEAD_STRIDE, kernel_arrays, lookahead_steps

        self._geo = kernel_arrays(self.track)
        self._road = (np.ascontiguousarray(self.track.road_left), np.ascontiguousarray(self.track.road_right))
        self._dist = np.asarray(cfg.lookahead_m, dtype=np.float64)
        self._la = (LOOKAHEAD_STRIDE, lookahead_steps(float(self.track.ds), float(self._dist[-1])))
        # preset mode: the ground-truth look-ahead runs inside the compiled step (same kernel as the
        # Track method the perception stage calls)
        self._fused = (type(self.perception) is GroundTruthPerception
                       and tuple(self.perception.distances) == tuple(self._dist))
        self.done = np.zeros(n, dtype=bool)
        self.rngs: list[np.random.Generator] = [np.random.default_rng() for _ in range(n)]
        self.last: PerceptionResult | None = None
        self.obs = np.zeros((n, OBS_SIZE), dtype=np.float32)
        self._noise_std = cfg.robot.wheel_noise_std_mps
        self.targets = np.zeros((n, 3, 2))
        self.left_seen = np.ones(n, dtype=bool)
        self.right_seen = np.ones(n, dtype=bool)
        self.images: NDArray[np.uint8] | None = None
        self.hit_counts = np.zeros((n, 3), dtype=np.int64)  # v, omega, accel limit hits since reset
        self._m = len(self.track.s)
        self._inv_ds = 1.0 / float(self.track.ds)

    # ------------------------------------------------------------------ reset
    def seed(self, seeds: list[int | None] | int | None) -> None:
        """Re-create the per-row generators: an int seeds row i with ``seed + i``."""
        if seeds is None or isinstance(seeds, (int, np.integer)):
            seeds = [None if seeds is None else int(seeds) + i for i in range(self.num)]
        if len(seeds) != self.num:
            raise ValueError(f"need {self.num} seeds, got {len(seeds)}")
        self.rngs = [np.random.default_rng(s) for s in seeds]

    def reset(self, mask: NDArray[np.bool_] | None = None, seeds: list[int | None] | None = None,
              ) -> NDArray[np.float32]:
        """Reset the rows in ``mask`` (all when None) to their start pose; returns the observation (N, 11).

        ``seeds`` (one per row of the mask, or None) re-seed those rows' generators first.
        No physics is stepped.
        """
        cfg, tr = self.cfg, self.track
        idx = np.arange(self.num) if mask is None else np.flatnonzero(mask)
        if seeds is not None:
            for i, sd in zip(idx, seeds):
                self.rngs[i] = np.random.default_rng(sd)
        for i in idx:
            rng = self.rngs[i]
            s0 = rng.uniform(0.0, self.length) if cfg.random_start else float(tr.start_s)
            off = rng.uniform(-cfg.start_offset_m, cfg.start_offset_m) if cfg.start_offset_m else 0.0
            dpsi = rng.uniform(-cfg.start_heading_rad, cfg.start_heading_rad) if cfg.start_heading_rad else 0.0
            x, y, h = tr.pose_at(np.array([s0]), np.array([off]))
            self.drive.pose[i] = (float(x[0]), float(y[0]), float(h[0]) + dpsi)
            self.s[i] = s0
        v0 = cfg.initial_speed
        self.drive.ref[idx] = (v0, 0.0)
        self.drive.wheels[idx] = v0
        self.queue[:, idx] = (v0, 0.0)
        self.qpos[idx] = 0
        self.prev_cmd[idx] = (v0, 0.0)
        self.progress[idx] = 0.0
        self.t[idx] = 0.0
        self.steps[idx] = 0
        self.done[idx] = False
        self.hit_counts[idx] = 0
        s, e_y, href = tr.project(self.drive.pose[idx, :2], self.s[idx])
        self.s[idx], self.e_y[idx] = s, e_y
        self.e_psi[idx] = wrap_angle(self.drive.pose[idx, 2] - href)
        self.perception.reset(np.isin(np.arange(self.num), idx))
        self._observe(None if mask is None else idx)
        return self.obs

    # ------------------------------------------------------------------ step
    def check_actions(self, actions: Any) -> NDArray[np.float64]:
        """Actions as an (N, 2) float array; NaN/inf or a wrong shape raise ValueError."""
        a = np.asarray(actions, dtype=np.float64)
        if a.shape != (self.num, 2):
            if a.size == 2 * self.num:
                a = a.reshape(self.num, 2)
            else:
                raise ValueError(f"actions must have shape ({self.num}, 2) = (v [m/s], omega [rad/s]) per "
                                 f"robot, got shape {np.shape(actions)}")
        if not np.isfinite(a).all():
            bad = np.argwhere(~np.isfinite(a))[0]
            raise ValueError(f"action {a[bad[0]].tolist()} of robot {bad[0]} is not finite; (v, omega) must "
                             f"be finite numbers (v in [{self.act_low[0]}, {self.act_high[0]}] m/s, "
                             f"|omega| <= {self.act_high[1]} rad/s; larger values are clipped)")
        return a

    def step(self, actions: Any, active: NDArray[np.bool_] | None = None,
             ) -> tuple[NDArray, NDArray, NDArray, NDArray, StepInfo]:
        """Advance the rows one control period. Returns (obs, reward, terminated, truncated, info).

        ``active`` (N,) bool restricts the step to some rows (the others keep their state, reward 0,
        and draw nothing from their generators); used by autoresetting front ends.
        """
        a = self.check_actions(actions)
        if active is None or active.all():
            return self._step_rows(a, None)
        idx = np.flatnonzero(active)
        return self._step_rows(a, idx)

    def _step_rows(self, a: NDArray, idx: NDArray | None):
        rows = self._rows if idx is None else idx
        noise = self._noise
        has_noise = self._noise_std > 0
        if has_noise:
            for i in rows:
                noise[i] = self.rngs[i].normal(0.0, self._noise_std, 2)
        fused = self._fused
        f, b = self._f, self._b
        xs, ys, hd, kp, ch, sh = self._geo
        _step_kernel(rows, self.state, a, self.act_low, self.act_high, self._tol, self.queue, self.qpos, noise,
                     has_noise, self._params, xs, ys, hd, kp, ch, sh, self.track.ds, self.length, self._road[0],
                     self._road[1], self._dist, self._la[0], self._la[1], fused, self.targets, self._cmd,
                     self._lim, self.hit_counts, self.obs, f, b)
        if not fused:
            self._observe(idx)
            _post_kernel(rows, self.state, self._params, self.length, self.track.ds, self._road[0],
                         self._road[1], self.targets, self._cmd, self.left_seen, self.right_seen, self.obs, f, b)
        self.steps[rows] += 1
        if idx is not None:
            inactive = np.ones(self.num, dtype=bool)
            inactive[idx] = False
            f[inactive] = 0.0
            b[inactive] = False
            self._lim[inactive] = False
            self._cmd[inactive] = 0.0
        terminated, truncated = b[:, _TERM], b[:, _TRUNC]
        if idx is None:
            self.done = terminated | truncated
        else:
            self.done[idx] = terminated[idx] | truncated[idx]
        lines = self.left_seen.astype(np.int64) + self.right_seen
        info = StepInfo(
            s=self.s, lap=(np.maximum(self.progress, 0.0) // self.length).astype(np.int64),
            progress=self.progress, e_y=self.e_y, e_psi=self.e_psi, rho=f[:, _RHO], alpha=f[:, _ALPHA],
            beta=f[:, _BETA], v=f[:, _V], omega=f[:, _OMEGA], v_cmd=self._cmd[:, 0], omega_cmd=self._cmd[:, 1],
            v_limit=self._lim[:, 0], omega_limit=self._lim[:, 1], accel_limit=self._lim[:, 2],
            wheel_limit=b[:, _WHEEL], off_road=b[:, _TERM], in_lane=b[:, _IN_LANE], lines_seen=lines,
            t=self.t, reward_terms={"progress": f[:, _R_PROG], "lateral": f[:, _R_LAT], "heading": f[:, _R_HEAD],
                                    "smoothness": f[:, _R_SMOOTH], "departure": f[:, _R_DEP],
                                    "speed": f[:, _R_SPEED]})
        return self.obs, f[:, _REWARD], terminated, truncated, info

    # ------------------------------------------------------------------ observe
    def _observe(self, idx: NDArray | None = None) -> None:
        """Run the perception stage on all rows (idx None) or some rows, and fill the observations."""
        if idx is None:
            res = self.perception.observe(self.track, self.drive.pose, self.s, self.rngs)
            sel = slice(None)
        else:
            res = self.perception.observe(self.track, self.drive.pose[idx], self.s[idx],
                                          [self.rngs[i] for i in idx])
            sel = idx
        self.last = res
        self.targets[sel] = res.targets
        self.left_seen[sel] = res.left_seen
        self.right_seen[sel] = res.right_seen
        if res.image is not None:
            if self.images is None:
                self.images = np.zeros((self.num,) + res.image.shape[1:], dtype=np.uint8)
            self.images[sel] = res.image
        _obs_kernel(self._rows if idx is None else np.asarray(idx), self.state, self._params, self.targets,
                    self.left_seen, self.right_seen, self.obs)

    @property
    def pose(self) -> NDArray[np.float64]:
        """(N, 3) world poses (x [m], y [m], phi [rad], unwrapped)."""
        return self.drive.pose



# columns of the state matrix
(_X, _Y, _PHI, _VREF, _WREF, _VL, _VR, _S, _PROG, _T, _EY, _EPSI, _PV, _PW) = range(14)
_NS = 14
# columns of the float / bool step outputs
(_REWARD, _R_PROG, _R_LAT, _R_HEAD, _R_SMOOTH, _R_DEP, _RHO, _ALPHA, _BETA, _V, _OMEGA, _R_SPEED) = range(12)
_NF = 12
_TERM, _TRUNC, _IN_LANE, _WHEEL = range(4)
_NB = 4
# entries of the parameter vector
(_P_NSUB, _P_H, _P_ACCV, _P_ACCW, _P_HALFTREAD, _P_VMAX, _P_LAG, _P_DT, _P_VT, _P_WMAX, _P_GOAL, _P_TMAX,
 _P_WPROG, _P_WLAT, _P_WHEAD, _P_WSMOOTH, _P_WDEP, _P_HALFLANE, _P_VMIN, _P_VMAXCMD, _P_WINDOW,
 _P_WSPEED) = range(22)


@njit(cache=True, nogil=True, error_model="numpy")
def _step_kernel(rows, st, a, low, high, tol, queue, qpos, noise, has_noise, p, xs, ys, hd, kp, ch, sh, ds, length,
                 road_l, road_r, dist, la_stride, la_steps, fused, targets, cmd, lim, hit_counts, obs, f,
                 b):  # pragma: no cover - compiled
    """One control period for the given rows: clip, delay line, drive, project (and, when ``fused``, the
    ground-truth look-ahead points, rewards and observations). Rows are independent."""
    n_sub = int(p[_P_NSUB])
    lat1 = queue.shape[0]
    window = int(p[_P_WINDOW])
    for r in range(rows.shape[0]):
        i = rows[r]
        v, w = a[i, 0], a[i, 1]
        lim[i, 0] = v <= low[0] + tol[0] or v >= high[0] - tol[0]
        lim[i, 1] = abs(w) >= high[1] - tol[1]
        v = min(max(v, low[0]), high[0])
        w = min(max(w, low[1]), high[1])
        cmd[i, 0], cmd[i, 1] = v, w
        q = qpos[i]
        queue[q, i, 0], queue[q, i, 1] = v, w
        q = (q + 1) % lat1            # the oldest entry: the command of latency_steps periods ago
        qpos[i] = q
        vd, wd = queue[q, i, 0], queue[q, i, 1]
        nl = noise[i, 0] if has_noise else 0.0
        nr = noise[i, 1] if has_noise else 0.0
        (st[i, _X], st[i, _Y], st[i, _PHI], st[i, _VREF], st[i, _WREF], st[i, _VL], st[i, _VR], ah,
         wh) = drive_row(st[i, _X], st[i, _Y], st[i, _PHI], st[i, _VREF], st[i, _WREF], st[i, _VL], st[i, _VR],
                         vd, wd, nl, nr, n_sub, p[_P_H], p[_P_ACCV], p[_P_ACCW], p[_P_HALFTREAD], p[_P_VMAX],
                         p[_P_LAG])
        lim[i, 2] = ah
        b[i, _WHEEL] = wh
        s_old = st[i, _S]
        s_new, e_y, href = project_row(st[i, _X], st[i, _Y], s_old, xs, ys, hd, kp, ch, sh, ds, length, window)
        ds_ = (s_new - s_old + 0.5 * length) % length - 0.5 * length
        st[i, _S] = s_new
        st[i, _EY] = e_y
        st[i, _EPSI] = (st[i, _PHI] - href + math.pi) % (2.0 * math.pi) - math.pi
        st[i, _PROG] += ds_
        st[i, _T] += p[_P_DT]
        f[i, _R_PROG] = ds_  # progress [m] this period; turned into the reward term by _post_row
        hit_counts[i, 0] += lim[i, 0]
        hit_counts[i, 1] += lim[i, 1]
        hit_counts[i, 2] += ah
        if fused:
            lookahead_row(st[i, _X], st[i, _Y], st[i, _PHI], s_new, dist, xs, ys, hd, kp, ch, sh, ds, length, la_stride,
                          la_steps, targets[i])
            _post_row(i, st, p, length, ds, road_l, road_r, targets, cmd, True, True, obs, f, b)


@njit(cache=True, nogil=True, error_model="numpy")
def _post_kernel(rows, st, p, length, ds, road_l, road_r, targets, cmd, left_seen, right_seen, obs, f,
                 b):  # pragma: no cover - compiled
    """Rewards, termination and observations after a separate perception stage."""
    for r in range(rows.shape[0]):
        i = rows[r]
        _post_row(i, st, p, length, ds, road_l, road_r, targets, cmd, left_seen[i], right_seen[i], obs, f, b)


@njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _post_row(i, st, p, length, ds, road_l, road_r, targets, cmd, left, right, obs, f,
              b):  # pragma: no cover - compiled
    """Reward terms (formulas in lanenav_gym.envs.lanenav), termination, diagnostics, observation row."""
    m = road_l.shape[0]
    ey = st[i, _EY]
    e_psi = st[i, _EPSI]
    k = int(st[i, _S] / ds) % m
    off = ey > road_l[k] or -ey > road_r[k]
    half_lane = p[_P_HALFLANE]
    r_prog = p[_P_WPROG] * f[i, _R_PROG] / (p[_P_VT] * p[_P_DT])
    r_lat = p[_P_WLAT] * (ey / half_lane) ** 2
    r_head = p[_P_WHEAD] * (e_psi / 0.5) ** 2
    r_smooth = p[_P_WSMOOTH] * abs(cmd[i, 1] - st[i, _PW]) / p[_P_WMAX]
    r_dep = p[_P_WDEP] if off else 0.0
    v_now = 0.5 * (st[i, _VL] + st[i, _VR])
    r_speed = p[_P_WSPEED] * ((v_now - p[_P_VT]) / p[_P_VT]) ** 2
    st[i, _PV], st[i, _PW] = cmd[i, 0], cmd[i, 1]
    f[i, _REWARD] = r_prog - r_lat - r_head - r_smooth - r_dep - r_speed
    f[i, _R_PROG], f[i, _R_LAT], f[i, _R_HEAD], f[i, _R_SMOOTH], f[i, _R_DEP], f[i, _R_SPEED] = (
        r_prog, -r_lat, -r_head, -r_smooth, -r_dep, -r_speed)
    ax, ay = targets[i, 0, 0], targets[i, 0, 1]
    bx, by = targets[i, 1, 0], targets[i, 1, 1]
    alpha = math.atan2(ay, ax)
    phi_t = math.atan2(by - ay, bx - ax)
    f[i, _RHO] = math.hypot(ax, ay)
    f[i, _ALPHA] = alpha
    f[i, _BETA] = (alpha - phi_t + math.pi) % (2.0 * math.pi) - math.pi
    v = 0.5 * (st[i, _VL] + st[i, _VR])
    om = (st[i, _VR] - st[i, _VL]) / (2.0 * p[_P_HALFTREAD])
    f[i, _V] = v
    f[i, _OMEGA] = om
    b[i, _TERM] = off
    b[i, _TRUNC] = (not off) and (st[i, _PROG] >= p[_P_GOAL] or st[i, _T] >= p[_P_TMAX] - 1e-9)
    b[i, _IN_LANE] = abs(ey) <= half_lane
    _obs_row(i, st, p, targets, left, right, obs)


@njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _obs_row(i, st, p, targets, left, right, obs):  # pragma: no cover - compiled
    """Observation row i (layout in lanenav_gym.sim.obs)."""
    nk = targets.shape[1]
    for k in range(nk):
        obs[i, 2 * k] = targets[i, k, 0]
        obs[i, 2 * k + 1] = targets[i, k, 1]
    obs[i, 2 * nk] = 0.5 * (st[i, _VL] + st[i, _VR])
    obs[i, 2 * nk + 1] = (st[i, _VR] - st[i, _VL]) / (2.0 * p[_P_HALFTREAD])
    obs[i, 2 * nk + 2] = p[_P_VT]
    obs[i, 2 * nk + 3] = 1.0 if left else 0.0
    obs[i, 2 * nk + 4] = 1.0 if right else 0.0


@njit(cache=True, nogil=True, error_model="numpy")
def _obs_kernel(rows, st, p, targets, left_seen, right_seen, obs):  # pragma: no cover - compiled
    for r in range(rows.shape[0]):
        i = rows[r]
        _obs_row(i, st, p, targets, left_seen[i], right_seen[i], obs)
