"""LaneNav-v0: a differential-drive robot following the lane of a race course.

## Description
Honda's AI Formula robot (differential drive, tread 0.60 m) drives one lap (configurable) of a course in
its lane. The policy sees three target points A, B, C on the lane centre line, 2.0/2.5/3.0 m ahead, and
commands (v, omega). In ``mode="preset"`` the points come from the true path; in ``mode="vision"`` from
a rendered forward camera image through the lane pipeline (segmentation, ground-plane projection, cubic
fit) as in the thesis.

## Action space
``Box([v_min, -omega_max], [v_t + v_max_offset, omega_max])`` float32: speed v [m/s] and yaw rate
omega [rad/s] (defaults v in [0.6, v_t + 0.25], |omega| <= 0.4 as on the real robot). NaN/inf raise
``ValueError``; out-of-range values are clipped; ``info["v_limit_hits"]`` etc. count commands at or
beyond the bounds.

## Observation space
``obs="vector"`` (default), float32 (11,): ``[A_x, A_y, B_x, B_y, C_x, C_y, v, omega, v_t, left_seen,
right_seen]``; points in the robot frame (x forward, y left) [m], measured v [m/s] and omega [rad/s],
target speed v_t [m/s], lane-line flags 0/1. ``obs="image"``: the camera image (H, W, 3) uint8 (vision
mode); ``obs="dict"``: ``{"vector": ..., "image": ...}``.

## Rewards
Per step ``r = w_p ds/(v_t dt) - w_l (e_y/(W/2))^2 - w_h (e_psi/0.5)^2 - w_s |domega_cmd|/omega_max
- w_d [off road] - w_v ((v - v_t)/v_t)^2``: progress along the path normalised to 1 per step at the
target speed, minus lateral (W = lane width) and heading penalties, a smoothness penalty on the yaw-rate
command, a one-off departure penalty, and an optional speed-tracking penalty (w_v = 0 by default).
Defaults w_p = 1, w_l = 0.5, w_h = 0.2, w_s = 0.05, w_d = 50. Progress is signed, so driving backwards or circling earns nothing and standing still
earns only penalties. Terms are in ``info["reward_terms"]``; weights in ``RewardWeights``.

## Starting state
At ``track.start_s`` on the lane centre, heading along the path, at rest (``initial_speed``); optional
uniform start offset, heading error and random start station (``start_offset_m``, ``start_heading_rad``,
``random_start``) drawn from the env's seeded generator.

## Episode end
Terminated when the robot centre leaves the road (beyond the road edge at that station). Truncated when
``laps`` laps are done (``info["lap_completed"]``) or at the time limit ``max_time_s``.

## Arguments
Every ``SimConfig`` field as a keyword (``track``, ``mode``, ``perception``, ``obs``, ``target_speed``,
``dt``, ``laps``, ...), or ``config=SimConfig(...)``; ``render_mode="rgb_array"``.

## Vectorized environment
``gym.make_vec("LaneNav-v0", num_envs=N)`` runs one batched core (autoreset ``NEXT_STEP``); element i
seeded ``seed + i`` equals a single env seeded ``seed + i``.

## Version history
- v0: initial version.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.vector.utils import batch_space

from lanenav_gym.sim import BatchSim, SimConfig
from lanenav_gym.sim.core import StepInfo

POINT_BOUND = 100.0


def make_config(config: SimConfig | dict | None = None, **kwargs: Any) -> SimConfig:
    """A SimConfig from a config object or mapping plus keyword overrides (unknown keys raise).

    Nested sections merge: a mapping given for ``robot``/``timing``/``sensors``/``reward`` updates only
    the keys it names (``make_config(SimConfig(robot=DiffDriveParams(tread_m=0.5)), robot={"latency_steps":
    2})`` keeps the tread). A new ``profile`` keeps the values the config set differently from its old
    profile and takes the rest from the new one.
    """
    import dataclasses

    if isinstance(config, SimConfig):
        base: dict[str, Any] = {f.name: getattr(config, f.name) for f in dataclasses.fields(config)}
        if "profile" in kwargs:
            base = _rebase(config, kwargs["profile"])
    else:
        base = dict(config or {})
    for key, value in kwargs.items():
        old = base.get(key)
        if key in _NESTED and isinstance(value, dict) and old is not None:
            if dataclasses.is_dataclass(old):
                from lanenav_gym.errors import check_known_keys

                check_known_keys(f"{type(old).__name__} option", value, [f.name for f in dataclasses.fields(old)])
                value = dataclasses.replace(old, **value)
            elif isinstance(old, dict):
                value = {**old, **value}
        base[key] = value
    return SimConfig.from_dict(base)


_NESTED = ("robot", "timing", "sensors", "reward")


def _rebase(config: SimConfig, profile: Any) -> dict[str, Any]:
    """Fields of ``config`` with the profile-layer values it did not change replaced by None/deltas."""
    import dataclasses

    from lanenav_gym import profiles

    old = profiles.load(config.profile).overrides()
    out: dict[str, Any] = {f.name: getattr(config, f.name) for f in dataclasses.fields(config)}
    for key in profiles.SIM_KEYS:
        if out[key] == old["sim"][key]:
            out[key] = None
    for sec in ("robot", "timing", "sensors"):
        obj = out[sec]
        out[sec] = {k: v for k, v in dataclasses.asdict(obj).items() if old[sec].get(k) != v}
    out["profile"] = profile
    return out


def observation_spaces(cfg: SimConfig, image_shape: tuple[int, int, int] | None) -> spaces.Space:
    """The single-robot observation space of a config."""
    low = np.array([-POINT_BOUND] * 6 + [-10.0, -10.0, 0.0, 0.0, 0.0], dtype=np.float32)
    high = np.array([POINT_BOUND] * 6 + [10.0, 10.0, 10.0, 1.0, 1.0], dtype=np.float32)
    vec = spaces.Box(low, high, dtype=np.float32)
    if cfg.obs == "vector":
        return vec
    img = spaces.Box(0, 255, image_shape, dtype=np.uint8)
    return img if cfg.obs == "image" else spaces.Dict({"vector": vec, "image": img})


def image_shape(sim: BatchSim) -> tuple[int, int, int] | None:
    """(H, W, 3) of the camera images of a vision-mode sim, else None."""
    cam = getattr(sim.perception, "camera", None)
    return None if cam is None else (int(cam.height), int(cam.width), 3)


def action_space(cfg: SimConfig) -> spaces.Box:
    """The single-robot action space (v [m/s], omega [rad/s])."""
    return spaces.Box(np.array([cfg.v_min, -cfg.omega_max], dtype=np.float32),
                      np.array([cfg.v_max, cfg.omega_max], dtype=np.float32), dtype=np.float32)


def info_row(sim: BatchSim, info: StepInfo, i: int) -> dict[str, Any]:
    """The info dict of row i (scalars)."""
    hits = sim.hit_counts[i]
    return {
        "s": float(info.s[i]), "lap": int(info.lap[i]), "progress": float(info.progress[i]),
        "lateral_error": float(info.e_y[i]), "heading_error": float(info.e_psi[i]),
        "rho": float(info.rho[i]), "alpha": float(info.alpha[i]), "beta": float(info.beta[i]),
        "v": float(info.v[i]), "omega": float(info.omega[i]),
        "v_cmd": float(info.v_cmd[i]), "omega_cmd": float(info.omega_cmd[i]),
        "action_clipped": bool(info.v_limit[i] or info.omega_limit[i]),
        "v_limit_hits": int(hits[0]), "omega_limit_hits": int(hits[1]), "accel_limit_hits": int(hits[2]),
        "off_road": bool(info.off_road[i]), "in_lane": bool(info.in_lane[i]),
        "lines_seen": int(info.lines_seen[i]), "t": float(info.t[i]),
        "lap_completed": bool(info.progress[i] >= sim.cfg.laps * sim.length),
        "pose": sim.pose[i].copy(),
        "reward_terms": {k: float(v[i]) for k, v in info.reward_terms.items()},
    }


class LaneNavEnv(gym.Env):
    """The single LaneNav environment: a batch of one of the simulation core (see module docs)."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 50}

    def __init__(self, config: SimConfig | dict | None = None, render_mode: str | None = None,
                 **kwargs: Any) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']} or None, "
                             f"got {render_mode!r}")
        self.cfg = make_config(config, **kwargs)
        self.sim = BatchSim(self.cfg, 1)
        self.render_mode = render_mode
        self.metadata = dict(self.metadata, render_fps=int(round(1.0 / self.cfg.dt)))
        self.observation_space = observation_spaces(self.cfg, image_shape(self.sim))
        self.action_space = action_space(self.cfg)
        self._renderer = None
        self._trace: list[np.ndarray] = []

    def _obs(self):
        vec = self.sim.obs[0].copy()
        if self.cfg.obs == "vector":
            return vec
        img = self.sim.images[0].copy()
        return img if self.cfg.obs == "image" else {"vector": vec, "image": img}

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if seed is not None:
            self.sim.seed([seed])
        elif not getattr(self, "_seeded", False):
            self.sim.seed([int(self.np_random.integers(2**31))])
        self._seeded = True
        self.sim.reset()
        self._trace = [self.sim.pose[0, :2].copy()]
        return self._obs(), {"s": float(self.sim.s[0]), "lateral_error": float(self.sim.e_y[0]),
                             "heading_error": float(self.sim.e_psi[0]), "pose": self.sim.pose[0].copy()}

    def step(self, action):
        a = np.asarray(action, dtype=np.float64)
        if a.shape != (2,):
            raise ValueError(f"action must be (v [m/s], omega [rad/s]) of shape (2,), got shape {a.shape}")
        _, reward, term, trunc, info = self.sim.step(a[None])
        if self.render_mode is not None:
            self._trace.append(self.sim.pose[0, :2].copy())
        return self._obs(), float(reward[0]), bool(term[0]), bool(trunc[0]), info_row(self.sim, info, 0)

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        from lanenav_gym.envs.render import render_frame

        if self._renderer is None:
            from lanenav_gym.envs.render import TopDownRenderer

            self._renderer = TopDownRenderer(self.sim.track)
        return render_frame(self._renderer, self.sim, 0, np.asarray(self._trace))


