"""The vision obstacle sensor: the multi-task net's detections as the obstacle part of the observation.

``SimConfig(mode="vision", obstacles=..., obstacle_sensor="detect")`` makes ``world.sensor.make_sensor``
build a :class:`VisionObstacleSensor` (registered for vision mode in ``lanenav_gym.world.sensor``; this
module, and torch with it, is imported only then). Per camera frame the core renders (objects drawn in,
``ObjectWorld.capture``) :meth:`on_frames` runs ``DetectionObstacleSensor`` once and keeps the detections
in the world frame (the robot-frame rows (x, y) put at the pose the frame was taken at). :meth:`observe`
(after every world step and at reset) writes ``world.obstacles[rows]`` (layout ``OBSTACLE_NAMES``) from the
row's newest detections seen from the robot's current pose:

- x, y: robot frame [m]; yaw: the track heading at the detection's station minus the robot heading
  (a box gives no yaw; objects stand along the lane);
- length, width: the class's default size; class: the detected class id; seen = 1; speed = 0 (one frame
  gives no velocity);
- ds, d: station ahead of the robot (wrapped to (-L/2, L/2]) and lateral offset of the detection's
  projection onto the reference line;
- blocking classes only (no signals), one per place (detections of different classes within SAME_PLACE_M
  = 0.5 m of a higher-scoring one are dropped: the net's NMS is per class), sorted by distance, the K nearest; unfilled rows all zero (seen 0).

The pose used is the core's pose (the one the frame was rendered at), so between frames (a dropped frame,
a perception period longer than the control period) old detections move with the robot's exact motion.
The scene part (signal, zebra) stays ground truth.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from lanenav_gym.perception.detect import (DET_CLASS, DET_FIELDS, DET_SCORE, DET_X, DET_Y,
                                          DetectionObstacleSensor)
from lanenav_gym.world.geometry import BLOCKING


class VisionObstacleSensor:
    """``ObstacleSensor`` from camera detections (see the module docstring). ``detector``: a
    ``DetectionObstacleSensor`` (default: the shipped weights, nominal camera, score >= 0.3)."""

    name = "detection (multi-task net)"

    def __init__(self, cfg: Any = None, detector: DetectionObstacleSensor | None = None) -> None:
        self.detector = detector if detector is not None else DetectionObstacleSensor()
        self._world_dets: dict[int, NDArray[np.float64]] = {}   # row -> (k, 6) world-frame detections

    def forget(self, world: Any, rows: NDArray[np.int64]) -> None:
        """Drop the detections of ``rows`` (a new episode)."""
        for i in np.asarray(rows).tolist():
            self._world_dets.pop(int(i), None)

    def on_frames(self, world: Any, rows: NDArray[np.int64], poses: NDArray[np.float64],
                  frames: NDArray[np.uint8]) -> None:
        """Detect in the frames (M, H, W, 3) taken at world ``poses`` (M, 3) by ``rows`` (M,); a row's newest wins."""
        dets = self.detector.observe(np.asarray(frames))
        for i, p, d in zip(np.asarray(rows).tolist(), poses, dets):
            d = _one_per_place(d[BLOCKING[d[:, DET_CLASS].astype(np.int64)] > 0]) if len(d) else d
            c, s = np.cos(p[2]), np.sin(p[2])
            w = d.copy()
            w[:, DET_X] = p[0] + c * d[:, DET_X] - s * d[:, DET_Y]
            w[:, DET_Y] = p[1] + s * d[:, DET_X] + c * d[:, DET_Y]
            self._world_dets[int(i)] = w

    def detections(self, row: int) -> NDArray[np.float64]:
        """The newest world-frame detections of ``row`` (k, 6): x, y [m], length, width [m], class, score."""
        return self._world_dets.get(int(row), np.zeros((0, DET_FIELDS)))

    def observe(self, world: Any, state: NDArray, rows: NDArray, images: NDArray | None) -> None:
        from lanenav_gym.sim.core import _PHI, _S, _X, _Y

        track = world.track
        length = float(track.length)
        obs = world.obstacles
        k_obs = obs.shape[1]
        for i in np.asarray(rows).tolist():
            obs[i] = 0.0
            w = self.detections(i)
            if not len(w):
                continue
            x, y, phi, s_r = state[i, _X], state[i, _Y], state[i, _PHI], state[i, _S]
            c, s = np.cos(phi), np.sin(phi)
            dx, dy = w[:, DET_X] - x, w[:, DET_Y] - y
            rx, ry = c * dx + s * dy, -s * dx + c * dy
            order = np.argsort(np.hypot(rx, ry), kind="stable")[:k_obs]
            so, eo, ho = track.project(w[order, :2], s_r + rx[order])
            n = len(order)
            obs[i, :n, 0] = rx[order]
            obs[i, :n, 1] = ry[order]
            obs[i, :n, 2] = (ho - phi + np.pi) % (2.0 * np.pi) - np.pi
            obs[i, :n, 3] = w[order, 2]
            obs[i, :n, 4] = w[order, 3]
            obs[i, :n, 5] = w[order, DET_CLASS]
            obs[i, :n, 6] = 1.0
            obs[i, :n, 8] = (so - s_r + 0.5 * length) % length - 0.5 * length
            obs[i, :n, 9] = eo


#: detections of one frame closer than this [m] on the ground are one object (the net's NMS is per class)
SAME_PLACE_M = 0.5


def _one_per_place(d: NDArray[np.float64]) -> NDArray[np.float64]:
    """Greedy class-agnostic suppression: by falling score, drop a detection within SAME_PLACE_M of a kept one."""
    order = np.argsort(-d[:, DET_SCORE], kind="stable")
    keep: list[int] = []
    for j in order.tolist():
        if all(np.hypot(d[j, DET_X] - d[q, DET_X], d[j, DET_Y] - d[q, DET_Y]) >= SAME_PLACE_M for q in keep):
            keep.append(j)
    return d[np.sort(np.asarray(keep, dtype=np.int64))]


def factory(cfg: Any):
    """The vision-mode obstacle sensor of ``cfg``: detections for ``obstacle_sensor="detect"``, else truth."""
    if getattr(cfg, "obstacle_sensor", "truth") == "detect":
        return VisionObstacleSensor(cfg)
    from lanenav_gym.world.sensor import GroundTruthObstacleSensor

    return GroundTruthObstacleSensor()
