"""A fast stable-baselines3 ``VecEnv`` over the batched LaneNav core (``BatchSim``).

One ``VecEnv.step`` steps a few ``BatchSim`` batches ("groups", one track and one target speed each)
instead of N single environments: a ``BatchSim`` of 8 rows costs about as much as one of 1 row, so
grouping is what makes SB3 training fast (a DummyVecEnv of single ``LaneNavEnv`` runs ~8x slower).

SB3 semantics reproduced (as ``DummyVecEnv`` over ``LaneNavEnv``):

* ``reset()`` returns the observations only (``reset_infos`` holds the infos); ``seed(s)`` makes the
  next ``reset()`` seed env i with ``s + i``; with one group and no randomisation, env i then behaves
  exactly like ``LaneNavEnv`` reset with ``seed = s + i`` (a test checks it).
* ``step`` autoresets in the same step: a finished env returns the first observation of its next
  episode, with ``infos[i]["terminal_observation"]`` the last one of the old episode and
  ``infos[i]["TimeLimit.truncated"]`` True when it ended by time limit / lap completion (not by leaving
  the road), so SB3 bootstraps correctly.
* ``get_attr``, ``set_attr``, ``env_method``, ``env_is_wrapped`` act on per-env views (:class:`EnvView`).

Actions are in ``[-1, 1]^2`` (SB3 convention) and rescaled per env to the physical bounds::

    v     = v_min + (a0 + 1) / 2 * (v_t + v_max_offset - v_min)      [m/s]
    omega = a1 * omega_max                                          [rad/s]

(:func:`unit_to_physical`; the RL policies in ``agents.rl`` apply the same map.)

Domain randomisation (:class:`DomainRandomization`): a pool of tracks (e.g. ``random:<seed>`` procedural
tracks) and a target-speed range; each group draws a track and a speed at reset and again every
``switch_every_s`` simulated seconds (its running episodes are then truncated, which SB3 bootstraps like
a time limit). Start offsets, heading errors, random start stations and actuator (wheel-speed) noise are
``SimConfig`` fields (``start_offset_m``, ``start_heading_rad``, ``random_start``,
``robot.wheel_noise_std_mps``) and apply per episode.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any, Iterable, Sequence

import numpy as np
from numpy.typing import NDArray

from lanenav_gym.errors import ConfigError
from lanenav_gym.sim.config import SimConfig
from lanenav_gym.sim.core import BatchSim
from lanenav_gym.sim.obs import OBS_SIZE, OBS_VT
from lanenav_gym.spec import param, validate

try:  # SB3 is an optional dependency; the module imports without it for docs/type use
    from stable_baselines3.common.vec_env.base_vec_env import VecEnv as _VecEnvBase
except ImportError:  # pragma: no cover - exercised only without stable-baselines3
    _VecEnvBase = object  # type: ignore[assignment,misc]


def unit_to_physical(a: NDArray, v_t: NDArray | float, v_min: float, v_max_offset: float,
                     omega_max: float) -> NDArray[np.float64]:
    """Map SB3 actions ``a`` (N, 2) in [-1, 1] to (v [m/s], omega [rad/s]) for target speeds ``v_t``."""
    a = np.clip(np.asarray(a, dtype=np.float64).reshape(-1, 2), -1.0, 1.0)
    v_t = np.broadcast_to(np.asarray(v_t, dtype=np.float64), (a.shape[0],))
    out = np.empty_like(a)
    v_hi = v_t + v_max_offset
    out[:, 0] = v_min + 0.5 * (a[:, 0] + 1.0) * (v_hi - v_min)
    out[:, 1] = a[:, 1] * omega_max
    return out


def physical_to_unit(u: NDArray, v_t: NDArray | float, v_min: float, v_max_offset: float,
                     omega_max: float) -> NDArray[np.float64]:
    """Inverse of :func:`unit_to_physical` (values outside the bounds map outside [-1, 1])."""
    u = np.asarray(u, dtype=np.float64).reshape(-1, 2)
    v_t = np.broadcast_to(np.asarray(v_t, dtype=np.float64), (u.shape[0],))
    out = np.empty_like(u)
    out[:, 0] = 2.0 * (u[:, 0] - v_min) / (v_t + v_max_offset - v_min) - 1.0
    out[:, 1] = u[:, 1] / omega_max
    return out


@dataclass(frozen=True, kw_only=True)
class DomainRandomization:
    """What the adapter randomises between episodes (SI units).

    Attributes:
        tracks: pool of track names (``lanenav_gym.tracks.names()``, ``"random:<seed>"``, CSV paths) or
            Track objects; empty = the base config's track.
        speed_range: ``(low, high)`` target speeds v_t [m/s] drawn uniformly per group; None = the base
            config's ``target_speed``.
        switch_every_s: simulated time [s] after which a group draws a new track and speed (its episodes
            are truncated); None = only at ``reset()``.
    """

    tracks: tuple[Any, ...] = ()
    speed_range: tuple[float, float] | None = None
    switch_every_s: float | None = param(None, kind="float", lo=0.0, hi=1000000.0, unit="s", lo_open=True, optional=True)

    def __post_init__(self) -> None:
        validate(self)
        if isinstance(self.tracks, (str, bytes)):
            raise ConfigError(f"tracks must be a sequence of track names, got the string {self.tracks!r}")
        object.__setattr__(self, "tracks", tuple(self.tracks))
        for t in self.tracks:
            if isinstance(t, str) and not t.strip():
                raise ConfigError("tracks must not contain empty names")
        if self.speed_range is not None:
            try:
                lo, hi = (float(x) for x in self.speed_range)
            except (TypeError, ValueError):
                raise ConfigError(f"speed_range must be (low, high) in m/s, got {self.speed_range!r}") from None
            if not (math.isfinite(lo) and math.isfinite(hi) and 0 < lo <= hi):
                raise ConfigError(f"speed_range must satisfy 0 < low <= high (m/s), got {self.speed_range!r}")
            object.__setattr__(self, "speed_range", (lo, hi))
        if self.switch_every_s is not None:
            s = float(self.switch_every_s)
            if not (math.isfinite(s) and s > 0):
                raise ConfigError(f"switch_every_s must be a finite time > 0 [s] or None, got {self.switch_every_s!r}")
            object.__setattr__(self, "switch_every_s", s)

    @property
    def active(self) -> bool:
        """True when tracks or speeds are drawn (more than the base config)."""
        return len(self.tracks) > 0 or self.speed_range is not None


class EnvView:
    """What ``get_attr`` / ``set_attr`` / ``env_method`` see for env i of the adapter.

    Read-only properties: ``config`` (the group's SimConfig), ``track`` (Track), ``track_name``,
    ``target_speed`` [m/s], ``sim`` (the group's BatchSim), ``row`` (this env's row in it), ``pose``
    (x [m], y [m], phi [rad]), ``render_mode`` (None). Other attributes can be set with ``set_attr``.
    """

    def __init__(self, owner: LaneNavSB3VecEnv, index: int) -> None:
        object.__setattr__(self, "_owner", owner)
        object.__setattr__(self, "_index", index)
        object.__setattr__(self, "_extra", {"render_mode": None})

    @property
    def _group(self) -> _Group:
        return self._owner._groups[self._owner._group_of[self._index]]

    @property
    def config(self) -> SimConfig:
        return self._group.cfg

    @property
    def sim(self) -> BatchSim:
        return self._group.sim

    @property
    def row(self) -> int:
        return int(self._owner._row_of[self._index])

    @property
    def track(self):
        return self._group.sim.track

    @property
    def track_name(self) -> str:
        return str(getattr(self._group.sim.track, "name", self._group.cfg.track))

    @property
    def target_speed(self) -> float:
        return float(self._group.cfg.target_speed)

    @property
    def pose(self) -> NDArray[np.float64]:
        return self._group.sim.pose[self.row].copy()

    def describe(self) -> dict[str, Any]:
        """Track name, target speed [m/s], station s [m] and progress [m] of this env."""
        sim, r = self.sim, self.row
        return {"track": self.track_name, "target_speed": self.target_speed, "s": float(sim.s[r]),
                "progress": float(sim.progress[r])}

    def __getattr__(self, name: str) -> Any:
        extra = object.__getattribute__(self, "_extra")
        if name in extra:
            return extra[name]
        raise AttributeError(f"LaneNav SB3 env has no attribute {name!r}")

    def __setattr__(self, name: str, value: Any) -> None:
        if isinstance(getattr(type(self), name, None), property):
            raise AttributeError(f"attribute {name!r} of the LaneNav SB3 env is read-only")
        self._extra[name] = value


@dataclass
class _Group:
    cfg: SimConfig
    sim: BatchSim
    rows: NDArray[np.intp]          # env indices of this group
    rng: np.random.Generator        # draws of tracks, speeds and per-episode seeds
    steps: int = 0                  # control steps since the last track/speed draw


class LaneNavSB3VecEnv(_VecEnvBase):  # type: ignore[misc,valid-type]
    """SB3 ``VecEnv`` of ``n_envs`` LaneNav robots in ``n_groups`` batched simulators.

    Args:
        config: base SimConfig (track, mode, speeds, start randomisation, actuator noise, time limit).
        n_envs: number of environments (robots).
        n_groups: number of BatchSims the envs are split into (each has one track and one target speed);
            default 1 without randomisation, else ``min(4, n_envs)``.
        randomization: tracks / speeds drawn per group (:class:`DomainRandomization`).
        seed: optional seed applied at the first ``reset()`` (as ``seed(seed)``).
        group_configs: fixed per-group configs instead (e.g. evaluation laps at two speeds); sets
            ``n_groups = len(group_configs)``; incompatible with ``randomization``.
    """

    def __init__(self, config: SimConfig | None = None, n_envs: int = 8, *, n_groups: int | None = None,
                 randomization: DomainRandomization | None = None, seed: int | None = None,
                 group_configs: Sequence[SimConfig] | None = None) -> None:
        if _VecEnvBase is object:  # pragma: no cover
            raise ImportError("LaneNavSB3VecEnv needs stable-baselines3: pip install 'lanenav-gym[rl]'")
        from gymnasium import spaces

        if not isinstance(n_envs, (int, np.integer)) or isinstance(n_envs, bool) or n_envs < 1:
            raise ConfigError(f"n_envs must be an integer >= 1, got {n_envs!r}")
        self.base_config = cfg = config if config is not None else SimConfig()
        if not isinstance(cfg, SimConfig):
            raise ConfigError(f"config must be a SimConfig, got {type(cfg).__name__}")
        if cfg.obs != "vector":
            raise ConfigError(f"LaneNavSB3VecEnv supports obs='vector' only, got obs={cfg.obs!r}")
        self.randomization = dr = randomization if randomization is not None else DomainRandomization()
        if not isinstance(dr, DomainRandomization):
            raise ConfigError(f"randomization must be a DomainRandomization, got {type(dr).__name__}")
        n = int(n_envs)
        if group_configs is not None:
            group_configs = list(group_configs)
            if dr.active:
                raise ConfigError("group_configs and randomization are exclusive (fixed configs are not drawn)")
            if not 1 <= len(group_configs) <= n:
                raise ConfigError(f"group_configs needs 1..n_envs={n} configs, got {len(group_configs)}")
            for c in group_configs:
                if not isinstance(c, SimConfig) or c.obs != "vector":
                    raise ConfigError("group_configs must be SimConfig objects with obs='vector'")
            if n_groups is not None and n_groups != len(group_configs):
                raise ConfigError(f"n_groups={n_groups} differs from len(group_configs)={len(group_configs)}")
            n_groups = len(group_configs)
        if n_groups is None:
            n_groups = min(4, n) if dr.active else 1
        if not isinstance(n_groups, (int, np.integer)) or not 1 <= n_groups <= n:
            raise ConfigError(f"n_groups must be an integer in [1, n_envs={n}], got {n_groups!r}")
        if dr.speed_range is not None:
            hi = dr.speed_range[1]
            if hi > cfg.robot.max_wheel_speed_mps:
                raise ConfigError(f"speed_range high {hi} m/s exceeds the wheel-speed limit "
                                  f"{cfg.robot.max_wheel_speed_mps} m/s")
            if dr.speed_range[0] + cfg.v_max_offset <= cfg.v_min:
                raise ConfigError(f"speed_range low {dr.speed_range[0]} m/s leaves no speed range above "
                                  f"v_min={cfg.v_min} m/s")
        for t in dr.tracks:  # load the pool now: bad names fail here, and lazily loading costs steps
            self._load_track(t)
        # the base track is loaded only when it is used (a pool replaces it)
        self.n_groups = int(n_groups)
        split = np.array_split(np.arange(n), self.n_groups)
        self._group_of = np.empty(n, dtype=np.intp)
        self._row_of = np.empty(n, dtype=np.intp)
        for g, rows in enumerate(split):
            self._group_of[rows] = g
            self._row_of[rows] = np.arange(len(rows))
        self._groups: list[_Group] = []
        for g, rows in enumerate(split):
            if group_configs is not None:
                gcfg = group_configs[g]
            else:
                gcfg = self._draw_config(np.random.default_rng(g)) if dr.active else cfg
            sim = BatchSim(gcfg, len(rows), track=self._track_for(gcfg))
            self._groups.append(_Group(gcfg, sim, rows, np.random.default_rng()))
        self._views = [EnvView(self, i) for i in range(n)]
        self._obs = np.zeros((n, OBS_SIZE), dtype=np.float32)
        self._lo = np.zeros((n, 2))
        self._hi = np.zeros((n, 2))
        self._actions: NDArray[np.float64] | None = None
        self._seeded_once = False
        for g in self._groups:
            self._update_bounds(g)
        obs_space = spaces.Box(-np.inf, np.inf, (OBS_SIZE,), dtype=np.float32)
        act_space = spaces.Box(-1.0, 1.0, (2,), dtype=np.float32)
        super().__init__(n, obs_space, act_space)
        if seed is not None:
            self.seed(seed)

    # ------------------------------------------------------------------ helpers
    @staticmethod
    def _load_track(t: Any):
        """A Track (``lanenav_gym.tracks.load`` caches names and paths per process)."""
        from lanenav_gym import tracks

        return tracks.load(t)

    @staticmethod
    def _track_for(cfg: SimConfig):
        from lanenav_gym.sim.core import resolve_track

        return resolve_track(cfg)

    def _draw_config(self, rng: np.random.Generator) -> SimConfig:
        dr, cfg = self.randomization, self.base_config
        changes: dict[str, Any] = {}
        if dr.tracks:
            changes["track"] = self._load_track(dr.tracks[int(rng.integers(len(dr.tracks)))])
            changes["track_seed"] = None
        if dr.speed_range is not None:
            lo, hi = dr.speed_range
            changes["target_speed"] = float(rng.uniform(lo, hi)) if hi > lo else lo
        return dataclasses.replace(cfg, **changes) if changes else cfg

    def _update_bounds(self, g: _Group) -> None:
        c = g.cfg
        self._lo[g.rows] = (c.v_min, -c.omega_max)
        self._hi[g.rows] = (c.v_max, c.omega_max)

    def _episode_seeds(self, g: _Group, k: int) -> list[int]:
        return [int(x) for x in g.rng.integers(0, 2**31 - 1, size=k)]

    def _rebuild(self, g: _Group) -> None:
        """Draw a new track / speed for group g (randomisation) and rebuild its BatchSim."""
        g.cfg = self._draw_config(g.rng)
        g.sim = BatchSim(g.cfg, len(g.rows), track=self._track_for(g.cfg))
        g.steps = 0
        self._update_bounds(g)

    # ------------------------------------------------------------------ VecEnv API
    def reset(self) -> NDArray[np.float32]:
        """Reset every env; returns observations (n_envs, 11). Seeds from ``seed()`` are used once."""
        seeds = self._seeds
        for g in self._groups:
            first = seeds[int(g.rows[0])]
            if first is not None:
                g.rng = np.random.default_rng(np.random.SeedSequence(int(first), spawn_key=(7,)))
            if self.randomization.active:
                self._rebuild(g)
            else:
                g.steps = 0
                self._update_bounds(g)
            row_seeds = [seeds[int(i)] for i in g.rows]
            if all(s is not None for s in row_seeds):
                g.sim.seed([int(s) for s in row_seeds])   # env i seeded seed + i, as LaneNavEnv
            elif not self._seeded_once or self.randomization.active:
                g.sim.seed(self._episode_seeds(g, len(g.rows)))
            self._obs[g.rows] = g.sim.reset()
            for i in g.rows:
                self.reset_infos[int(i)] = self._views[int(i)].describe()
        self._seeded_once = True
        self._reset_seeds()
        self._reset_options()
        return self._obs.copy()

    def step_async(self, actions: NDArray) -> None:
        a = np.asarray(actions, dtype=np.float64)
        if a.shape != (self.num_envs, 2):
            if a.size != 2 * self.num_envs:
                raise ValueError(f"actions must have shape ({self.num_envs}, 2) in [-1, 1], got {a.shape}")
            a = a.reshape(self.num_envs, 2)
        if not np.isfinite(a).all():
            raise ValueError("actions contain NaN or inf; SB3 actions must be finite values in [-1, 1]")
        self._actions = a

    def step_wait(self):
        if self._actions is None:
            raise RuntimeError("step_wait() called without step_async()")
        a = np.clip(self._actions, -1.0, 1.0)
        self._actions = None
        phys = self._lo + 0.5 * (a + 1.0) * (self._hi - self._lo)
        n = self.num_envs
        rew = np.zeros(n, dtype=np.float32)
        term = np.zeros(n, dtype=bool)
        trunc = np.zeros(n, dtype=bool)
        progress = np.zeros(n)
        lap_done = np.zeros(n, dtype=bool)
        switch_s = self.randomization.switch_every_s
        switching: list[_Group] = []
        for g in self._groups:
            o, r, te, tr, _info = g.sim.step(phys[g.rows])
            g.steps += 1
            self._obs[g.rows] = o
            rew[g.rows] = r
            if switch_s is not None and g.steps * g.cfg.dt >= switch_s - 1e-9:
                tr = tr | ~te
                switching.append(g)
            term[g.rows], trunc[g.rows] = te, tr
            progress[g.rows] = g.sim.progress
            lap_done[g.rows] = g.sim.progress >= g.cfg.laps * g.sim.length
        dones = term | trunc
        infos: list[dict[str, Any]] = [{"progress": float(progress[i]), "lap_completed": bool(lap_done[i])}
                                       for i in range(n)]
        if dones.any():
            for i in np.flatnonzero(dones):
                infos[i]["terminal_observation"] = self._obs[i].copy()
                infos[i]["TimeLimit.truncated"] = bool(trunc[i] and not term[i])
                infos[i]["off_road"] = bool(term[i])
                infos[i]["is_success"] = bool(lap_done[i])  # EvalCallback's success rate = laps completed
            for g in self._groups:
                if any(g is s for s in switching):
                    self._rebuild(g)
                    g.sim.seed(self._episode_seeds(g, len(g.rows)))
                    self._obs[g.rows] = g.sim.reset()
                    for i in g.rows:
                        self.reset_infos[int(i)] = self._views[int(i)].describe()
                    continue
                mask = dones[g.rows]
                if mask.any():
                    self._obs[g.rows] = g.sim.reset(mask=mask)
        return self._obs.copy(), rew, dones, infos

    def close(self) -> None:
        """Nothing to release (no subprocesses)."""
        return None

    def _indices(self, indices: None | int | Iterable[int]) -> list[int]:
        if indices is None:
            return list(range(self.num_envs))
        if isinstance(indices, (int, np.integer)):
            return [int(indices)]
        return [int(i) for i in indices]

    def get_attr(self, attr_name: str, indices: None | int | Iterable[int] = None) -> list[Any]:
        """Attribute ``attr_name`` of each env view (see :class:`EnvView`)."""
        if not hasattr(self, "_views"):  # during VecEnv.__init__
            return [None] * self.num_envs if attr_name == "render_mode" else []
        return [getattr(self._views[i], attr_name) for i in self._indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: None | int | Iterable[int] = None) -> None:
        """Set a (non-read-only) attribute on each env view."""
        for i in self._indices(indices):
            setattr(self._views[i], attr_name, value)

    def env_method(self, method_name: str, *method_args: Any, indices: None | int | Iterable[int] = None,
                   **method_kwargs: Any) -> list[Any]:
        """Call ``method_name`` of each env view (e.g. ``"describe"``)."""
        return [getattr(self._views[i], method_name)(*method_args, **method_kwargs) for i in self._indices(indices)]

    def env_is_wrapped(self, wrapper_class: type, indices: None | int | Iterable[int] = None) -> list[bool]:
        """The envs are not Gymnasium envs, so no Gymnasium wrapper (e.g. Monitor) wraps them: all False."""
        return [False for _ in self._indices(indices)]

    def get_images(self) -> Sequence[NDArray | None]:
        """Top-down frames of every env (slow; for debugging)."""
        from lanenav_gym.envs.render import TopDownRenderer, render_frame

        out = []
        for i in range(self.num_envs):
            v = self._views[i]
            out.append(render_frame(TopDownRenderer(v.track), v.sim, v.row, None))
        return out

    # ------------------------------------------------------------------ extras
    @property
    def target_speeds(self) -> NDArray[np.float64]:
        """(n_envs,) current target speed v_t of each env [m/s] (also ``obs[:, 8]``)."""
        return self._obs[:, OBS_VT].astype(np.float64)

    def to_physical(self, actions: NDArray) -> NDArray[np.float64]:
        """SB3 actions (n_envs, 2) in [-1, 1] -> (v [m/s], omega [rad/s]) as the envs apply them."""
        a = np.clip(np.asarray(actions, dtype=np.float64).reshape(self.num_envs, 2), -1.0, 1.0)
        return self._lo + 0.5 * (a + 1.0) * (self._hi - self._lo)
