"""Footprint geometry (compiled): distances between oriented rectangles and circles on the ground plane.

A footprint is an oriented rectangle (centre x, y [m], yaw [rad], half-length a, half-width b [m]) or a
circle (centre, radius). ``rect_rect_distance`` is the exact Euclidean distance between two rectangles
(0 when they touch or overlap: separating-axis test, then the smallest vertex-to-edge distance);
``rect_circle_distance`` the distance from a rectangle to a circle (0 when they overlap). Cones and
pedestrians are circles of radius ``max(length, width) / 2``; boxes and robots rectangles
(``SHAPE_IS_CIRCLE``, by class id).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from lanenav_gym.world.objects import OBJECT_CLASSES

#: per class id: 1 when the collision footprint is a circle (cone, person), else a rectangle
SHAPE_IS_CIRCLE = np.array([1.0 if c.shape in ("cone", "person") else 0.0 for c in OBJECT_CLASSES])
#: per class id: 1 when touching it is a collision
BLOCKING = np.array([1.0 if c.blocking else 0.0 for c in OBJECT_CLASSES])
#: per class id: the clearance [m] a safety filter keeps
CLEARANCE = np.array([c.clearance_m for c in OBJECT_CLASSES])


@njit(cache=True, nogil=True, inline="always")
def _seg_point_d2(ax, ay, bx, by, px, py):  # pragma: no cover - compiled
    dx, dy = bx - ax, by - ay
    L2 = dx * dx + dy * dy
    t = ((px - ax) * dx + (py - ay) * dy) / L2 if L2 > 0 else 0.0
    t = min(max(t, 0.0), 1.0)
    ex, ey = ax + t * dx - px, ay + t * dy - py
    return ex * ex + ey * ey


@njit(cache=True, nogil=True)
def rect_corners(x, y, yaw, a, b, out):  # pragma: no cover - compiled
    """The four corners (counter-clockwise) of a rectangle into ``out`` (4, 2)."""
    c, s = math.cos(yaw), math.sin(yaw)
    k = 0
    for u, v in ((a, b), (-a, b), (-a, -b), (a, -b)):
        out[k, 0] = x + c * u - s * v
        out[k, 1] = y + s * u + c * v
        k += 1


@njit(cache=True, nogil=True)
def _separated(pa, pb):  # pragma: no cover - compiled
    """Separating-axis test over the edge normals of both rectangles: True if an axis separates them."""
    for poly, other in ((pa, pb), (pb, pa)):
        for e in range(2):
            nx = -(poly[e + 1, 1] - poly[e, 1])
            ny = poly[e + 1, 0] - poly[e, 0]
            lo1 = hi1 = nx * poly[0, 0] + ny * poly[0, 1]
            for k in range(1, 4):
                p = nx * poly[k, 0] + ny * poly[k, 1]
                lo1 = min(lo1, p)
                hi1 = max(hi1, p)
            lo2 = hi2 = nx * other[0, 0] + ny * other[0, 1]
            for k in range(1, 4):
                p = nx * other[k, 0] + ny * other[k, 1]
                lo2 = min(lo2, p)
                hi2 = max(hi2, p)
            if hi1 < lo2 or hi2 < lo1:
                return True
    return False


@njit(cache=True, nogil=True)
def rect_rect_distance(x1, y1, yaw1, a1, b1, x2, y2, yaw2, a2, b2):  # pragma: no cover - compiled
    """Distance [m] between two oriented rectangles (0 if they touch or overlap)."""
    return rect_rect_distance_buf(x1, y1, yaw1, a1, b1, x2, y2, yaw2, a2, b2, np.empty((4, 2)), np.empty((4, 2)))


@njit(cache=True, nogil=True)
def rect_rect_distance_buf(x1, y1, yaw1, a1, b1, x2, y2, yaw2, a2, b2, pa, pb):  # pragma: no cover - compiled
    """``rect_rect_distance`` with caller-provided corner buffers ``pa``, ``pb`` (4, 2) (no allocation)."""
    rect_corners(x1, y1, yaw1, a1, b1, pa)
    rect_corners(x2, y2, yaw2, a2, b2, pb)
    if not _separated(pa, pb):
        return 0.0
    best = 1e300
    for poly, other in ((pa, pb), (pb, pa)):
        for e in range(4):
            ax, ay = poly[e, 0], poly[e, 1]
            bx, by = poly[(e + 1) % 4, 0], poly[(e + 1) % 4, 1]
            for k in range(4):
                d2 = _seg_point_d2(ax, ay, bx, by, other[k, 0], other[k, 1])
                if d2 < best:
                    best = d2
    return math.sqrt(best)


@njit(cache=True, nogil=True)
def rect_circle_distance(x, y, yaw, a, b, cx, cy, r):  # pragma: no cover - compiled
    """Distance [m] from an oriented rectangle to a circle (0 if they overlap)."""
    c, s = math.cos(yaw), math.sin(yaw)
    dx, dy = cx - x, cy - y
    u = c * dx + s * dy
    v = -s * dx + c * dy
    qu = max(abs(u) - a, 0.0)
    qv = max(abs(v) - b, 0.0)
    return max(math.hypot(qu, qv) - r, 0.0)


@njit(cache=True, nogil=True)
def footprint_distance(x, y, yaw, a, b, ox, oy, oyaw, olen, owid, circle, pa, pb):  # pragma: no cover - compiled
    """Distance [m] from the rectangle (x, y, yaw, a, b) to an object footprint (centre ``ox, oy``, yaw,
    length, width; a circle of radius max(length, width)/2 when ``circle``); ``pa``, ``pb`` (4, 2) scratch."""
    if circle:
        return rect_circle_distance(x, y, yaw, a, b, ox, oy, 0.5 * max(olen, owid))
    return rect_rect_distance_buf(x, y, yaw, a, b, ox, oy, oyaw, 0.5 * olen, 0.5 * owid, pa, pb)
