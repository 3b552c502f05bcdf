"""The object classes of the world and the state-row layout shared by simulation, rendering and perception.

An object's state at one instant is one float64 row of ``OBJ_FIELDS`` entries, world frame (x east, y north):

    [x, y, yaw, length, width, height, class]
     m  m  rad  m       m      m       class id (index into ``class_names()``)

``(x, y)`` is the centre of the object's footprint on the ground, ``yaw`` the heading of its length axis
(CCW from +x), ``length``/``width`` the footprint, ``height`` its height above the ground. A batch of K
objects is a ``(K, OBJ_FIELDS)`` array; the renderer, the collision check and the observation all read
this layout, so a new kind of object is a row in ``OBJECT_CLASSES`` plus its shape in the renderer.
"""
from __future__ import annotations

from dataclasses import dataclass

from lanenav_gym.errors import ConfigError

OBJ_X, OBJ_Y, OBJ_YAW, OBJ_L, OBJ_W, OBJ_H, OBJ_CLASS = range(7)
OBJ_FIELDS = 7


@dataclass(frozen=True)
class ObjectClass:
    """One kind of world object: its default size [m], shape for the renderer, colour and clearance.

    ``clearance_m`` is the extra distance [m] a safety filter keeps from the object's footprint;
    ``blocking`` says whether touching it is a collision (a signal is not an obstacle).
    """

    name: str
    length_m: float
    width_m: float
    height_m: float
    shape: str                     # "cone" | "box" | "robot" | "person" | "signal"
    colour_rgb: tuple[int, int, int]
    clearance_m: float
    blocking: bool = True


# Sizes: traffic cone 0.3 m base x 0.45 m (a common road cone); box 0.5 m cube (guess); AI Formula robot
# footprint about 1.0 x 0.7 m (issue 12) and 0.6 m tall (guess); pedestrian 0.5 x 0.4 x 1.7 m; signal pole.
OBJECT_CLASSES: tuple[ObjectClass, ...] = (
    ObjectClass("cone", 0.30, 0.30, 0.45, "cone", (235, 80, 20), 0.30),
    ObjectClass("box", 0.50, 0.50, 0.50, "box", (150, 110, 60), 0.30),
    ObjectClass("robot", 1.00, 0.70, 0.60, "robot", (200, 30, 30), 0.50),
    ObjectClass("pedestrian", 0.40, 0.50, 1.70, "person", (40, 60, 160), 0.80),
    ObjectClass("signal", 0.20, 0.20, 2.00, "signal", (40, 40, 40), 0.20, blocking=False),
)


def class_names() -> tuple[str, ...]:
    """Class names in id order (the ``class`` field of a state row is the index)."""
    return tuple(c.name for c in OBJECT_CLASSES)


def class_id(name: str) -> int:
    """The id of class ``name``; a clear error lists the allowed names."""
    names = class_names()
    if name not in names:
        raise ConfigError(f"unknown object class {name!r}; allowed: {', '.join(names)}")
    return names.index(name)
