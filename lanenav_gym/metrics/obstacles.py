"""Obstacle metrics (issue 12), per robot over the control steps k = 1..n of an episode with world objects.

- ``collisions``: 1 if the episode ended by the robot's footprint touching a blocking object, else 0
  (``info["collision"]``; a collision terminates, so at most one per episode).
- ``min_clearance_m``: min_k c_k, c_k the distance [m] between the robot footprint and the nearest blocking
  object's footprint after step k (``lanenav_gym.world.geometry``: exact rectangle-rectangle /
  rectangle-circle distances); None without blocking objects.
- ``signal_violations``: stop-line crossings of the robot's front while the signal is red.
- ``stops``: entries into v_k < ``STOP_SPEED`` = 0.05 m/s after the robot first reached 0.5 m/s (the launch
  from rest is not a stop); ``stopped_time_s`` = dt x the number of such steps with v_k < STOP_SPEED [s].
- ``time_lost_s`` (computed by the callers that also run the obstacle-free lap, ``time_lost``):
  T_obstacles - T_free, the completion times of the same controller, safety filter, seed and config with
  and without the objects [s] (``free_config``: with a filter, the obstacle-free lap has a world without
  objects, so that the filter runs in it as it does with them); None unless both laps were completed.
  It can be negative: the filter's lane change may take a lap in the shorter inner lane, and its
  re-targeting of a robot far off the lane centre (``agents.safety``) acts in both laps alike.
"""

from __future__ import annotations

from typing import Any

import numpy as np

STOP_SPEED = 0.05
MOVING_SPEED = 0.5
OBSTACLE_KEYS = ("collisions", "min_clearance_m", "signal_violations", "stops", "stopped_time_s")


class ObstacleAccumulator:
    """Accumulates the obstacle metrics of N rows from ``StepInfo.world`` (only rows in ``active``)."""

    def __init__(self, n: int, dt: float) -> None:
        self.dt = float(dt)
        self.collision = np.zeros(n, dtype=bool)
        self.min_clear = np.full(n, np.inf)
        self.violations = np.zeros(n, dtype=np.int64)
        self.stops = np.zeros(n, dtype=np.int64)
        self.stopped_steps = np.zeros(n, dtype=np.int64)
        self._moved = np.zeros(n, dtype=bool)
        self._stopped = np.zeros(n, dtype=bool)

    def update(self, info, active) -> None:
        w = info.world
        a = np.asarray(active, dtype=bool)
        self.collision |= a & w["collision"]
        self.min_clear = np.where(a, np.minimum(self.min_clear, w["clearance_m"]), self.min_clear)
        self.violations = np.where(a, w["signal_violations"], self.violations)
        v = np.asarray(info.v)
        slow = a & self._moved & (v < STOP_SPEED)
        self.stops += slow & ~self._stopped
        self.stopped_steps += slow
        self._stopped = np.where(a, slow, self._stopped)
        self._moved |= a & (v >= MOVING_SPEED)

    def results(self) -> list[dict[str, Any]]:
        return [{"collisions": int(self.collision[i]),
                 "min_clearance_m": None if not np.isfinite(self.min_clear[i]) else float(self.min_clear[i]),
                 "signal_violations": int(self.violations[i]), "stops": int(self.stops[i]),
                 "stopped_time_s": float(self.stopped_steps[i] * self.dt)} for i in range(len(self.collision))]


def free_config(cfg: Any, safety_filter: str | None) -> Any:
    """The config of the obstacle-free reference lap of ``cfg`` (a ``SimConfig``, with or without objects)
    driven with ``safety_filter`` (None / "none": no filter): no world without a filter, an empty one (the
    scenario's ego footprint) with it (the filter runs on the world's observation parts; its lane logic acts
    on a free road too)."""
    from lanenav_gym.envs.lanenav import make_config
    from lanenav_gym.world.scenario import Scenario, resolve

    if safety_filter in (None, "none"):
        return make_config(cfg, obstacles=None)
    if cfg.obstacles is None:     # a config without objects: an empty world with the default ego footprint
        return make_config(cfg, obstacles=Scenario("empty", ()))
    sc = resolve(cfg.obstacles)   # the same ego footprint, no objects
    return make_config(cfg, obstacles=Scenario("empty", (), robot_length_m=sc.robot_length_m,
                                               robot_width_m=sc.robot_width_m))


