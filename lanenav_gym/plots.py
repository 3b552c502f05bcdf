"""Thesis-style figures (matplotlib, Agg): trajectory over the course and v/omega/x/y/phi time series.

Every figure colours a controller the same way (:func:`controller_colour`, one table
:data:`CONTROLLER_COLOURS`), and legends sit outside the axes so they never cover data.
"""

from __future__ import annotations

from pathlib import Path
from typing import Mapping
from zlib import crc32

import numpy as np
from numpy.typing import NDArray


#: one colour per controller, used by every figure (trajectory, time series, bars, comparisons); a
#: proposed / as-printed pair shares a hue (the as-printed variant is the lighter shade)
CONTROLLER_COLOURS: dict[str, str] = {
    "thesis": "#1f77b4",
    "thesis-as-printed": "#7fb8e0",
    "huang2009": "#d62728",
    "huang2009-as-printed": "#f09a9a",
    "pure-pursuit": "#2ca02c",
    "stanley": "#9467bd",
    "samson": "#8c564b",
    "clf-qp": "#e377c2",
    "mpc": "#17becf",
    "ppo": "#ff7f0e",
    "sac": "#bcbd22",
    "td3": "#7f7f7f",
    "tuned": "#08306b",
}
#: colours for labels that name no known controller (picked by a stable hash of the label)
_FALLBACK = ("#393b79", "#637939", "#8c6d31", "#843c39", "#7b4173", "#3182bd", "#e6550d", "#31a354")


def controller_colour(label: str) -> str:
    """The colour of the controller a figure label names: the longest key of :data:`CONTROLLER_COLOURS`
    that starts the label followed by nothing, a space, ':' or '(' (``"thesis v_t=2.0"`` -> thesis,
    ``"ppo:runs/x.zip"`` -> ppo); other labels get a fixed colour from a hash of the label."""
    text = str(label)
    best = ""
    for name in CONTROLLER_COLOURS:
        whole = text.startswith(name) and (len(text) == len(name) or text[len(name)] in " :(,_@")
        if whole and len(name) > len(best):
            best = name
    if best:
        return CONTROLLER_COLOURS[best]
    return _FALLBACK[crc32(text.encode("utf-8")) % len(_FALLBACK)]


def _legend_outside(ax, where: str = "right", **kw) -> None:
    """Legend beside (right) or below (below) the axes, never over the data."""
    handles, labels = ax.get_legend_handles_labels()
    if not handles:
        return
    if where == "below":
        ax.legend(handles, labels, loc="upper center", bbox_to_anchor=(0.5, -0.12), ncol=min(3, len(labels)),
                  fontsize=8, frameon=False, **kw)
    else:
        ax.legend(handles, labels, loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, frameon=False,
                  **kw)


def _save(fig, path: str | Path, dpi: int) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi, bbox_inches="tight")  # "tight" keeps the outside legends in the image
    return path


def _plt():
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


def draw_track(ax, track, lane_lines: bool = True) -> None:
    """Draw the reference line, lane lines and road edges of ``track`` on a matplotlib axis."""
    ax.plot(*_closed(track.xy), color="0.6", lw=0.8, ls="--", label="lane centre (reference)")
    if lane_lines:
        half = 0.5 * float(track.lane_width)
        for off in (half, -half):
            ax.plot(*_closed(track.polyline(off)), color="0.25", lw=0.8)
    rl, rr = np.asarray(track.road_left), np.asarray(track.road_right)
    for off in (rl, -rr):
        x, y, _ = track.pose_at(np.asarray(track.s), off)
        ax.plot(*_closed(np.stack([x, y], 1)), color="0.75", lw=0.6)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")


def _closed(xy: NDArray) -> tuple[NDArray, NDArray]:
    xy = np.asarray(xy)
    return np.append(xy[:, 0], xy[0, 0]), np.append(xy[:, 1], xy[0, 1])


def trajectory_figure(track, traces: Mapping[str, Mapping[str, NDArray]], path: str | Path,
                      title: str = "") -> Path:
    """Trajectories (label -> trace with 'x', 'y') over the course, as in the thesis's Figs. 5.7-5.14."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7, 7))
    draw_track(ax, track)
    for label, tr in traces.items():
        ax.plot(tr["x"], tr["y"], lw=1.2, label=label, color=controller_colour(label))
    if traces:
        first = next(iter(traces.values()))
        if len(first["x"]):
            ax.plot(first["x"][0], first["y"][0], "k^", ms=8, label="start")
    _legend_outside(ax, "below")
    ax.set_title(title)
    path = _save(fig, path, 120)
    plt.close(fig)
    return path


def timeseries_figure(traces: Mapping[str, Mapping[str, NDArray]], path: str | Path, title: str = "",
                      target_speed: float | None = None) -> Path:
    """Five panels v, omega, x, y, phi over time for one or more traces (thesis Figs. 5.7-5.14)."""
    plt = _plt()
    fig, axes = plt.subplots(5, 1, figsize=(8, 10), sharex=True)
    keys = (("v", "v [m/s]"), ("omega", "omega [rad/s]"), ("x", "x [m]"), ("y", "y [m]"), ("phi", "phi [rad]"))
    for label, tr in traces.items():
        for ax, (k, name) in zip(axes, keys):
            ax.plot(tr["t"], tr[k], lw=1.0, label=label, color=controller_colour(label))
            ax.set_ylabel(name)
    if target_speed is not None:
        axes[0].axhline(target_speed, color="k", lw=0.6, ls=":", label="v_t")
    _legend_outside(axes[0], "right")
    axes[-1].set_xlabel("t [s]")
    fig.suptitle(title)
    fig.tight_layout()
    path = _save(fig, path, 110)
    plt.close(fig)
    return path


def bar_figure(rows: list[dict], metric: str, path: str | Path, group: str = "controller",
               by: str = "speed") -> Path:
    """Bar chart of ``metric`` per ``group`` (bars) and ``by`` (clusters)."""
    plt = _plt()
    groups = sorted({r[group] for r in rows}, key=str)
    bys = sorted({r[by] for r in rows}, key=str)
    fig, ax = plt.subplots(figsize=(max(5, 1.2 * len(groups) * len(bys)), 4))
    width = 0.8 / max(len(groups), 1)
    for j, g in enumerate(groups):
        vals = []
        for b in bys:
            v = [r[metric] for r in rows if r[group] == g and r[by] == b and r.get(metric) is not None]
            vals.append(float(np.mean(v)) if v else np.nan)
        colour = controller_colour(str(g)) if group == "controller" else None
        ax.bar(np.arange(len(bys)) + j * width, vals, width, label=str(g), color=colour)
    ax.set_xticks(np.arange(len(bys)) + 0.4 - width / 2, [str(b) for b in bys])
    ax.set_xlabel(by)
    ax.set_ylabel(metric)
    _legend_outside(ax, "right")
    fig.tight_layout()
    path = _save(fig, path, 110)
    plt.close(fig)
    return path
