"""TUM racetrack-database circuits (package data, LGPL-3.0; see data/racetrack-database/PROVENANCE.md).

CSV format ``# x_m,y_m,w_tr_right_m,w_tr_left_m``, a point every ~5 m in driving order, closed implicitly.
The centre line is lightly smoothed (circular Gaussian, sigma ``smoothing_m``) and interpolated with a
periodic cubic spline (continuous heading and curvature), then resampled every ``ds`` m. The driving lane
is centred on it: lane lines at +-lane_width/2, road edges from the track widths (floored at
lane_width/2 + 0.5 m), ``boundaries`` = the real track edges.
"""

from __future__ import annotations

from importlib import resources
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from lanenav_gym.errors import TrackError
from lanenav_gym.track.core import Track
from lanenav_gym.track.lanes import check_lane_options, check_option, lane_track, resample

__all__ = ["builtin_names", "load_builtin", "from_array", "DATA_DIR"]

DATA_DIR = "data/racetrack-database/tracks"
EDGE_MARGIN = 0.5     # [m] minimum road beyond the lane line


def _files() -> dict[str, str]:
    root = resources.files("lanenav_gym").joinpath(DATA_DIR)
    out = {}
    for entry in root.iterdir():
        if entry.name.endswith(".csv"):
            out[entry.name[:-4].lower()] = entry.name
    return dict(sorted(out.items()))


_FILES: dict[str, str] | None = None


def builtin_names() -> list[str]:
    """Canonical (lowercase file stem) names of the packaged circuits, sorted."""
    global _FILES
    if _FILES is None:
        _FILES = _files()
    return list(_FILES)


def from_array(data: NDArray[np.float64], name: str, *, source: str = "", lane_width: float = 3.5,
               line_width: float = 0.15, centre_line: Literal["solid", "dashed"] = "solid",
               smoothing_m: float = 2.5, ds: float = 0.1) -> Track:
    """Build a lane track from TUM rows (n,4): x, y, w_tr_right, w_tr_left [m] (closed implicitly)."""
    check_lane_options(f"track {name!r}:", lane_width, line_width, centre_line, ds)
    check_option(f"track {name!r}:", "smoothing_m", smoothing_m, 0.0, 20.0, "m")
    d = np.asarray(data, dtype=np.float64)
    try:
        res = resample(d[:, :2], ds, float(smoothing_m))
    except Exception as exc:  # FITPACK failures surface as ValueError / RuntimeWarning-turned-errors
        raise TrackError(f"{source or name}: cannot fit a smooth closed curve through the points: {exc}") \
            from exc
    w_right = np.interp(np.arange(len(res.xy)) * (res.length / len(res.xy)), res.point_s, d[:, 2],
                        period=res.length)
    w_left = np.interp(np.arange(len(res.xy)) * (res.length / len(res.xy)), res.point_s, d[:, 3],
                       period=res.length)
    floor = 0.5 * lane_width + EDGE_MARGIN
    normal = np.column_stack([-np.sin(res.heading), np.cos(res.heading)])
    left_edge = res.xy + w_left[:, None] * normal
    right_edge = res.xy - w_right[:, None] * normal
    return lane_track(name, res, lane_width=float(lane_width), line_width=float(line_width),
                      centre_line=centre_line, road_left=np.maximum(w_left, floor),
                      road_right=np.maximum(w_right, floor), boundaries=(left_edge, right_edge),
                      source=source)


def load_builtin(name: str, *, lane_width: float = 3.5, line_width: float = 0.15,
                 centre_line: Literal["solid", "dashed"] = "solid", smoothing_m: float = 2.5,
                 ds: float = 0.1) -> Track:
    """Load a packaged circuit by canonical name (see ``builtin_names``)."""
    builtin_names()
    assert _FILES is not None
    fname = _FILES.get(name)
    if fname is None:
        raise TrackError(f"unknown TUM circuit {name!r}; available: {', '.join(_FILES)}")
    ref = resources.files("lanenav_gym").joinpath(DATA_DIR).joinpath(fname)
    with ref.open("r", encoding="utf-8") as fh:
        data = np.loadtxt(fh, comments="#", delimiter=",", dtype=np.float64)
    return from_array(data, name, source=f"TUM racetrack-database {fname} (LGPL-3.0, (c) OpenStreetMap "
                      "contributors)", lane_width=lane_width, line_width=line_width, centre_line=centre_line,
                      smoothing_m=smoothing_m, ds=ds)
