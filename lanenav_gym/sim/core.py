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

from lanenav_gym.geometry import polar_errors, wrap_angle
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
    from lanenav_gym import tracks

    if isinstance(cfg.track, str):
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
        cmd = np.clip(a, self.act_low, self.act_high)
        v_lim = (a[:, 0] <= self.act_low[0] + self._tol[0]) | (a[:, 0] >= self.act_high[0] - self._tol[0])
        w_lim = np.abs(a[:, 1]) >= self.act_high[1] - self._tol[1]
        rows = range(self.num) if idx is None else idx
        noise = None
        if self._noise_std > 0:
            noise = np.stack([self.rngs[i].normal(0.0, self._noise_std, 2) for i in rows])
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
        s_old = self.s[sel]
        s_new, e_y, href = tr.project(pose[:, :2], s_old)
        ds = (s_new - s_old + 0.5 * self.length) % self.length - 0.5 * self.length
        e_psi = wrap_angle(pose[:, 2] - href)
        self.s[sel], self.e_y[sel], self.e_psi[sel] = s_new, e_y, e_psi
        self.progress[sel] += ds
        self.t[sel] += dt
        self.steps[sel] += 1
        self._observe(idx)
        # reward (documented in lanenav_gym.envs.lanenav)
        rw = cfg.reward
        r_prog = rw.progress * ds / (cfg.target_speed * dt)
        r_lat = rw.lateral * (e_y / self.half_lane) ** 2
        r_head = rw.heading * (e_psi / 0.5) ** 2
        r_smooth = rw.smoothness * np.abs(cmd[:, 1] - self.prev_cmd[sel, 1]) / cfg.omega_max
        k = (s_new * self._inv_ds).astype(np.int64) % self._m
        off_road = (e_y > tr.road_left[k]) | (-e_y > tr.road_right[k])
        r_dep = rw.departure * off_road
        terms = {"progress": r_prog, "lateral": -r_lat, "heading": -r_head, "smoothness": -r_smooth,
                 "departure": -r_dep}
        self.prev_cmd[sel] = cmd
        progress, t = self.progress[sel], self.t[sel]
        terminated = off_road
        truncated = ~terminated & ((progress >= cfg.laps * self.length) | (t >= self.max_time - 1e-9))
        wheels = drive.wheels
        v = 0.5 * (wheels[:, 0] + wheels[:, 1])
        om = (wheels[:, 1] - wheels[:, 0]) / cfg.robot.tread_m
        tg = self.targets[sel]
        rho, alpha, beta, _ = polar_errors(tg[:, 0], tg[:, 1])
        lines = self.left_seen[sel].astype(np.int64) + self.right_seen[sel]
        self.hit_counts[sel] += np.stack((v_lim, w_lim, hits.accel), axis=1)
        n = self.num
        if idx is None:
            reward = r_prog - r_lat - r_head - r_smooth - r_dep
            self.done = terminated | truncated
            info = StepInfo(
                s=s_new, lap=np.floor(np.maximum(progress, 0.0) / self.length).astype(np.int64),
                progress=progress.copy(), e_y=e_y, e_psi=e_psi, rho=rho, alpha=alpha, beta=beta,
                v=v, omega=om, v_cmd=cmd[:, 0], omega_cmd=cmd[:, 1], v_limit=v_lim, omega_limit=w_lim,
                accel_limit=hits.accel, wheel_limit=hits.wheel, off_road=off_road,
                in_lane=np.abs(e_y) <= self.half_lane, lines_seen=lines, t=t.copy(), reward_terms=terms)
            return self.obs, reward, terminated, truncated, info
        # scatter the stepped rows into full-size arrays (inactive rows: zeros / False)
        def full(x, dtype=float):
            out = np.zeros(n, dtype=dtype)
            out[idx] = x
            return out
        reward = full(r_prog - r_lat - r_head - r_smooth - r_dep)
        term_f, trunc_f = full(terminated, bool), full(truncated, bool)
        self.done[idx] = terminated | truncated
        info = StepInfo(
            s=self.s.copy(), lap=np.floor(np.maximum(self.progress, 0.0) / self.length).astype(np.int64),
            progress=self.progress.copy(), e_y=self.e_y.copy(), e_psi=self.e_psi.copy(),
            rho=full(rho), alpha=full(alpha), beta=full(beta), v=full(v), omega=full(om),
            v_cmd=full(cmd[:, 0]), omega_cmd=full(cmd[:, 1]), v_limit=full(v_lim, bool),
            omega_limit=full(w_lim, bool), accel_limit=full(hits.accel, bool),
            wheel_limit=full(hits.wheel, bool), off_road=full(off_road, bool),
            in_lane=np.abs(self.e_y) <= self.half_lane, lines_seen=full(lines, np.int64), t=self.t.copy(),
            reward_terms={k_: full(v_) for k_, v_ in terms.items()})
        return self.obs, reward, term_f, trunc_f, info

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
