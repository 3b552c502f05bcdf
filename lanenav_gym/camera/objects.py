"""World objects in the camera frame: shaded 3-D shapes, per-pixel labels and 2-D boxes.

Input is the shared state layout of :mod:`lanenav_gym.world.objects`: a ``(K, 7)`` array of rows
``[x, y, yaw, length, width, height, class]`` in the world frame [m, m, rad, m, m, m, id]. Each class's
``shape`` ("cone", "box", "robot", "person", "signal") is built from convex parts (cuboids and
frustums) in the object frame (x along the length axis, y left, z up, origin at the footprint centre on
the ground), scaled to the row's length/width/height, placed at the row's pose and projected with the
same :class:`~lanenav_gym.camera.model.Camera` as the markings.

Visibility: the painter's algorithm. Objects are drawn far to near (distance of the footprint centre from
the camera), and within an object its faces far to near after back-face culling (every part is convex).
Objects do not interpenetrate, so this is exact except for parts of one object that interleave in depth,
which the shapes here avoid. Faces are clipped at the camera's near plane. Shading is Lambertian with a
fixed sun plus an ambient term; lamps are emissive. Haze: a face's colour blends towards the fog colour
by the renderer's fog weight at the object's ground range (the image-space haze of the renderer is
computed for the ground plane and would paint everything above the horizon as sky, so objects are drawn
after it).

Labels (:class:`ObjectLabels`): the instance map (0 none, 1 + row index), the class map (0 none,
1 + class id), the drivable area (road surface not covered by an object, within the label range) and one
2-D box per object with at least one visible pixel: the bounding box of its visible pixels in pixel-edge
coordinates ``[u0, v0, u1, v1)`` (u1, v1 exclusive), so box and pixels agree by construction. In the
renderer's label map object pixels become ``LABEL_OBJECT`` (they occlude the markings behind them).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from typing import TYPE_CHECKING

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from lanenav_gym.errors import ConfigError
from lanenav_gym.world.objects import (OBJ_CLASS, OBJ_FIELDS, OBJ_H, OBJ_L, OBJ_W, OBJ_X, OBJ_Y, OBJ_YAW,
                                       OBJECT_CLASSES)

if TYPE_CHECKING:
    from lanenav_gym.camera.model import Camera
    from lanenav_gym.camera.render import Renderer

LABEL_OBJECT = 4  # renderer label-map value of object pixels (after 0 bg, 1 line, 2 zebra, 3 stop)

_SHIFT = 4
_SCALE = float(1 << _SHIFT)
_SUN = np.array([0.35, -0.45, 0.82]) / np.linalg.norm([0.35, -0.45, 0.82])  # world frame, towards the sun
_AMBIENT = 0.45

# extra colours of the shapes (RGB); the class colour comes from OBJECT_CLASSES
_WHITE = (235, 235, 230)
_BLACK = (30, 30, 32)
_GREY = (120, 122, 125)
_SKIN = (205, 160, 130)
_JEANS = (45, 55, 85)
_LAMP_OFF = (45, 40, 40)
_RED_ON = (255, 40, 30)
_GREEN_ON = (40, 255, 90)


@dataclass
class ObjectLabels:
    """Per-pixel object labels and 2-D boxes of one frame (camera resolution).

    Attributes:
        instance: (H, W) uint8, 0 = no object, else 1 + the object's row index in the input.
        classes: (H, W) uint8, 0 = no object, else 1 + class id.
        drivable: (H, W) bool, road surface not covered by an object and within ``label_range``.
        boxes: (k, 4) float64 ``[u0, v0, u1, v1)`` px of the visible pixels (u1, v1 exclusive).
        box_class: (k,) int64 class ids. box_row: (k,) int64 row of each box in the input array.
        box_pixels: (k,) int64 visible pixels. box_range: (k,) ground distance [m] of the object's centre
            from the camera.
    """

    instance: NDArray[np.uint8]
    classes: NDArray[np.uint8]
    drivable: NDArray[np.bool_]
    boxes: NDArray[np.float64]
    box_class: NDArray[np.int64]
    box_row: NDArray[np.int64]
    box_pixels: NDArray[np.int64]
    box_range: NDArray[np.float64]


def check_objects(objects: ArrayLike) -> NDArray[np.float64]:
    """Validate a ``(K, 7)`` object array (finite, positive sizes, known classes); returns float64."""
    a = np.asarray(objects, dtype=float)
    if a.ndim == 1 and a.size == 0:
        a = a.reshape(0, OBJ_FIELDS)
    if a.ndim != 2 or a.shape[1] != OBJ_FIELDS:
        raise ConfigError(f"objects must be a (K, {OBJ_FIELDS}) array [x, y, yaw, length, width, height, class], "
                          f"got shape {a.shape}")
    if a.shape[0] > 254:
        raise ConfigError(f"at most 254 objects per frame can be drawn, got {a.shape[0]}")
    if not np.isfinite(a).all():
        raise ConfigError("objects must be finite (no NaN or inf)")
    if (a[:, OBJ_L:OBJ_H + 1] <= 0).any():
        raise ConfigError("object length, width and height must be > 0 m")
    cls = a[:, OBJ_CLASS]
    if ((cls != np.round(cls)) | (cls < 0) | (cls >= len(OBJECT_CLASSES))).any():
        raise ConfigError(f"object class ids must be integers in [0, {len(OBJECT_CLASSES) - 1}], "
                          f"got {sorted(set(cls.tolist()))}")
    return a


# ------------------------------------------------------------------------------------------------ shapes
def _cuboid(x0: float, x1: float, y0: float, y1: float, z0: float, z1: float, colour, emissive: bool = False
            ) -> list[tuple]:
    """Faces of an axis-aligned cuboid in the unit object frame: (vertices (4,3), outward normal, colour,
    emissive)."""
    v = np.array([[x0, y0, z0], [x1, y0, z0], [x1, y1, z0], [x0, y1, z0],
                  [x0, y0, z1], [x1, y0, z1], [x1, y1, z1], [x0, y1, z1]])
    quads = (((0, 1, 2, 3), (0, 0, -1)), ((4, 5, 6, 7), (0, 0, 1)), ((0, 1, 5, 4), (0, -1, 0)),
             ((2, 3, 7, 6), (0, 1, 0)), ((1, 2, 6, 5), (1, 0, 0)), ((3, 0, 4, 7), (-1, 0, 0)))
    return [(v[list(q)], np.array(n, float), colour, emissive) for q, n in quads]


def _frustum(z0: float, z1: float, r0: float, r1: float, colour, n: int = 10, top: bool = True) -> list[tuple]:
    """Side faces (and the top) of a regular n-sided frustum around the z axis (radii in unit-frame
    half-sizes: x and y are scaled by length and width afterwards)."""
    a = np.linspace(0.0, 2 * np.pi, n, endpoint=False) + np.pi / n
    c, s = np.cos(a), np.sin(a)
    faces = []
    slope = (r0 - r1) / max(z1 - z0, 1e-9)
    for i in range(n):
        j = (i + 1) % n
        quad = np.array([[r0 * c[i], r0 * s[i], z0], [r0 * c[j], r0 * s[j], z0],
                         [r1 * c[j], r1 * s[j], z1], [r1 * c[i], r1 * s[i], z1]])
        if r1 <= 1e-9:
            quad = quad[:3]
        am = a[i] + np.pi / n
        nrm = np.array([math.cos(am), math.sin(am), slope])
        faces.append((quad, nrm / np.linalg.norm(nrm), colour, False))
    if top and r1 > 1e-9:
        faces.append((np.column_stack((r1 * c, r1 * s, np.full(n, z1))), np.array([0.0, 0.0, 1.0]), colour, False))
    return faces


@lru_cache(maxsize=None)
def _template(shape: str, colour: tuple[int, int, int], lamp: str) -> tuple:
    """Faces of a shape in the *unit* object frame: x, y in [-0.5, 0.5] (scaled by length, width), z in
    [0, 1] (scaled by height). ``lamp`` is "red" / "green" for the signal's lit lamp."""
    f: list[tuple] = []
    if shape == "cone":
        f += _cuboid(-0.5, 0.5, -0.5, 0.5, 0.0, 0.06, _BLACK)
        f += _frustum(0.06, 0.45, 0.40, 0.24, colour, top=False)
        f += _frustum(0.45, 0.65, 0.24, 0.16, _WHITE, top=False)
        f += _frustum(0.65, 1.0, 0.16, 0.0, colour, top=False)
    elif shape == "box":
        f += _cuboid(-0.5, 0.5, -0.5, 0.5, 0.0, 1.0, colour)
    elif shape == "robot":
        for sx in (-1, 1):
            for sy in (-1, 1):
                x0 = sx * 0.36 - 0.12
                y0 = sy * 0.41 - 0.09
                f += _cuboid(x0, x0 + 0.24, y0, y0 + 0.18, 0.0, 0.45, _BLACK)          # wheels
        f += _cuboid(-0.5, 0.5, -0.32, 0.32, 0.15, 0.6, colour)                         # chassis
        f += _cuboid(-0.3, 0.25, -0.25, 0.25, 0.6, 1.0, _WHITE)                         # cover / sensors
    elif shape == "person":
        f += _cuboid(-0.2, 0.2, -0.28, -0.04, 0.0, 0.47, _JEANS)                        # legs
        f += _cuboid(-0.2, 0.2, 0.04, 0.28, 0.0, 0.47, _JEANS)
        f += _cuboid(-0.3, 0.3, -0.42, 0.42, 0.47, 0.83, colour)                        # torso
        f += _frustum(0.85, 1.0, 0.25, 0.2, _SKIN, n=8)                                 # head
    elif shape == "signal":
        f += _cuboid(-0.25, 0.25, -0.25, 0.25, 0.0, 0.72, _GREY)                         # pole
        f += _cuboid(-0.5, 0.5, -0.5, 0.5, 0.72, 1.0, colour)                            # housing
        red = _RED_ON if lamp == "red" else _LAMP_OFF
        green = _GREEN_ON if lamp == "green" else _LAMP_OFF
        for sx in (-1, 1):  # lamps on both faces of the housing (visible from both directions)
            x0, x1 = (0.5, 0.62) if sx > 0 else (-0.62, -0.5)
            f += _cuboid(x0, x1, -0.3, 0.3, 0.87, 0.97, red, emissive=lamp == "red")
            f += _cuboid(x0, x1, -0.3, 0.3, 0.75, 0.85, green, emissive=lamp == "green")
    else:
        raise ConfigError(f"unknown object shape {shape!r}; allowed: cone, box, robot, person, signal")
    nv = np.array([len(v) for v, *_ in f])
    verts = np.zeros((len(f), int(nv.max()), 3))
    for i, (v, *_) in enumerate(f):
        verts[i, :len(v)] = v
        verts[i, len(v):] = v[-1]  # padding repeats the last vertex (dropped before drawing)
    return (verts, nv, np.array([n for _, n, _, _ in f]), np.array([c for *_, c, _ in f], float),
            np.array([e for *_, e in f], bool))