def time_lost(with_obstacles: dict[str, Any], free: dict[str, Any]) -> float | None:
    """T_obstacles - T_free [s] from two lap-metric dicts (None unless both completed)."""
    a, b = with_obstacles.get("completion_time_s"), free.get("completion_time_s")
    return None if a is None or b is None else float(a) - float(b)


#: a track counts for the velocity error once it has this many detections (its velocity is observable)
TRACK_MIN_HITS = 3
#: ... and when a true object of its class is this close to its predicted position [m] (the box-bottom
#: back-projection has range errors of up to ~2.5 m at 15-20 m)
TRACK_MATCH_M = 3.0
#: a true object faster than this [m/s] counts as moving in the velocity-error statistics
MOVING_OBJECT_MPS = 0.05


class TrackingAccumulator:
    """Velocity error of a tracking obstacle sensor (``perception.obstacle_sensor.VisionObstacleSensor``)
    against the true objects, per class, over the control steps of the rows that were stepped.

    After each step, every live track of a row with at least ``TRACK_MIN_HITS`` detections, predicted to the
    row's time, is matched to the nearest true object of its class within ``TRACK_MATCH_M``; the error is
    ``|v_est - v_true|`` [m/s] (world-frame vectors: the filter's velocity; the object's speed along its
    yaw). ``results()``: per class name and motion (``"robot moving"``: true speed > ``MOVING_OBJECT_MPS``,
    ``"robot static"``) ``{"n", "mean_mps", "p90_mps", "true_mean_mps"}`` (samples, mean and 90th
    percentile of the error, mean true speed) and ``"unmatched"`` (track-steps with no true object of their
    class that close)."""

    def __init__(self, n: int) -> None:
        self.last_t = np.full(n, -np.inf)
        self.err: dict[tuple[int, bool], list[float]] = {}
        self.true: dict[tuple[int, bool], list[float]] = {}
        self.unmatched = 0

    def update(self, sim) -> None:
        w = sim.world
        sensor = w.sensor
        if sensor is None or not hasattr(sensor, "tracks"):
            return
        for i in np.flatnonzero(w.time > self.last_t).tolist():
            self.last_t[i] = w.time[i]
            tr = sensor.tracks(i)
            if tr is None or not len(tr):
                continue
            x, _P = tr.predict(float(w.time[i]))
            objs, spd = w.objects[i], w.speed[i]
            for j in np.flatnonzero(tr.hits >= TRACK_MIN_HITS).tolist():
                same = np.flatnonzero(objs[:, 6].astype(np.int64) == tr.cls[j])
                if not len(same):
                    self.unmatched += 1
                    continue
                d = np.hypot(objs[same, 0] - x[j, 0], objs[same, 1] - x[j, 1])
                if d.min() > TRACK_MATCH_M:
                    self.unmatched += 1
                    continue
                k = same[int(np.argmin(d))]
                vt = spd[k] * np.array([np.cos(objs[k, 2]), np.sin(objs[k, 2])])
                key = (int(tr.cls[j]), bool(spd[k] > MOVING_OBJECT_MPS))
                self.err.setdefault(key, []).append(float(np.hypot(*(x[j, 2:] - vt))))
                self.true.setdefault(key, []).append(float(spd[k]))

    def results(self) -> dict[str, Any]:
        from lanenav_gym.world.objects import class_names

        names = class_names()
        out: dict[str, Any] = {}
        for key in sorted(self.err):
            c, moving = key
            e = np.asarray(self.err[key])
            name = (names[c] if c < len(names) else str(c)) + (" moving" if moving else " static")
            out[name] = {"n": int(e.size), "mean_mps": float(e.mean()), "p90_mps": float(np.percentile(e, 90)),
                         "true_mean_mps": float(np.mean(self.true[key]))}
        out["unmatched"] = int(self.unmatched)
        return out
