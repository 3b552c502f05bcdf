"""Shared builder: a single driving lane on a smooth closed centre line (TUM circuits, user files, random)."""

from __future__ import annotations

import math
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from lanenav_gym.errors import ConfigError
from lanenav_gym.track.core import Track
from lanenav_gym.track.geometry import Resampled, resample_closed_spline
from lanenav_gym.track.markings import LineMarking, Markings

__all__ = ["lane_markings", "lane_track", "circular_smooth", "check_lane_options"]

DASH_ON, DASH_OFF = 5.0, 4.0


def check_lane_options(owner: str, lane_width: float, line_width: float, centre_line: str, ds: float) -> None:
    """Raise ConfigError for out-of-range common lane options (owner names the track kind)."""
    check_option(owner, "lane_width", lane_width, 2.0, 6.0, "m")
    check_option(owner, "line_width", line_width, 0.05, 0.5, "m")
    if centre_line not in ("solid", "dashed"):
        raise ConfigError(f"{owner} centre_line must be 'solid' or 'dashed', got {centre_line!r}")
    check_option(owner, "ds", ds, 0.01, 1.0, "m")


def check_option(owner: str, name: str, value: object, lo: float | None, hi: float | None, unit: str = "",
                 *, kind: str = "float", lo_open: bool = False, optional: bool = False) -> float | int | None:
    """One track-loader option checked by the declared-spec rule (a bool or string is not a number):
    returns the plain number; ConfigError ``<owner> <name> must be ..., got ...`` otherwise."""
    from lanenav_gym.spec import Spec, check_value

    spec = Spec(kind=kind, lo=lo, hi=hi, unit=unit, lo_open=lo_open, optional=optional)
    return check_value(f"{owner} {name}".strip(), value, spec)


def lane_markings(lane_width: float, line_width: float = 0.15,
                  centre_line: Literal["solid", "dashed"] = "solid") -> Markings:
    """Two lane lines at +-lane_width/2 all round; the right one (the road's centre line in left-hand
    traffic) optionally dashed 5 m on / 4 m off."""
    h = 0.5 * lane_width
    left = LineMarking(h, line_width, 0.0, 0.0, "solid")
    if centre_line == "dashed":
        right = LineMarking(-h, line_width, 0.0, 0.0, "dashed", DASH_ON, DASH_OFF)
    else:
        right = LineMarking(-h, line_width, 0.0, 0.0, "solid")
    return Markings((left, right))


def circular_smooth(points: NDArray[np.float64], sigma_m: float) -> NDArray[np.float64]:
    """Gaussian smoothing of a closed point sequence, sigma [m] converted to points by the mean spacing."""
    p = np.asarray(points, dtype=np.float64)
    if sigma_m <= 0:
        return p
    n = len(p)
    spacing = float(np.hypot(*(np.roll(p, -1, axis=0) - p).T).mean())
    sig = sigma_m / spacing
    if sig < 0.05:
        return p
    r = min(int(math.ceil(4 * sig)), (n - 1) // 2)
    k = np.arange(-r, r + 1)
    w = np.exp(-0.5 * (k / sig) ** 2)
    w /= w.sum()
    idx = (np.arange(n)[:, None] + k[None, :]) % n
    return np.einsum("nk,nkc->nc", np.broadcast_to(w, (n, len(k))), p[idx])


def lane_track(name: str, res: Resampled, *, lane_width: float, line_width: float,
               centre_line: Literal["solid", "dashed"], road_left: ArrayLike, road_right: ArrayLike,
               boundaries: tuple[ArrayLike, ArrayLike] | None = None, source: str = "") -> Track:
    """A Track whose reference is the resampled centre line, with lane lines at +-lane_width/2."""
    return Track(name, res.xy, res.heading, res.curvature, length=res.length, lane_width=lane_width,
                 road_left=road_left, road_right=road_right,
                 markings=lane_markings(lane_width, line_width, centre_line), boundaries=boundaries,
                 start_s=0.0, source=source)


def resample(points: NDArray[np.float64], ds: float, smoothing_m: float) -> Resampled:
    """Light circular Gaussian smoothing, then a periodic interpolating cubic spline resampled every ds."""
    return resample_closed_spline(circular_smooth(points, smoothing_m), ds, 0.0)