# ---------------------------------------------------------------------------------------------- drawing
def _fog_weight(cfg, rng_m: float) -> float:
    return float(np.clip((rng_m - cfg.fog_start) / (cfg.fog_end - cfg.fog_start), 0.0, 1.0))


def _clip_near(pts: NDArray, z: NDArray, near: float) -> NDArray | None:
    """Sutherland-Hodgman clip of a (n, 3) polygon to camera depth z >= near."""
    inside = z >= near
    if inside.all():
        return pts
    if not inside.any():
        return None
    out = []
    n = len(pts)
    for i in range(n):
        j = (i + 1) % n
        if inside[i]:
            out.append(pts[i])
        if inside[i] != inside[j]:
            t = (near - z[i]) / (z[j] - z[i])
            out.append(pts[i] + t * (pts[j] - pts[i]))
    return np.array(out) if len(out) >= 3 else None


def draw_objects(img: NDArray[np.uint8], label: NDArray[np.uint8] | None, objects: ArrayLike,
                 pose: NDArray, cam: Camera, renderer: Renderer, fog: bool = True,
                 signal_green: bool | ArrayLike = False) -> ObjectLabels:
    """Draw ``objects`` (K, 7) into ``img`` (in place) seen from the robot at world ``pose`` (x, y, phi),
    set their pixels in ``label`` (if given) to ``LABEL_OBJECT``, and return their labels and boxes.

    ``signal_green``: lamp state of signal objects (a bool for all, or one per row); red when False.
    ``renderer`` supplies the scene (road surface for the drivable area) and the RenderConfig.
    """
    from lanenav_gym.camera.render import KIND_ROAD, _project_runs

    obj = check_objects(objects)
    K = obj.shape[0]
    cfg = renderer.config
    h, w = cam.height, cam.width
    green = np.broadcast_to(np.asarray(signal_green, dtype=bool), (K,)) if K else np.zeros(0, bool)
    inst = np.zeros((h, w), np.uint8)
    c, s = math.cos(pose[2]), math.sin(pose[2])
    # camera position in the world frame (for culling and depth order)
    cam_w = np.array([pose[0] + c * cam.t[0] - s * cam.t[1], pose[1] + s * cam.t[0] + c * cam.t[1], cam.t[2]])
    dist = np.hypot(obj[:, OBJ_X] - cam_w[0], obj[:, OBJ_Y] - cam_w[1]) if K else np.zeros(0)
    # world -> camera: p_cam = R^T (T_v<-w p_w - t)
    Rwv = np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])
    M = cam.R.T @ Rwv
    off = -cam.R.T @ (Rwv @ np.array([pose[0], pose[1], 0.0]) + cam.t)
    near = cfg.near_plane
    reach = cfg.view_range + 2.0
    for k in np.argsort(-dist, kind="stable"):
        if dist[k] > reach:
            continue
        row = obj[k]
        oc = OBJECT_CLASSES[int(row[OBJ_CLASS])]
        lamp = ("green" if green[k] else "red") if oc.shape == "signal" else ""
        verts, nv, normals, colours, emissive = _template(oc.shape, oc.colour_rgb, lamp)
        cy_, sy_ = math.cos(row[OBJ_YAW]), math.sin(row[OBJ_YAW])
        scale = np.array([row[OBJ_L], row[OBJ_W], row[OBJ_H]])
        Ro = np.array([[cy_, -sy_, 0.0], [sy_, cy_, 0.0], [0.0, 0.0, 1.0]])
        pos = np.array([row[OBJ_X], row[OBJ_Y], 0.0])
        # normals transform with the inverse transpose of the scale
        nw = (normals / scale) @ Ro.T
        nw /= np.linalg.norm(nw, axis=1, keepdims=True)
        pw = (verts * scale) @ Ro.T + pos                                    # (F, V, 3) world
        cen = pw.sum(axis=1) / nv[:, None] - pw[:, -1] * ((verts.shape[1] - nv) / nv)[:, None]
        front = np.einsum("ij,ij->i", nw, cam_w - cen) > 1e-9                # back-face culling
        if not front.any():
            continue
        fi = np.flatnonzero(front)
        pc = pw[fi] @ M.T + off                                              # (F', V, 3) camera frame
        z = pc[..., 2]
        depth = z.mean(axis=1)
        shade = _AMBIENT + (1.0 - _AMBIENT) * np.clip(nw[fi] @ _SUN, 0.0, 1.0)
        col = np.where(emissive[fi, None], colours[fi], colours[fi] * shade[:, None])
        if fog:
            fw = _fog_weight(cfg, float(dist[k]))
            col = (1.0 - fw) * col + fw * np.asarray(cfg.fog, float)
        col = np.clip(col, 0, 255)
        with np.errstate(divide="ignore", invalid="ignore"):
            uvw = pc @ cam.K.T
            uv = uvw[..., :2] / uvw[..., 2:3]
        fp_all = np.round(np.clip(uv, -1e5, 1e5) * _SCALE).astype(np.int32)
        zmin = z.min(axis=1)
        for j in np.argsort(-depth, kind="stable"):
            n = int(nv[fi[j]])
            if zmin[j] >= near:
                fp = fp_all[j, :n]
            else:
                q = _clip_near(pc[j, :n], z[j, :n], near)
                if q is None:
                    continue
                uvw = q @ cam.K.T
                fp = np.round(np.clip(uvw[:, :2] / uvw[:, 2:3], -1e5, 1e5) * _SCALE).astype(np.int32)
            cj = col[j]
            cv2.fillPoly(img, [fp], (float(cj[0]), float(cj[1]), float(cj[2])), cv2.LINE_AA, _SHIFT)
            cv2.fillPoly(inst, [fp], int(k) + 1, cv2.LINE_8, _SHIFT)
    cls_lut = np.zeros(256, np.uint8)
    if K:
        cls_lut[1:K + 1] = obj[:, OBJ_CLASS].astype(np.uint8) + 1
    classes = cls_lut[inst]
    covered = inst > 0
    if label is not None:
        label[covered] = LABEL_OBJECT
    # drivable area: the road surface ribbons of the scene, projected like the markings
    scene = renderer.scene
    rib, a, b = scene.visible_runs(pose, cfg.view_range)
    keep = scene.ribbon_kind[rib] == KIND_ROAD if rib.size else np.zeros(0, bool)
    polys, _ = _project_runs(scene, (rib[keep], a[keep], b[keep]), pose, cam, near)
    drv = np.zeros((h, w), np.uint8)
    if polys:
        cv2.fillPoly(drv, polys, 1, cv2.LINE_8, _SHIFT)
    drivable = (drv > 0) & ~covered & (renderer._cache(cam).ignore == 0)
    # boxes of the visible pixels
    boxes, bcls, brow, bpix, brng = [], [], [], [], []
    if covered.any():
        ys, xs = np.nonzero(covered)
        ids = inst[ys, xs].astype(np.int64) - 1
        order = np.argsort(ids, kind="stable")
        ids, ys, xs = ids[order], ys[order], xs[order]
        uniq, start, count = np.unique(ids, return_index=True, return_counts=True)
        for r, st, n in zip(uniq, start, count):
            yy, xx = ys[st:st + n], xs[st:st + n]
            boxes.append((xx.min(), yy.min(), xx.max() + 1, yy.max() + 1))
            bcls.append(int(obj[r, OBJ_CLASS]))
            brow.append(int(r))
            bpix.append(int(n))
            brng.append(float(dist[r]))
    return ObjectLabels(instance=inst, classes=classes, drivable=drivable,
                        boxes=np.asarray(boxes, float).reshape(-1, 4), box_class=np.asarray(bcls, np.int64),
                        box_row=np.asarray(brow, np.int64), box_pixels=np.asarray(bpix, np.int64),
                        box_range=np.asarray(brng, float))
