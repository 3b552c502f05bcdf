"""Thesis-style figures (matplotlib, Agg): trajectory over the course and v/omega/x/y/phi time series."""

from __future__ import annotations

from pathlib import Path
from typing import Mapping

import numpy as np
from numpy.typing import NDArray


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
        ax.plot(tr["x"], tr["y"], lw=1.2, label=label)
    if traces:
        first = next(iter(traces.values()))
        if len(first["x"]):
            ax.plot(first["x"][0], first["y"][0], "k^", ms=8, label="start")
    ax.legend(loc="best", fontsize=8)
    ax.set_title(title)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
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
            ax.plot(tr["t"], tr[k], lw=1.0, label=label)
            ax.set_ylabel(name)
    if target_speed is not None:
        axes[0].axhline(target_speed, color="k", lw=0.6, ls=":", label="v_t")
    axes[0].legend(loc="best", fontsize=8)
    axes[-1].set_xlabel("t [s]")
    fig.suptitle(title)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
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
        ax.bar(np.arange(len(bys)) + j * width, vals, width, label=str(g))
    ax.set_xticks(np.arange(len(bys)) + 0.4 - width / 2, [str(b) for b in bys])
    ax.set_xlabel(by)
    ax.set_ylabel(metric)
    ax.legend(fontsize=8)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
