"""Geometry of the three target points A, B, C (robot frame: x forward, y left; robot at the origin,
heading 0). All functions are vectorised over arrays of any common shape.

Path estimate (used by pure pursuit, Stanley, Samson, MPC): the circle (or line) through A, B, C.
* signed curvature ``kappa = 2 cross(AB, BC) / (|AB| |BC| |AC|)`` (Menger curvature, left turn > 0),
  clamped to +-KAPPA_MAX;
* tangent heading at A: ``psi_A = phi_AB - asin(kappa |AB| / 2)`` (chord-tangent angle);
* the robot's Frenet errors relative to the nearest point of that circle: with ``(u, w)`` the robot
  position in the (tangent, left normal) frame at A,
  ``e_y = (2 w - kappa (u^2 + w^2)) / (1 + sqrt((1 - kappa w)^2 + (kappa u)^2))`` (left of the path > 0;
  the cancellation-free form of ``1/kappa - |p - centre|``, exact for kappa -> 0) and
  ``e_psi = wrap(0 - psi_A - atan2(kappa u, 1 - kappa w))`` (robot heading minus path heading).
This is exact for points on a straight line or a circle, needs no distinct x coordinates (unlike the
quadratic fit y = c0 + c1 x + c2 x^2, which is only approximate on a circle: e_y ~ -c0, e_psi ~ -atan(c1),
kappa ~ 2 c2/(1 + c1^2)^1.5), and degrades gracefully (collinear points -> a line; coincident points -> the
chord direction or heading 0).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

KAPPA_MAX = 100.0  # [1/m] clamp of the estimated curvature (a 1 cm radius)
_TINY = 1e-12


def wrap(a: NDArray[np.float64] | float) -> NDArray[np.float64]:
    """Wrap angles to [-pi, pi)."""
    return (np.asarray(a) + np.pi) % (2.0 * np.pi) - np.pi


def tiny_guard(x: NDArray[np.float64], tiny: float = _TINY) -> NDArray[np.float64]:
    """``x`` with magnitudes below ``tiny`` replaced by ``+-tiny`` (sign kept, 0 -> +tiny)."""
    x = np.asarray(x, dtype=np.float64)
    return np.where(np.abs(x) < tiny, np.where(x < 0, -tiny, tiny), x)


def polar(ax: NDArray, ay: NDArray) -> tuple[NDArray, NDArray]:
    """(rho [m], alpha [rad]) of target A: distance and bearing (= theta - phi with phi = 0)."""
    return np.hypot(ax, ay), np.arctan2(ay, ax)


def chord_heading(px: NDArray, py: NDArray, qx: NDArray, qy: NDArray) -> NDArray:
    """Heading of the chord p -> q [rad] (atan2; 0 for coincident points)."""
    return np.arctan2(qy - py, qx - px)


def omega_t_physical(ax, ay, bx, by, cx, cy, v_t) -> NDArray:
    """Unit-consistent target turn rate [rad/s]: ``v_t wrap(phi_BC - phi_AB) / ((|AB| + |BC|)/2)``."""
    d_phi = wrap(chord_heading(bx, by, cx, cy) - chord_heading(ax, ay, bx, by))
    half = 0.5 * (np.hypot(bx - ax, by - ay) + np.hypot(cx - bx, cy - by))
    return v_t * d_phi / np.maximum(half, _TINY)


def omega_t_printed(ax, ay, bx, by, cx, cy, dt) -> NDArray:
    """Thesis eq. (3.17-3.19) as printed: ``(arctan(dy_BC/dx_BC) - arctan(dy_AB/dx_AB)) / dt`` [rad/s]
    (arctan of the ratio, not atan2; no wrap; dx guarded by +-1e-12 only against 0/0)."""
    return (printed_heading(bx, by, cx, cy) - printed_heading(ax, ay, bx, by)) / dt


def printed_heading(px, py, qx, qy) -> NDArray:
    """``arctan((q_y - p_y)/(q_x - p_x))`` as printed (range (-pi/2, pi/2))."""
    return np.arctan((qy - py) / tiny_guard(qx - px))


@dataclass(frozen=True)
class PathEstimate:
    """Frenet errors of the robot w.r.t. the circle through A, B, C (arrays)."""

    e_y: NDArray[np.float64]  # [m] robot left of the path > 0
    e_psi: NDArray[np.float64]  # [rad] robot heading - path heading, wrapped
    kappa: NDArray[np.float64]  # [1/m] signed curvature, left turn > 0
    psi_a: NDArray[np.float64]  # [rad] path tangent heading at A (robot frame)


def menger_curvature(ax, ay, bx, by, cx, cy) -> NDArray:
    """Signed curvature of the circle through A, B, C [1/m] (0 if degenerate), clamped to +-KAPPA_MAX."""
    abx, aby = bx - ax, by - ay
    bcx, bcy = cx - bx, cy - by
    cross = abx * bcy - aby * bcx
    den = np.hypot(abx, aby) * np.hypot(bcx, bcy) * np.hypot(cx - ax, cy - ay)
    k = np.where(den > _TINY, 2.0 * cross / np.maximum(den, _TINY), 0.0)
    return np.clip(k, -KAPPA_MAX, KAPPA_MAX)


def path_estimate(ax, ay, bx, by, cx, cy) -> PathEstimate:
    """Estimate e_y, e_psi, kappa from the three points (see module docstring)."""
    ax, ay, bx, by, cx, cy = (np.asarray(z, dtype=np.float64) for z in (ax, ay, bx, by, cx, cy))
    k = menger_curvature(ax, ay, bx, by, cx, cy)
    ab = np.hypot(bx - ax, by - ay)
    # chord direction: AB, or AC if A == B
    phi_ab = np.where(ab > _TINY, chord_heading(ax, ay, bx, by), chord_heading(ax, ay, cx, cy))
    psi_a = phi_ab - np.arcsin(np.clip(0.5 * k * ab, -1.0, 1.0))
    ct, st = np.cos(psi_a), np.sin(psi_a)
    dx, dy = -ax, -ay  # robot (origin) relative to A
    u = dx * ct + dy * st
    w = -dx * st + dy * ct
    r2 = u * u + w * w
    q = (1.0 - k * w) ** 2 + (k * u) ** 2
    e_y = (2.0 * w - k * r2) / (1.0 + np.sqrt(q))
    e_psi = wrap(-psi_a - np.arctan2(k * u, 1.0 - k * w))
    return PathEstimate(e_y=e_y, e_psi=e_psi, kappa=k, psi_a=wrap(psi_a))


def point_on_estimate(est: PathEstimate, ax, ay, s) -> tuple[NDArray, NDArray]:
    """Point at arc length ``s`` [m] from A along the estimated circle (s < 0: backwards), robot frame."""
    k = est.kappa
    s = np.asarray(s, dtype=np.float64)
    # local (tangent, normal) offsets: sin(ks)/k and (1 - cos ks)/k in cancellation-free form
    lt = s * np.sinc(k * s / np.pi)
    ln = 0.5 * k * s * s * np.sinc(k * s / (2.0 * np.pi)) ** 2
    ct, st = np.cos(est.psi_a), np.sin(est.psi_a)
    return ax + lt * ct - ln * st, ay + lt * st + ln * ct
