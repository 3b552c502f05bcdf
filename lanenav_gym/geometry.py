"""Small shared geometry helpers (angles, frames, the thesis's polar errors)."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray


def wrap_angle(a: ArrayLike) -> NDArray[np.float64]:
    """Wrap angles [rad] to [-pi, pi)."""
    return (np.asarray(a, dtype=float) + np.pi) % (2.0 * np.pi) - np.pi


def world_to_robot(points_xy: NDArray, pose: NDArray) -> NDArray[np.float64]:
    """World points (N, K, 2) to the robot frame of poses (N, 3) = (x, y, phi): x forward, y left."""
    c = np.cos(pose[:, 2])[:, None]
    s = np.sin(pose[:, 2])[:, None]
    dx = points_xy[..., 0] - pose[:, 0:1]
    dy = points_xy[..., 1] - pose[:, 1:2]
    return np.stack((c * dx + s * dy, -s * dx + c * dy), axis=-1)


def polar_errors(a_xy: NDArray, b_xy: NDArray) -> tuple[NDArray, NDArray, NDArray, NDArray]:
    """The thesis's polar errors from target points A, B in the robot frame (arrays (..., 2)).

    Returns ``(rho, alpha, beta, phi_t)``: rho = |A| [m]; alpha = theta - phi with theta the bearing of A
    (phi = 0 in the robot frame); phi_t the path heading at the target, taken as the heading of AB
    (thesis ch. 4.3); beta = theta - phi_t, wrapped to [-pi, pi).
    """
    rho = np.hypot(a_xy[..., 0], a_xy[..., 1])
    alpha = np.arctan2(a_xy[..., 1], a_xy[..., 0])
    phi_t = np.arctan2(b_xy[..., 1] - a_xy[..., 1], b_xy[..., 0] - a_xy[..., 0])
    beta = wrap_angle(alpha - phi_t)
    return rho, alpha, beta, phi_t
