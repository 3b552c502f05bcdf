"""Where the obstacle part of the observation comes from: the ``ObstacleSensor`` protocol.

``GroundTruthObstacleSensor`` (preset mode, and vision mode with ``obstacle_sensor="truth"``) keeps what the
world kernel computes from the true object states (``lanenav_gym.world.sim``: the K nearest blocking
objects in the robot frame, seen = 1). A detection-based sensor (the YOLOP detection head: boxes turned into
ground positions by the bottom-centre homography) implements ``observe`` and registers itself with
``register_sensor("vision", factory)``; ``make_sensor(cfg)`` then uses it for ``mode="vision"``. Its
``observe`` receives the world, the core's state matrix, the rows stepped and the camera frames captured
this period (``BatchSim.images``, or None) and overwrites ``world.obstacles[rows]`` (same layout:
``OBSTACLE_NAMES``; undetected objects are rows with seen = 0).

Registered here for vision mode: ``lanenav_gym.perception.obstacle_sensor.factory`` (imported when a
vision-mode world is built, so ``import lanenav_gym`` does not import torch): the multi-task net's
detections, tracked across frames, for ``SimConfig(obstacle_sensor="detect")``, ground truth for
``"truth"`` (the default). A sensor may also implement ``on_frames(world, rows, poses, frames, release_s=None)``
(called by ``ObjectWorld.capture`` with every batch of camera frames and their world poses; the frames show
the objects as at ``world.time[rows]``; ``release_s`` (M,) is when each frame's result reaches the
controller, capture + ``timing.perception_latency_s``, None = at once), ``forget(world, rows)`` (episode
reset) and ``tracks(row)`` (its tracks, for ``metrics.obstacles.TrackingAccumulator``). A sensor may also
overwrite ``world.scene[rows]`` in ``observe`` (same layout, ``SCENE_NAMES``): the detection sensor
perceives the signal and the zebra occupancy (``lanenav_gym.perception.scene_sensor``).
"""

from __future__ import annotations

from typing import Any, Callable, Protocol

from numpy.typing import NDArray


class ObstacleSensor(Protocol):
    name: str

    def observe(self, world: Any, state: NDArray, rows: NDArray, images: NDArray | None) -> None: ...


class GroundTruthObstacleSensor:
    """The true objects (the kernel already filled ``world.obstacles``): nothing to do."""

    name = "ground truth"

    def observe(self, world: Any, state: NDArray, rows: NDArray, images: NDArray | None) -> None:
        return None


_SENSORS: dict[str, Callable[[Any], ObstacleSensor]] = {}


def register_sensor(mode: str, factory: Callable[[Any], ObstacleSensor]) -> None:
    """Use ``factory(cfg)`` as the obstacle sensor of simulations in ``mode`` ("preset" or "vision")."""
    if mode not in ("preset", "vision"):
        raise ValueError(f"mode must be 'preset' or 'vision', got {mode!r}")
    _SENSORS[mode] = factory


def make_sensor(cfg: Any) -> ObstacleSensor:
    """The obstacle sensor of a config (ground truth unless one is registered for its mode)."""
    factory = _SENSORS.get(cfg.mode)
    return GroundTruthObstacleSensor() if factory is None else factory(cfg)


def sensor_name(cfg: Any) -> str:
    return make_sensor(cfg).name


def _vision_factory(cfg: Any) -> ObstacleSensor:
    from lanenav_gym.perception.obstacle_sensor import factory   # lazy: torch

    return factory(cfg)


register_sensor("vision", _vision_factory)
