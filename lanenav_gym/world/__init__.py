"""World objects beyond the painted course: obstacles, pedestrians, signals (issue 12).

`objects` holds the contract every part shares (class table and the per-object state row layout);
scenarios, motion and collision checking build on it.
"""
from lanenav_gym.world.objects import (OBJ_CLASS, OBJ_FIELDS, OBJ_H, OBJ_L, OBJ_W, OBJ_X, OBJ_Y, OBJ_YAW,
                                       OBJECT_CLASSES, ObjectClass, class_id, class_names)

__all__ = ["OBJ_CLASS", "OBJ_FIELDS", "OBJ_H", "OBJ_L", "OBJ_W", "OBJ_X", "OBJ_Y", "OBJ_YAW",
           "OBJECT_CLASSES", "ObjectClass", "class_id", "class_names"]
