"""Pinhole camera rigidly mounted on the robot, and the exact ground-plane homography.

Frames:
* vehicle (robot) frame: origin at the robot centre on the ground, x forward, y left, z up [m];
* camera frame (OpenCV): x right, y down, z along the optical axis [m];
* image: pixel (u, v), u to the right, v down, pixel centres at integer coordinates.

``p_veh = R @ p_cam + t`` with ``t`` the optical centre in the vehicle frame. The ground plane is z = 0 of
the vehicle frame (flat-ground assumption), so ``s (u, v, 1)^T = H (x, y, 1)^T`` with
``H = K [r1 r2 -R^T t]`` (``r_i`` the columns of ``R^T``). Only numpy is used here.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from lanenav_gym.errors import ConfigError
from lanenav_gym.spec import param, validate

# Public ZED X intrinsics at SVGA (960 x 600), left camera, rectified.
ZEDX_SVGA = {"width": 960, "height": 600, "fx": 377.374, "fy": 377.374, "cx": 495.006, "cy": 301.719}

# Camera axes expressed in the vehicle frame for a level camera looking forward (columns: x_c, y_c, z_c).
_R0 = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


def _finite(name: str, value: float) -> None:
    if not isinstance(value, (int, float, np.floating, np.integer)) or not math.isfinite(float(value)):
        raise ConfigError(f"CameraConfig.{name} must be a finite number, got {value!r}")


@dataclass(frozen=True)
class CameraConfig:
    """Intrinsics (given at a base resolution and scaled to ``width x height``) and mount.

    Attributes:
        width, height: render resolution [px] (default 320 x 200, the ZED X SVGA aspect 16:10).
        base_width, base_height: resolution at which ``fx, fy, cx, cy`` are given [px].
        fx, fy, cx, cy: intrinsics at the base resolution [px] (default: ZED X SVGA).
        mount_x, mount_y: optical centre ahead of / left of the robot centre [m].
        mount_height: optical centre above the ground [m] (> 0).
        pitch: downward tilt of the optical axis [rad] (positive looks down), |pitch| < 0.6.
        roll: rotation about the forward axis [rad] (positive lifts the left side), |roll| < 0.5.
        yaw: rotation about the vertical axis [rad] (positive looks left), |yaw| < 0.5.
    """

    width: int = param(320, kind="int", lo=8, hi=4096, unit="px")
    height: int = param(200, kind="int", lo=8, hi=4096, unit="px")
    base_width: int = param(ZEDX_SVGA["width"], kind="int", lo=8, hi=8192, unit="px")
    base_height: int = param(ZEDX_SVGA["height"], kind="int", lo=8, hi=8192, unit="px")
    fx: float = param(ZEDX_SVGA["fx"], kind="float", lo=0.0, hi=100000.0, unit="px", lo_open=True)
    fy: float = param(ZEDX_SVGA["fy"], kind="float", lo=0.0, hi=100000.0, unit="px", lo_open=True)
    cx: float = param(ZEDX_SVGA["cx"], kind="float", lo=-100000.0, hi=100000.0, unit="px")
    cy: float = param(ZEDX_SVGA["cy"], kind="float", lo=-100000.0, hi=100000.0, unit="px")
    mount_x: float = param(0.055, kind="float", lo=-5.0, hi=5.0, unit="m")
    mount_y: float = param(0.0, kind="float", lo=-5.0, hi=5.0, unit="m")
    mount_height: float = param(0.54, kind="float", lo=0.05, hi=5.0, unit="m")
    pitch: float = param(0.0, kind="float", lo=-0.6, hi=0.6, unit="rad")
    roll: float = param(0.0, kind="float", lo=-0.5, hi=0.5, unit="rad")
    yaw: float = param(0.0, kind="float", lo=-0.5, hi=0.5, unit="rad")

    def __post_init__(self) -> None:
        validate(self)
        for name in ("width", "height", "base_width", "base_height"):
            v = getattr(self, name)
            if not isinstance(v, (int, np.integer)) or isinstance(v, bool) or not 8 <= int(v) <= 8192:
                raise ConfigError(f"CameraConfig.{name} must be an integer in [8, 8192] px, got {v!r}")
        for name in ("fx", "fy", "cx", "cy", "mount_x", "mount_y", "mount_height", "pitch", "roll", "yaw"):
            _finite(name, getattr(self, name))
        if self.fx <= 0 or self.fy <= 0:
            raise ConfigError(f"CameraConfig.fx/fy must be > 0 px, got fx={self.fx!r}, fy={self.fy!r}")
        if not 0.05 <= self.mount_height <= 5.0:
            raise ConfigError(f"CameraConfig.mount_height must be in [0.05, 5] m, got {self.mount_height!r}")
        for name, lim in (("pitch", 0.6), ("roll", 0.5), ("yaw", 0.5)):
            if abs(getattr(self, name)) >= lim:
                raise ConfigError(f"CameraConfig.{name} must satisfy |{name}| < {lim} rad, "
                                  f"got {getattr(self, name)!r}")

    def replace(self, **changes) -> CameraConfig:
        """A copy with some fields changed (validated)."""
        return dataclasses.replace(self, **changes)


@dataclass(frozen=True)
class CameraRandomisation:
    """Uniform perturbation half-ranges for domain randomisation of the camera.

    Attributes:
        height_m: mount height +- [m]; pitch_rad, roll_rad, yaw_rad: angles +- [rad];
        focal_rel: relative focal-length change +- (fx and fy together);
        principal_px: principal-point shift +- [px at the render resolution].
    """

    height_m: float = param(0.05, kind="float", lo=0.0, hi=1.0, unit="m")
    pitch_rad: float = param(math.radians(2.0), kind="float", lo=0.0, hi=0.3, unit="rad")
    roll_rad: float = param(math.radians(1.0), kind="float", lo=0.0, hi=0.3, unit="rad")
    yaw_rad: float = param(math.radians(1.0), kind="float", lo=0.0, hi=0.3, unit="rad")
    focal_rel: float = param(0.05, kind="float", lo=0.0, hi=0.5)
    principal_px: float = param(3.0, kind="float", lo=0.0, hi=500.0, unit="px")

    def __post_init__(self) -> None:
        validate(self)
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
                raise ConfigError(f"CameraRandomisation.{f.name} must be a finite number >= 0, got {v!r}")
        if self.focal_rel >= 0.5 or self.pitch_rad >= 0.3 or self.roll_rad >= 0.3 or self.yaw_rad >= 0.3:
            raise ConfigError("CameraRandomisation: focal_rel must be < 0.5 and angles < 0.3 rad, got "
                              f"{self!r}")

    def sample(self, cfg: CameraConfig, rng: np.random.Generator) -> CameraConfig:
        """A randomly perturbed copy of ``cfg``."""
        u = rng.uniform(-1.0, 1.0, size=7)
        scale_px = cfg.base_width / cfg.width
        f = 1.0 + self.focal_rel * u[4]
        return cfg.replace(
            mount_height=cfg.mount_height + self.height_m * u[0],
            pitch=cfg.pitch + self.pitch_rad * u[1],
            roll=cfg.roll + self.roll_rad * u[2],
            yaw=cfg.yaw + self.yaw_rad * u[3],
            fx=cfg.fx * f, fy=cfg.fy * f,
            cx=cfg.cx + self.principal_px * scale_px * u[5],
            cy=cfg.cy + self.principal_px * scale_px * u[6],
        )


def rotation_cam_to_vehicle(pitch: float, roll: float, yaw: float) -> NDArray[np.float64]:
    """R with ``p_veh = R p_cam``: yaw about z, then pitch (down positive) about y, then roll about x."""
    cy_, sy_ = math.cos(yaw), math.sin(yaw)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cr, sr = math.cos(roll), math.sin(roll)
    rz = np.array([[cy_, -sy_, 0.0], [sy_, cy_, 0.0], [0.0, 0.0, 1.0]])
    ry = np.array([[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]])
    rx = np.array([[1.0, 0.0, 0.0], [0.0, cr, -sr], [0.0, sr, cr]])
    return rz @ ry @ rx @ _R0


class Camera:
    """A calibrated pinhole camera on the robot (immutable; build a new one to change it).

    Attributes:
        config: the CameraConfig it was built from.
        width, height: image size [px].
        K: (3, 3) intrinsics at the image resolution (pixel-centre convention ``c' = s (c + 1/2) - 1/2``).
        R: (3, 3) rotation camera -> vehicle; t: (3,) optical centre in the vehicle frame [m].
        H_img_from_ground: (3, 3) homography ground (x, y, 1) [m] -> image (u, v, 1) [px].
        H_ground_from_img: its inverse.
    """

    def __init__(self, config: CameraConfig | None = None, K: NDArray | None = None) -> None:
        cfg = config if config is not None else CameraConfig()
        self.config = cfg
        self.width = int(cfg.width)
        self.height = int(cfg.height)
        if K is None:
            sx = cfg.width / cfg.base_width
            sy = cfg.height / cfg.base_height
            K = np.array([[cfg.fx * sx, 0.0, (cfg.cx + 0.5) * sx - 0.5],
                          [0.0, cfg.fy * sy, (cfg.cy + 0.5) * sy - 0.5],
                          [0.0, 0.0, 1.0]])
        self.K = np.asarray(K, dtype=float)
        self.K_inv = np.linalg.inv(self.K)
        self.R = rotation_cam_to_vehicle(cfg.pitch, cfg.roll, cfg.yaw)
        self.t = np.array([cfg.mount_x, cfg.mount_y, cfg.mount_height])
        rt = self.R.T
        self.H_img_from_ground = self.K @ np.column_stack((rt[:, 0], rt[:, 1], -rt @ self.t))
        self.H_ground_from_img = np.linalg.inv(self.H_img_from_ground)

    # ----------------------------------------------------------------------------------------- geometry
    @property
    def fx(self) -> float:
        return float(self.K[0, 0])

    @property
    def hfov(self) -> float:
        """Horizontal field of view [rad]."""
        k = self.K
        return math.atan((k[0, 2] + 0.5) / k[0, 0]) + math.atan((self.width - 0.5 - k[0, 2]) / k[0, 0])

    def project(self, points_veh: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Vehicle-frame points (N, 3) [m] -> pixels (N, 2) and depth z_cam (N,) [m] (valid iff > 0)."""
        p = np.asarray(points_veh, dtype=float).reshape(-1, 3)
        pc = (p - self.t) @ self.R  # = R^T (p - t), row-wise
        z = pc[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            uvw = pc @ self.K.T
            uv = uvw[:, :2] / uvw[:, 2:3]
        return uv, z

    def ground_to_image(self, xy: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
        """Ground points (N, 2) in the vehicle frame [m] -> pixels (N, 2), in front of the camera (N,)."""
        p = np.asarray(xy, dtype=float).reshape(-1, 2)
        h = self.H_img_from_ground
        w = h[2, 0] * p[:, 0] + h[2, 1] * p[:, 1] + h[2, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            u = (h[0, 0] * p[:, 0] + h[0, 1] * p[:, 1] + h[0, 2]) / w
            v = (h[1, 0] * p[:, 0] + h[1, 1] * p[:, 1] + h[1, 2]) / w
        return np.stack((u, v), axis=1), w > 0

    def image_to_ground(self, uv: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
        """Pixels (N, 2) -> ground points (N, 2) in the vehicle frame [m], valid iff the ray hits the ground
        in front of the camera (below the horizon)."""
        q = np.asarray(uv, dtype=float).reshape(-1, 2)
        g = self.H_ground_from_img
        w = g[2, 0] * q[:, 0] + g[2, 1] * q[:, 1] + g[2, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            x = (g[0, 0] * q[:, 0] + g[0, 1] * q[:, 1] + g[0, 2]) / w
            y = (g[1, 0] * q[:, 0] + g[1, 1] * q[:, 1] + g[1, 2]) / w
        # the ray direction's vertical component must point down (elementwise: no BLAS threads)
        m = self.R[2] @ self.K_inv
        valid = (m[0] * q[:, 0] + m[1] * q[:, 1] + m[2]) < -1e-12
        return np.stack((x, y), axis=1), valid

    def pixel_rays(self) -> NDArray[np.float64]:
        """(H, W, 3) unit-free ray directions of every pixel centre in the vehicle frame."""
        u, v = np.meshgrid(np.arange(self.width, dtype=float), np.arange(self.height, dtype=float))
        q = np.stack((u, v, np.ones_like(u)), axis=-1)
        return q @ self.K_inv.T @ self.R.T

    def ground_distance_map(self) -> NDArray[np.float64]:
        """(H, W) forward ground distance x [m] of every pixel's ray hit (inf at and above the horizon)."""
        d = self.pixel_rays()
        with np.errstate(divide="ignore", invalid="ignore"):
            lam = -self.t[2] / d[..., 2]
        x = self.t[0] + lam * d[..., 0]
        return np.where(d[..., 2] < -1e-12, x, np.inf)

    def horizon_line(self) -> NDArray[np.float64]:
        """The horizon as a homogeneous image line l (3,): pixels with l . (u, v, 1) = 0."""
        return self.K_inv.T @ self.R.T @ np.array([0.0, 0.0, 1.0])

    def letterboxed(self, scale: float, pad_x: float, pad_y: float, width: int, height: int) -> Camera:
        """The camera seen through a letterbox ``u' = scale u + pad_x`` (pixel-centre convention)."""
        a = np.array([[scale, 0.0, pad_x + 0.5 * scale - 0.5], [0.0, scale, pad_y + 0.5 * scale - 0.5],
                      [0.0, 0.0, 1.0]])
        cam = Camera.__new__(Camera)
        cam.__init__(self.config.replace(width=int(width), height=int(height)), K=a @ self.K)
        return cam

    def __repr__(self) -> str:
        c = self.config
        return (f"Camera({self.width}x{self.height}, f={self.K[0, 0]:.2f}px, h={c.mount_height:.3f}m, "
                f"pitch={c.pitch:.4f}, roll={c.roll:.4f})")
