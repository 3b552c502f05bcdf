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

import numpy as np
from numpy.typing import NDArray

from numba import njit

from lanenav_gym.geometry import wrap_angle
from lanenav_gym.perception.base import GroundTruthPerception, PerceptionResult, PerceptionStage
from lanenav_gym.robot import DriveState, drive_step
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
    from lanenav_gym.perception.vision import VisionPerception  # lazy: torch/cv2

    return VisionPerception(perception=cfg.perception, distances=cfg.lookahead_m,
                            render_images=cfg.obs != "vector")


def resolve_track(cfg: SimConfig):
    """The Track object of a config (name, path or Track)."""
    if isinstance(cfg.track, str):
        from lanenav_gym import tracks

        if cfg.track == "random" and cfg.track_seed is not None:
            return tracks.load(f"random:{cfg.track_seed}")
        return tracks.load(cfg.track)
    return cfg.track


class BatchSim:
    """N robots on one track. Arrays are (N, ...) numpy, world frame, SI units."""

    def __init__(self, config: SimConfig | None = None, num: int = 1,
                 perception: PerceptionStage | None = None, track=None) -> None:
        if not isinstance(num, (int, np.integer)) or num < 1:
            raise ValueError(f"num must be an integer >= 1, got {num!r}")
        self.cfg = cfg = config if config is not None else SimConfig()
        self.num = n = int(num)
        self.track = track if track is not None else resolve_track(cfg)
        self.perception = perception if perception is not None else make_perception(cfg)
        self.dt = cfg.dt
        self.length = float(self.track.length)
        self.half_lane = 0.5 * float(self.track.lane_width)
        self.max_time = (cfg.max_time_s if cfg.max_time_s is not None
                         else cfg.laps * self.length / (0.3 * cfg.target_speed) + 30.0)
        self.act_low = np.array([cfg.v_min, -cfg.omega_max])
        self.act_high = np.array([cfg.v_max, cfg.omega_max])
        self._tol = 1e-9 + 1e-9 * np.abs(self.act_high)
        self.drive = DriveState.zeros(n, cfg.robot.latency_steps)
        self.s = np.zeros(n)
        self.progress = np.zeros(n)
        self.t = np.zeros(n)
        self.steps = np.zeros(n, dtype=np.int64)
        self.e_y = np.zeros(n)
        self.e_psi = np.zeros(n)
        self.prev_cmd = np.zeros((n, 2))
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
        if self.drive.queue.shape[0]:
            self.drive.queue[:, idx] = (v0, 0.0)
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
        return self._step_rows(a[idx], idx)

    def _step_rows(self, a: NDArray, idx: NDArray | None):
        cfg, tr, dt = self.cfg, self.track, self.dt
        n = a.shape[0]
        cmd = np.empty((n, 2))
        lim = np.empty((n, 2), dtype=np.bool_)
        _clip_kernel(a, self.act_low, self.act_high, self._tol, cmd, lim)
        rows = range(self.num) if idx is None else idx
        noise = None
        if self._noise_std > 0:
            noise = np.array([self.rngs[i].normal(0.0, self._noise_std, 2) for i in rows]).reshape(-1, 2)
        if idx is None:
            drive = self.drive
        else:
            d = self.drive
            drive = DriveState(d.pose[idx], d.ref[idx], d.wheels[idx], d.queue[:, idx])
        hits = drive_step(drive, cmd, cfg.robot, dt, noise)
        if idx is not None:
            d.pose[idx], d.ref[idx], d.wheels[idx] = drive.pose, drive.ref, drive.wheels
            d.queue[:, idx] = drive.queue
        sel = slice(None) if idx is None else idx
        pose = drive.pose
        s_old = self.s[sel].copy()
        s_new, e_y, href = tr.project(pose[:, :2], s_old)
        self.s[sel], self.e_y[sel] = s_new, e_y
        self._observe(idx)
        rw = cfg.reward
        prev = self.prev_cmd[sel]
        progress = self.progress[sel]
        t = self.t[sel]
        f = np.empty((n, _NF))
        b = np.empty((n, _NB), dtype=np.bool_)
        _post_kernel(pose, self.drive.wheels if idx is None else drive.wheels, s_old, s_new, e_y, href, cmd,
                     prev, self.targets[sel], progress, t, tr.road_left, tr.road_right,
                     self._inv_ds, self.length, self.half_lane, dt, cfg.target_speed, cfg.omega_max,
                     cfg.robot.tread_m, cfg.laps * self.length, self.max_time,
                     rw.progress, rw.lateral, rw.heading, rw.smoothness, rw.departure, f, b)
        if idx is None:
            self.e_psi[:] = f[:, _E_PSI]
            self.progress[:] = progress
            self.t[:] = t
            self.steps += 1
            self.prev_cmd[:] = cmd
        else:
            self.e_psi[idx] = f[:, _E_PSI]
            self.progress[idx] = progress
            self.t[idx] = t
            self.steps[idx] += 1
            self.prev_cmd[idx] = cmd
        self.hit_counts[sel] += np.stack((lim[:, 0], lim[:, 1], hits.accel), axis=1)
        lines = self.left_seen[sel].astype(np.int64) + self.right_seen[sel]
        terms = {"progress": f[:, _R_PROG], "lateral": f[:, _R_LAT], "heading": f[:, _R_HEAD],
                 "smoothness": f[:, _R_SMOOTH], "departure": f[:, _R_DEP]}
        terminated, truncated = b[:, _TERM], b[:, _TRUNC]
        if idx is None:
            self.done = terminated | truncated
            info = StepInfo(
                s=s_new, lap=(np.maximum(progress, 0.0) // self.length).astype(np.int64),
                progress=progress.copy(), e_y=e_y, e_psi=f[:, _E_PSI], rho=f[:, _RHO], alpha=f[:, _ALPHA],
                beta=f[:, _BETA], v=f[:, _V], omega=f[:, _OMEGA], v_cmd=cmd[:, 0], omega_cmd=cmd[:, 1],
                v_limit=lim[:, 0], omega_limit=lim[:, 1], accel_limit=hits.accel, wheel_limit=hits.wheel,
                off_road=b[:, _OFF], in_lane=b[:, _IN_LANE], lines_seen=lines, t=t.copy(), reward_terms=terms)
            return self.obs, f[:, _REWARD], terminated, truncated, info
        # scatter the stepped rows into full-size arrays (inactive rows: zeros / False)
        nn = self.num

        def full(x, dtype=float):
            out = np.zeros(nn, dtype=dtype)
            out[idx] = x
            return out

        self.done[idx] = terminated | truncated
        info = StepInfo(
            s=self.s.copy(), lap=(np.maximum(self.progress, 0.0) // self.length).astype(np.int64),
            progress=self.progress.copy(), e_y=self.e_y.copy(), e_psi=self.e_psi.copy(),
            rho=full(f[:, _RHO]), alpha=full(f[:, _ALPHA]), beta=full(f[:, _BETA]), v=full(f[:, _V]),
            omega=full(f[:, _OMEGA]), v_cmd=full(cmd[:, 0]), omega_cmd=full(cmd[:, 1]),
            v_limit=full(lim[:, 0], bool), omega_limit=full(lim[:, 1], bool),
            accel_limit=full(hits.accel, bool), wheel_limit=full(hits.wheel, bool),
            off_road=full(b[:, _OFF], bool), in_lane=np.abs(self.e_y) <= self.half_lane,
            lines_seen=full(lines, np.int64), t=self.t.copy(),
            reward_terms={k_: full(v_) for k_, v_ in terms.items()})
        return self.obs, full(f[:, _REWARD]), full(terminated, bool), full(truncated, bool), info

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
        o = self.obs
        o[sel, 0:6] = res.targets.reshape(-1, 6)
        w = self.drive.wheels[sel]
        o[sel, 6] = 0.5 * (w[:, 0] + w[:, 1])
        o[sel, 7] = (w[:, 1] - w[:, 0]) / self.cfg.robot.tread_m
        o[sel, 8] = self.cfg.target_speed
        o[sel, 9] = res.left_seen
        o[sel, 10] = res.right_seen

    @property
    def pose(self) -> NDArray[np.float64]:
        """(N, 3) world poses (x [m], y [m], phi [rad], unwrapped)."""
        return self.drive.pose

    def lap_time_estimate(self) -> float:
        """Lap time at the target speed [s] (for time limits and progress bars)."""
        return self.length / self.cfg.target_speed if self.cfg.target_speed > 0 else math.inf


# columns of the float / bool outputs of _post_kernel
(_REWARD, _R_PROG, _R_LAT, _R_HEAD, _R_SMOOTH, _R_DEP, _E_PSI, _RHO, _ALPHA, _BETA, _V, _OMEGA) = range(12)
_NF = 12
_TERM, _TRUNC, _OFF, _IN_LANE = range(4)
_NB = 4


@njit(cache=True, nogil=True)
def _clip_kernel(a, low, high, tol, cmd, lim):  # pragma: no cover - compiled
    """Clip (v, omega) commands to the action box; flag commands at or beyond a bound."""
    for i in range(a.shape[0]):
        v, w = a[i, 0], a[i, 1]
        lim[i, 0] = v <= low[0] + tol[0] or v >= high[0] - tol[0]
        lim[i, 1] = abs(w) >= high[1] - tol[1]
        cmd[i, 0] = min(max(v, low[0]), high[0])
        cmd[i, 1] = min(max(w, low[1]), high[1])


@njit(cache=True, nogil=True)
def _post_kernel(pose, wheels, s_old, s_new, e_y, href, cmd, prev_cmd, targets, progress, t, road_left,
                 road_right, inv_ds, length, half_lane, dt, v_t, omega_max, tread, goal, max_time,
                 w_prog, w_lat, w_head, w_smooth, w_dep, f, b):  # pragma: no cover - compiled
    """Progress, reward terms, termination and diagnostics per row (formulas in the envs docs).

    ``progress`` and ``t`` are updated in place; outputs go to ``f`` (floats) and ``b`` (bools).
    """
    m = road_left.shape[0]
    two_pi = 2.0 * math.pi
    for i in range(pose.shape[0]):
        ds = (s_new[i] - s_old[i] + 0.5 * length) % length - 0.5 * length
        progress[i] += ds
        t[i] += dt
        e_psi = (pose[i, 2] - href[i] + math.pi) % two_pi - math.pi
        k = int(s_new[i] * inv_ds) % m
        ey = e_y[i]
        off = ey > road_left[k] or -ey > road_right[k]
        r_prog = w_prog * ds / (v_t * dt)
        r_lat = w_lat * (ey / half_lane) ** 2
        r_head = w_head * (e_psi / 0.5) ** 2
        r_smooth = w_smooth * abs(cmd[i, 1] - prev_cmd[i, 1]) / omega_max
        r_dep = w_dep if off else 0.0
        f[i, 0] = r_prog - r_lat - r_head - r_smooth - r_dep
        f[i, 1], f[i, 2], f[i, 3], f[i, 4], f[i, 5] = r_prog, -r_lat, -r_head, -r_smooth, -r_dep
        f[i, 6] = e_psi
        ax, ay = targets[i, 0, 0], targets[i, 0, 1]
        bx, by = targets[i, 1, 0], targets[i, 1, 1]
        alpha = math.atan2(ay, ax)
        phi_t = math.atan2(by - ay, bx - ax)
        f[i, 7] = math.hypot(ax, ay)
        f[i, 8] = alpha
        f[i, 9] = (alpha - phi_t + math.pi) % two_pi - math.pi
        f[i, 10] = 0.5 * (wheels[i, 0] + wheels[i, 1])
        f[i, 11] = (wheels[i, 1] - wheels[i, 0]) / tread
        b[i, 0] = off
        b[i, 1] = (not off) and (progress[i] >= goal or t[i] >= max_time - 1e-9)
        b[i, 2] = off
        b[i, 3] = abs(ey) <= half_lane