class LaneNavVectorEnv(gym.vector.VectorEnv):
    """N LaneNav robots in one batched core (Gymnasium autoreset mode NEXT_STEP)."""

    metadata = {"render_modes": ["rgb_array"], "autoreset_mode": gym.vector.AutoresetMode.NEXT_STEP}

    def __init__(self, num_envs: int = 1, config: SimConfig | dict | None = None,
                 render_mode: str | None = None, **kwargs: Any) -> None:
        self.cfg = make_config(config, **kwargs)
        self.num_envs = int(num_envs)
        self.sim = BatchSim(self.cfg, self.num_envs)
        self.render_mode = render_mode
        self.single_observation_space = observation_spaces(self.cfg, image_shape(self.sim))
        self.single_action_space = action_space(self.cfg)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._autoreset = np.zeros(self.num_envs, dtype=bool)
        self._renderer = None

    def _obs(self):
        vec = self.sim.obs.copy()
        if self.cfg.obs == "vector":
            return vec
        img = self.sim.images.copy()
        return img if self.cfg.obs == "image" else {"vector": vec, "image": img}

    def reset(self, *, seed: int | list[int] | None = None, options: dict | None = None):
        mask = None if options is None else options.get("reset_mask")
        if seed is not None:
            seeds = [seed + i for i in range(self.num_envs)] if isinstance(seed, (int, np.integer)) else seed
            self.sim.seed(list(seeds))
        elif not getattr(self, "_seeded", False):
            self.sim.seed(list(np.random.SeedSequence().generate_state(self.num_envs)))
        self._seeded = True
        self.sim.reset(mask=mask)
        if mask is None:
            self._autoreset[:] = False
        else:
            self._autoreset[np.asarray(mask)] = False
        return self._obs(), {}

    def step(self, actions):
        reset_rows = self._autoreset.copy()
        if reset_rows.any():
            self.sim.reset(mask=reset_rows)
            _, reward, term, trunc, info = self.sim.step(actions, active=~reset_rows)
        else:
            _, reward, term, trunc, info = self.sim.step(actions)
        self._autoreset = term | trunc
        infos = {
            "s": info.s, "lap": info.lap, "lateral_error": info.e_y, "heading_error": info.e_psi,
            "rho": info.rho, "alpha": info.alpha, "beta": info.beta, "v": info.v, "omega": info.omega,
            "action_clipped": info.v_limit | info.omega_limit, "off_road": info.off_road,
            "lines_seen": info.lines_seen, "t": info.t,
            "lap_completed": info.progress >= self.cfg.laps * self.sim.length,
        }
        return self._obs(), reward.astype(np.float64), term.copy(), trunc.copy(), infos

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        from lanenav_gym.envs.render import TopDownRenderer, render_frame

        if self._renderer is None:
            self._renderer = TopDownRenderer(self.sim.track)
        return render_frame(self._renderer, self.sim, 0, None)
