"""Run policies for whole episodes on the batched core and collect lap metrics and traces.

``drive_episodes`` is the one episode loop (evaluation, reproduction, comparison, RL evaluation and the
tuning toolkit all use it). Its stepping rule: reset every row, then each control period ask the policy
for the whole batch and step only the rows still running (``BatchSim.step(active=...)``); a row stops when
it is terminated or truncated or has covered ``distance_m``. Rows that stopped are not stepped again.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any, Callable, Protocol

import numpy as np
from numpy.typing import NDArray

from lanenav_gym.metrics import LapAccumulator
from lanenav_gym.sim.config import SimConfig
from lanenav_gym.sim.core import BatchSim

TRACE_FIELDS = ("t", "x", "y", "phi", "v", "omega", "v_cmd", "omega_cmd", "s", "lap", "e_y", "e_psi",
                "rho", "alpha", "beta", "lines_seen", "v_limit", "omega_limit", "accel_limit", "reward",
                "e_y_meas", "e_psi_meas")


class ActsOnBatch(Protocol):
    """Anything with ``act(obs (N, 11)) -> (N, 2)`` and ``reset()``: every agents policy."""

    def act(self, obs: NDArray) -> NDArray: ...

    def reset(self, mask: NDArray | None = None) -> None: ...


@dataclass
class Rollout:
    """Result of ``run_episodes``: one metrics dict per robot, optional traces, timing."""

    metrics: list[dict[str, Any]]
    traces: list[dict[str, NDArray]] | None
    wall_time_s: float
    robot_steps: int
    config: SimConfig
    extra: dict[str, Any] = field(default_factory=dict)


def run_episodes(
    policy: ActsOnBatch,
    config: SimConfig,
    num: int = 1,
    seed: int | None = 0,
    record: bool | int = False,
    sim: BatchSim | None = None,
    on_step: Callable[[int, BatchSim], None] | None = None,
) -> Rollout:
    """Run ``num`` robots (row i seeded ``seed + i``) with ``policy`` until every episode has ended.

    Args:
        policy: batched policy; rows that have ended are no longer stepped.
        config: the simulation config.
        num: batch size.
        seed: base seed.
        record: True records a per-step trace of every row, an int k of the first k rows.
        sim: reuse an existing BatchSim (must have ``num`` rows and the same config).
        on_step: called as ``on_step(step_index, sim)`` after each step (progress bars, video frames).
    """
    sim = sim if sim is not None else BatchSim(config, num)
    sim.seed(seed if seed is None else int(seed))
    n_rec = num if record is True else int(record or 0)
    traces: list[dict[str, list]] | None = [{k: [] for k in TRACE_FIELDS} for _ in range(n_rec)] or None

    def hook(step: int, info, reward, active) -> None:
        if traces is not None:
            _record(traces, sim, info, reward, active)
        if on_step is not None:
            on_step(step, sim)

    t0 = time.perf_counter()
    ep = drive_episodes(sim, policy, on_step=hook)
    wall = time.perf_counter() - t0
    step_ms = 1000.0 * wall / max(ep.robot_steps, 1)
    out = None
    if traces is not None:
        out = [{k: np.asarray(v) for k, v in tr.items()} for tr in traces]
    metrics = ep.accumulator.results(step_ms)
    if ep.world is not None:   # obstacle metrics (lanenav_gym.metrics.obstacles) join the lap metrics
        for m, w in zip(metrics, ep.world.results()):
            m.update(w)
    return Rollout(metrics, out, wall, ep.robot_steps, config)


@dataclass
class Episodes:
    """What ``drive_episodes`` returns.

    Attributes:
        accumulator: the lap metrics (``accumulator.results()``: one dict per row).
        covered_m: (N,) progress along the reference when each row stopped [m].
        robot_steps: control steps summed over rows.
        steps: control periods until the last row stopped.
    """

    accumulator: LapAccumulator
    covered_m: NDArray[np.float64]
    robot_steps: int
    steps: int
    world: Any = None   # lanenav_gym.metrics.obstacles.ObstacleAccumulator when the sim has world objects


def drive_episodes(sim: BatchSim, policy: ActsOnBatch, distance_m: float | None = None,
                   on_step: Callable[[int, Any, NDArray, NDArray], None] | None = None) -> Episodes:
    """Reset every row of ``sim`` and drive it with ``policy`` until every row has stopped (the stepping rule
    of the module docstring). The generators are used as seeded (call ``sim.seed`` first).

    Args:
        distance_m: a row also stops once it has covered this distance [m] (None: ``laps`` laps, where
            the core truncates anyway).
        on_step: called as ``on_step(step, info, reward, active)`` after each period, with the rows that
            were stepped in ``active`` (before this period's endings are removed). ``info`` holds views.
    """
    cfg = sim.cfg
    goal = cfg.laps * sim.length if distance_m is None else float(distance_m)
    kind = getattr(policy, "obs_kind", "vector")
    wants_images = kind == "image"
    obs = sim.reset()  # the core's observation buffer: refreshed in place by every step
    if wants_images and sim.images is None:
        raise ValueError(f"policy {getattr(policy, 'name', policy)!r} takes camera images: use mode='vision'")
    bind = getattr(policy, "bind", None)
    if callable(bind):   # a policy whose model follows the robot (agents.Policy.bind) reads the config
        bind(cfg)
    policy.reset()
    acc = LapAccumulator(sim.pose, cfg.target_speed, cfg.dt)
    wacc = None
    if sim.world is not None:
        from lanenav_gym.metrics.obstacles import ObstacleAccumulator

        wacc = ObstacleAccumulator(sim.num, cfg.dt)
    active = np.ones(sim.num, dtype=bool)
    covered = np.zeros(sim.num)
    steps = robot_steps = 0
    while active.any():
        if kind == "dict":   # e.g. a safety-filtered policy: vector + obstacle/scene parts (world.sim.obs_parts)
            from lanenav_gym.world.sim import obs_parts

            action = policy.act(obs_parts(sim))
        else:
            action = policy.act(sim.images if wants_images else obs)
        _, reward, term, trunc, info = sim.step(action, active=None if active.all() else active)
        acc.update(info, sim.pose, active, goal)
        if wacc is not None:
            wacc.update(info, active)
        covered = np.where(active, info.progress, covered)
        robot_steps += int(active.sum())
        steps += 1
        if on_step is not None:
            on_step(steps, info, reward, active)
        active = active & ~(term | trunc | (info.progress >= goal))
    return Episodes(acc, covered, robot_steps, steps, wacc)


def _record(traces, sim: BatchSim, info, reward, active) -> None:
    pose = sim.pose
    for i, tr in enumerate(traces):
        if not active[i]:
            continue
        vals = (info.t[i], pose[i, 0], pose[i, 1], pose[i, 2], info.v[i], info.omega[i], info.v_cmd[i],
                info.omega_cmd[i], info.s[i], info.lap[i], info.e_y[i], info.e_psi[i], info.rho[i],
                info.alpha[i], info.beta[i], info.lines_seen[i], info.v_limit[i], info.omega_limit[i],
                info.accel_limit[i], reward[i], info.e_y_meas[i], info.e_psi_meas[i])
        for k, v in zip(TRACE_FIELDS, vals):
            tr[k].append(v)
