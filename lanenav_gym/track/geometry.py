"""Plane-curve helpers shared by the track builders: periodic spline resampling, self-intersection tests.

All coordinates are world metres; curves are closed and implicitly closed (the last point connects to
the first; do not repeat it).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

__all__ = ["Resampled", "resample_closed_spline", "find_self_intersection", "min_branch_clearance",
           "polyline_length"]


@dataclass(frozen=True)
class Resampled:
    """A closed curve sampled uniformly in arc length.

    xy (M,2) [m], heading (M,) [rad] unwrapped, curvature (M,) [1/m], length [m], point_s (n,) [m] the
    station of each input point (for interpolating per-point data such as track widths).
    """

    xy: NDArray[np.float64]
    heading: NDArray[np.float64]
    curvature: NDArray[np.float64]
    length: float
    point_s: NDArray[np.float64]


def polyline_length(xy: NDArray[np.float64], closed: bool = True) -> float:
    """Length [m] of a polyline (closed: including the segment back to the first point)."""
    p = np.asarray(xy, dtype=np.float64)
    seg = np.diff(p, axis=0)
    total = float(np.hypot(seg[:, 0], seg[:, 1]).sum())
    if closed:
        total += float(np.hypot(*(p[0] - p[-1])))
    return total


def resample_closed_spline(points: NDArray[np.float64], ds: float, smoothing_m: float = 0.0
                           ) -> Resampled:
    """Fit a periodic cubic smoothing spline through a closed point sequence and resample it every ~``ds`` m.

    Args:
        points: (n,2) [m] closed implicitly (do not repeat the first point), n >= 4.
        ds: target spacing [m]; the actual spacing is ``length / round(length / ds)``.
        smoothing_m: RMS distance [m] the spline may deviate from the points (FITPACK ``s = n*smoothing^2``);
            0 interpolates.

    Raises:
        ValueError if FITPACK cannot fit the points.
    """
    from scipy.interpolate import splev, splprep

    p = np.asarray(points, dtype=np.float64)
    n = len(p)
    closed = np.vstack([p, p[:1]])
    # Parameterise by chord length so that u is close to arc length and the spline is well conditioned.
    chord = np.hypot(*np.diff(closed, axis=0).T)
    u_pts = np.concatenate([[0.0], np.cumsum(chord)])
    u_pts /= u_pts[-1]
    tck, _ = splprep([closed[:, 0], closed[:, 1]], u=u_pts, s=n * smoothing_m ** 2, per=1, k=3, quiet=1)

    # Arc length as a function of u on a dense grid (trapezoid on the speed; ~ds/4 steps).
    approx_len = float(chord.sum())
    n_dense = int(max(8 * n, 4.0 * approx_len / ds)) + 1
    u_d = np.linspace(0.0, 1.0, n_dense)
    dx, dy = splev(u_d, tck, der=1)
    speed = np.hypot(dx, dy)
    arc = np.concatenate([[0.0], np.cumsum(0.5 * (speed[1:] + speed[:-1]) * np.diff(u_d))])
    length = float(arc[-1])
    m = max(4, int(round(length / ds)))
    s_t = np.arange(m) * (length / m)
    u_t = np.interp(s_t, arc, u_d)
    x, y = splev(u_t, tck)
    x1, y1 = splev(u_t, tck, der=1)
    x2, y2 = splev(u_t, tck, der=2)
    heading = np.unwrap(np.arctan2(y1, x1))
    sp2 = x1 * x1 + y1 * y1
    curvature = (x1 * y2 - y1 * x2) / (sp2 * np.sqrt(sp2))
    point_s = np.interp(u_pts[:-1], u_d, arc)
    return Resampled(np.column_stack([x, y]), heading, curvature, length, point_s)


def _cross(ax, ay, bx, by):  # noqa: ANN001, ANN202 - tiny numeric helper
    return ax * by - ay * bx


def find_self_intersection(xy: NDArray[np.float64]) -> tuple[int, int] | None:
    """First pair ``(i, j)``, i < j, of non-adjacent segments of a closed polyline that touch or cross.

    Segment ``i`` runs from point ``i`` to point ``i+1`` (the last one back to point 0). None if simple.
    """
    from scipy.spatial import cKDTree

    p = np.asarray(xy, dtype=np.float64)
    n = len(p)
    if n < 4:
        return None
    a = p
    b = np.roll(p, -1, axis=0)
    seg_len = np.hypot(*(b - a).T)
    mid = 0.5 * (a + b)
    pairs = cKDTree(mid).query_pairs(r=float(seg_len.max()) * (1.0 + 1e-9) + 1e-12, output_type="ndarray")
    if len(pairs) == 0:
        return None
    i, j = np.sort(pairs, axis=1).T
    keep = (j - i > 1) & ~((i == 0) & (j == n - 1))
    i, j = i[keep], j[keep]
    if len(i) == 0:
        return None
    ax, ay = a[i].T
    bx, by = b[i].T
    cx, cy = a[j].T
    dx, dy = b[j].T
    rx, ry = bx - ax, by - ay
    qx, qy = dx - cx, dy - cy
    d1 = _cross(rx, ry, cx - ax, cy - ay)
    d2 = _cross(rx, ry, dx - ax, dy - ay)
    d3 = _cross(qx, qy, ax - cx, ay - cy)
    d4 = _cross(qx, qy, bx - cx, by - cy)
    scale = np.maximum(seg_len[i], seg_len[j]) ** 2 * 1e-12
    proper = (d1 * d2 <= 0) & (d3 * d4 <= 0)
    collinear = (np.abs(d1) <= scale) & (np.abs(d2) <= scale)
    if np.any(collinear):
        # Collinear pairs only intersect when their projections on the common line overlap.
        t_c = ((cx - ax) * rx + (cy - ay) * ry)
        t_d = ((dx - ax) * rx + (dy - ay) * ry)
        r2 = rx * rx + ry * ry
        overlap = (np.maximum(t_c, t_d) >= 0) & (np.minimum(t_c, t_d) <= r2)
        proper = np.where(collinear, overlap, proper)
    hit = np.flatnonzero(proper)
    if len(hit) == 0:
        return None
    order = np.lexsort((j[hit], i[hit]))
    k = hit[order[0]]
    return int(i[k]), int(j[k])


def min_branch_clearance(xy: NDArray[np.float64], length: float, radius_m: float) -> float:
    """Smallest distance [m] between two points of a closed curve that belong to different branches.

    Two samples count as different branches when their cyclic arc separation exceeds
    ``max(3 * radius_m, 1.5 * chord)``. Only chords shorter than ``radius_m`` are examined; returns
    ``inf`` when no such pair exists. ``xy`` must be (roughly) uniformly spaced in arc length.
    """
    from scipy.spatial import cKDTree

    p = np.asarray(xy, dtype=np.float64)
    m = len(p)
    step = length / m
    pairs = cKDTree(p).query_pairs(r=radius_m, output_type="ndarray")
    if len(pairs) == 0:
        return float("inf")
    i, j = pairs.T
    sep = np.abs(i - j) * step
    sep = np.minimum(sep, length - sep)
    chord = np.hypot(*(p[i] - p[j]).T)
    far = sep > np.maximum(3.0 * radius_m, 1.5 * chord)
    return float(chord[far].min()) if np.any(far) else float("inf")
