"""Top-down view of the course with the robot, its trace, the target points and the world objects
(OpenCV, no window)."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray


class TopDownRenderer:
    """Draws a track once into a background image; frames add the robot, trace and targets.

    Args:
        track: the Track to draw.
        size_px: output (width, height) [px] of the full-course view.
        margin_m: border around the course [m].
    """

    def __init__(self, track, size_px: tuple[int, int] = (640, 640), margin_m: float = 8.0) -> None:
        import cv2

        self.cv2 = cv2
        self.track = track
        w, h = size_px
        xy = np.asarray(track.xy)
        lo = xy.min(axis=0) - margin_m
        hi = xy.max(axis=0) + margin_m
        self.scale = min(w / (hi[0] - lo[0]), h / (hi[1] - lo[1]))  # px per metre
        self.lo = lo
        self.size = (w, h)
        img = np.full((h, w, 3), (60, 110, 60), dtype=np.uint8)  # grass
        rl, rr = np.asarray(track.road_left), np.asarray(track.road_right)
        mid_x, mid_y, _ = track.pose_at(np.asarray(track.s), 0.5 * (rl - rr))
        width_px = max(1, int(round(self.scale * float(np.median(rl + rr)))))
        cv2.polylines(img, [self._px(np.stack([mid_x, mid_y], axis=1))], True, (90, 90, 90), width_px)
        half = 0.5 * float(track.lane_width)
        for off in (half, -half):
            cv2.polylines(img, [self._px(track.polyline(off))], True, (235, 235, 235), 1, cv2.LINE_AA)
        cv2.polylines(img, [self._px(track.xy)], True, (120, 120, 200), 1, cv2.LINE_AA)
        self.background = img

    def ground_mask(self, camera, shape: tuple[int, ...]) -> NDArray[np.bool_]:
        """(H, W) bool, cached: pixels of ``camera`` whose ray hits the ground below the horizon within the
        lane pipeline's region of interest (forward distance <= ``PipelineConfig().roi_x[1]``, 20 m); the
        overlay tints only these, never the sky or the haze at the horizon."""
        key = (id(camera), tuple(shape[:2]))
        cached = getattr(self, "_ground", None)
        if cached is None or cached[0] != key:
            from lanenav_gym.perception.pipeline import PipelineConfig

            x = np.asarray(camera.ground_distance_map())
            g = np.isfinite(x) & (x <= PipelineConfig().roi_x[1])
            if g.shape != tuple(shape[:2]):
                raise ValueError(f"segmentation mask shape {tuple(shape[:2])} differs from the camera's "
                                 f"{g.shape}")
            self._ground = cached = (key, g)
        return cached[1]

    def _px(self, xy: NDArray) -> NDArray[np.int32]:
        """World xy (M, 2) [m] to integer pixel coordinates (y up)."""
        xy = np.asarray(xy, dtype=float)
        u = (xy[:, 0] - self.lo[0]) * self.scale
        v = self.size[1] - (xy[:, 1] - self.lo[1]) * self.scale
        return np.stack([u, v], axis=1).round().astype(np.int32).reshape(-1, 1, 2)

    def draw_objects(self, img: NDArray[np.uint8], objects: NDArray, signal_red: bool | None = None) -> None:
        """World objects (K, 7) state rows (``lanenav_gym.world.objects``) into ``img``: footprints in the
        class colour (cones and people as discs, at least 2 px), signals as a red or green disc."""
        from lanenav_gym.world.objects import OBJECT_CLASSES

        cv2 = self.cv2
        for o in np.asarray(objects):
            cls = OBJECT_CLASSES[int(o[6])]
            centre = tuple(int(q) for q in self._px(o[None, :2]).reshape(2))
            if cls.shape == "signal":
                colour = (230, 30, 30) if signal_red else (40, 200, 60)
                cv2.circle(img, centre, max(3, int(round(0.5 * self.scale))), colour, -1, cv2.LINE_AA)
                continue
            if cls.shape in ("cone", "person"):
                r = max(2, int(round(0.5 * max(o[3], o[4]) * self.scale)))
                cv2.circle(img, centre, r, cls.colour_rgb, -1, cv2.LINE_AA)
                continue
            a, b = 0.5 * o[3], 0.5 * o[4]
            c, s = np.cos(o[2]), np.sin(o[2])
            corners = np.array([[a, b], [-a, b], [-a, -b], [a, -b]]) @ np.array([[c, s], [-s, c]]) + o[:2]
            cv2.fillPoly(img, [self._px(corners)], cls.colour_rgb, cv2.LINE_AA)

    def frame(self, pose: NDArray, trace: NDArray | None, targets_world: NDArray | None,
              objects: NDArray | None = None, signal_red: bool | None = None) -> NDArray[np.uint8]:
        """RGB frame (H, W, 3) uint8 for one robot pose (x, y, phi), with world objects (K, 7) if given."""
        cv2 = self.cv2
        img = self.background.copy()
        if objects is not None and len(objects):
            self.draw_objects(img, objects, signal_red)
        if trace is not None and len(trace) > 1:
            cv2.polylines(img, [self._px(trace)], False, (255, 200, 0), 1, cv2.LINE_AA)
        if targets_world is not None:
            for p, c in zip(self._px(targets_world).reshape(-1, 2), ((255, 60, 60), (255, 140, 0), (255, 220, 0))):
                cv2.circle(img, tuple(int(q) for q in p), 3, c, -1, cv2.LINE_AA)
        x, y, phi = pose[:3]
        body = np.array([[0.6, 0.0], [-0.4, 0.35], [-0.4, -0.35]])
        c, s = np.cos(phi), np.sin(phi)
        pts = body @ np.array([[c, s], [-s, c]]) + (x, y)
        cv2.fillPoly(img, [self._px(pts)], (220, 30, 30), cv2.LINE_AA)
        return img


def render_frame(renderer: TopDownRenderer, sim, i: int, trace: NDArray | None) -> NDArray[np.uint8]:
    """Frame of robot ``i`` of a BatchSim, with its target points transformed to the world frame."""
    pose = sim.pose[i]
    c, s = np.cos(pose[2]), np.sin(pose[2])
    tg = sim.targets[i]
    world = np.stack([pose[0] + c * tg[:, 0] - s * tg[:, 1], pose[1] + s * tg[:, 0] + c * tg[:, 1]], axis=1)
    if sim.world is not None:
        from lanenav_gym.world.sim import SC_RED

        top = renderer.frame(pose, trace, world, sim.world.objects[i], bool(sim.world.scene[i, SC_RED] > 0.5))
    else:
        top = renderer.frame(pose, trace, world)
    if sim.images is None:
        return top
    import cv2

    from lanenav_gym.perception.vision import draw_overlay

    view = sim.images[i]
    ex = sim.last.extras if sim.last is not None else None
    if ex and len(ex.get("masks", ())) == sim.num:
        mask = ex["masks"][i]
        if mask is not None:
            mask = mask & renderer.ground_mask(ex["camera"], mask.shape)  # never tint the sky
        view = draw_overlay(view, mask, ex["lanes"][i], ex["camera"])
    h = top.shape[0]
    view = cv2.resize(view, (int(round(view.shape[1] * h / view.shape[0])), h), interpolation=cv2.INTER_LINEAR)
    return np.concatenate([view, top], axis=1)
