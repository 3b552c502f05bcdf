"""Run policies for whole episodes on the batched core and collect lap metrics and traces."""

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
                "rho", "alpha", "beta", "lines_seen", "v_limit", "omega_limit", "accel_limit", "reward")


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
    obs = sim.reset()
    policy.reset()
    acc = LapAccumulator(sim.pose, config.target_speed, config.dt)
    laps_length = config.laps * sim.length
    n_rec = num if record is True else int(record or 0)
    traces: list[dict[str, list]] | None = [{k: [] for k in TRACE_FIELDS} for _ in range(n_rec)] or None
    active = np.ones(num, dtype=bool)
    steps = 0
    robot_steps = 0
    t0 = time.perf_counter()
    wants_images = getattr(policy, "obs_kind", "vector") == "image"
    if wants_images and sim.images is None:
        raise ValueError(f"policy {getattr(policy, 'name', policy)!r} takes camera images: use mode='vision'")
    while active.any():
        action = policy.act(sim.images if wants_images else obs)
        _, reward, term, trunc, info = sim.step(action, active=None if active.all() else active)
        acc.update(info, sim.pose, active, laps_length)
        robot_steps += int(active.sum())
        if traces is not None:
            _record(traces, sim, info, reward, active)
        active &= ~(term | trunc)
        steps += 1
        if on_step is not None:
            on_step(steps, sim)
    wall = time.perf_counter() - t0
    step_ms = 1000.0 * wall / max(robot_steps, 1)
    out = None
    if traces is not None:
        out = [{k: np.asarray(v) for k, v in tr.items()} for tr in traces]
    return Rollout(acc.results(step_ms), out, wall, robot_steps, config)


def _record(traces, sim: BatchSim, info, reward, active) -> None:
    pose = sim.pose
    for i, tr in enumerate(traces):
        if not active[i]:
            continue
        vals = (info.t[i], pose[i, 0], pose[i, 1], pose[i, 2], info.v[i], info.omega[i], info.v_cmd[i],
                info.omega_cmd[i], info.s[i], info.lap[i], info.e_y[i], info.e_psi[i], info.rho[i],
                info.alpha[i], info.beta[i], info.lines_seen[i], info.v_limit[i], info.omega_limit[i],
                info.accel_limit[i], reward[i])
        for k, v in zip(TRACE_FIELDS, vals):
            tr[k].append(v)
