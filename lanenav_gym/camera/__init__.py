"""Forward camera of the robot: pinhole model + ground homography (numpy only) and the renderer (cv2).

``Camera``, ``CameraConfig`` and ``CameraRandomisation`` import only numpy; the renderer classes
(``Renderer``, ``RenderConfig``, ``Effects``, ``Frame``, ``TrackScene``) are loaded lazily on first access
because they need OpenCV. ``bench()`` prints renderer frame rates.
"""

from __future__ import annotations

from typing import Any

from lanenav_gym.camera.model import ZEDX_SVGA, Camera, CameraConfig, CameraRandomisation

__all__ = ["Camera", "CameraConfig", "CameraRandomisation", "ZEDX_SVGA", "Renderer", "RenderConfig", "Effects",
           "Frame", "TrackScene", "bench"]

_LAZY = {"Renderer", "RenderConfig", "Effects", "Frame", "TrackScene"}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        from lanenav_gym.camera import render

        return getattr(render, name)
    raise AttributeError(f"module 'lanenav_gym.camera' has no attribute {name!r}")


def bench(track: str = "ai-formula", frames: int = 300, presets: tuple[str, ...] = ("none", "default", "dr"),
          seed: int = 0, verbose: bool = True) -> dict[str, dict[str, float]]:
    """Renderer throughput on one core (``cv2.setNumThreads(1)``), image + label map at 320 x 200.

    Poses follow the lap (every ~0.9 m, small offsets); per preset it reports ms/frame and frames/s of
    process CPU time (robust to other load on the machine; wall-clock frames/s are also given).
    Returns {preset: {"ms": ..., "fps": ..., "wall_fps": ...}} and prints a table when ``verbose``.
    """
    import time

    import cv2
    import numpy as np

    from lanenav_gym.camera.render import Effects, Renderer
    from lanenav_gym.perception.scenes import track_by_name

    old = cv2.getNumThreads()
    cv2.setNumThreads(1)
    try:
        tr = track_by_name(track)
        t0 = time.perf_counter()
        rd = Renderer(tr, seed=seed)
        build_s = time.perf_counter() - t0
        s = np.linspace(0.0, tr.length, frames, endpoint=False)
        rng = np.random.default_rng(seed)
        e = rng.uniform(-0.5, 0.5, frames)
        x, y, h = tr.pose_at(s, e)
        poses = np.column_stack((x, y, h + rng.uniform(-0.1, 0.1, frames)))
        out: dict[str, dict[str, float]] = {}
        for name in presets:
            fx = Effects.preset(name)
            r = np.random.default_rng(seed)
            for p in poses[:10]:
                rd.render(p, r, fx)
            c0, w0 = time.process_time(), time.perf_counter()
            for p in poses:
                rd.render(p, r, fx)
            cpu = (time.process_time() - c0) / frames
            wall = (time.perf_counter() - w0) / frames
            out[name] = {"ms": 1e3 * cpu, "fps": 1.0 / cpu, "wall_fps": 1.0 / wall}
    finally:
        cv2.setNumThreads(old)
    if verbose:
        cam = rd.camera
        print(f"renderer bench: track {tr.name} ({tr.length:.0f} m), {cam.width}x{cam.height}, "
              f"{frames} frames, scene build {build_s * 1e3:.0f} ms, scene memory {rd.scene.nbytes / 1e6:.2f} MB")
        for name, r in out.items():
            print(f"  {name:8s} {r['ms']:6.3f} ms/frame  {r['fps']:7.0f} frames/s (CPU)  {r['wall_fps']:7.0f} (wall)")
    return out
