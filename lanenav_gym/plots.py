"""Thesis-style figures (matplotlib, Agg): trajectory over the course and v/omega/x/y/phi time series.

Every figure colours a controller the same way (:func:`controller_colour`, one table
:data:`CONTROLLER_COLOURS`), keeps the controllers in the order it is given, labels both axes with
units (:func:`axis_label`) and sits its legend outside the axes so it never covers data. :func:`save`
writes a PDF beside every PNG; :func:`use_style` applies a matplotlib style sheet (``--style``).
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Mapping, Sequence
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
    "ppo-pixels": "#a65000",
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


def _shade(colour: str, k: int) -> str:
    """Variant k >= 1 of a colour: alternately darker and lighter, further with k."""
    from matplotlib.colors import to_hex, to_rgb

    rgb = np.asarray(to_rgb(colour))
    f = min(0.25 * ((k + 1) // 2), 0.75)
    target = np.zeros(3) if k % 2 else np.ones(3)
    return to_hex(rgb + f * (target - rgb))


def distinct_colours(labels: Sequence[str]) -> dict[str, str]:
    """:func:`controller_colour` of each label, in order; a label whose colour an earlier one already has
    (``thesis`` and ``thesis@tuned``) gets a darker or lighter shade of the same hue instead."""
    out: dict[str, str] = {}
    for lab in labels:
        base = controller_colour(lab)
        colour, k = base, 0
        while colour in out.values() and k < 12:
            k += 1
            colour = _shade(base, k)
        out[lab] = colour
    return out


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


def save(fig, path: str | Path, dpi: int, **kw) -> Path:
    """Write ``fig`` to ``path`` (PNG) and the same name with ``.pdf`` beside it; returns the PNG path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    kw.setdefault("bbox_inches", "tight")  # "tight" keeps the outside legends in the image
    fig.savefig(path, dpi=dpi, **kw)
    if path.suffix.lower() != ".pdf":
        fig.savefig(path.with_suffix(".pdf"), **kw)
    return path


_save = save


def _plt():
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


def use_style(style: str | None) -> None:
    """Apply a matplotlib style sheet for every later figure of this process: a name of
    ``matplotlib.style.available`` (e.g. ``seaborn-v0_8-paper``) or the path of a ``.mplstyle`` file.
    None: leave matplotlib's defaults. Raises :class:`~lanenav_gym.errors.ConfigError` otherwise."""
    if style is None:
        return
    from lanenav_gym.errors import ConfigError

    plt = _plt()
    if style not in plt.style.available and not Path(style).is_file():
        raise ConfigError(f"--style {style!r} is neither a matplotlib style name nor a style sheet file; "
                          f"names: {', '.join(sorted(plt.style.available))}")
    try:
        plt.style.use(style)
    except (OSError, ValueError) as exc:
        raise ConfigError(f"--style {style!r} could not be read: {exc}") from None


#: units of the lap metrics by name (:func:`axis_label`); other names by their suffix
METRIC_UNITS: dict[str, str] = {
    "speed": "m/s", "lap_completed": "-", "lane_departures": "-", "completion_time_s": "s",
    "speed_deviation_pct": "%", "speed_std_mps": "m/s",
}
_SUFFIX_UNITS = (("_radps", "rad/s"), ("_mps", "m/s"), ("_pct", "%"), ("_rad", "rad"), ("_m", "m"),
                 ("_s", "s"))
#: readable names of metrics and grouping keys on axes
AXIS_NAMES: dict[str, str] = {
    "speed": "target speed v_t", "mae_lateral_m": "MAE lateral error", "max_abs_lateral_m": "max |lateral error|",
    "mae_heading_rad": "MAE heading error", "completion_time_s": "lap time", "speed_std_mps": "RMSE speed",
    "mean_speed_mps": "mean speed", "mean_abs_yaw_rate_radps": "mean |omega|",
    "speed_deviation_pct": "speed deviation", "accumulated_heading_rad": "accumulated heading",
    "lane_departures": "lane departures", "lap_completed": "laps completed",
}
_UNIT_RE = re.compile(r"\[[^\]]+\]")


def metric_unit(name: str) -> str:
    """The unit of a metric or key (``'-'`` for counts and unknown names)."""
    if name in METRIC_UNITS:
        return METRIC_UNITS[name]
    for suffix, unit in _SUFFIX_UNITS:
        if name.endswith(suffix):
            return unit
    return "-"


def axis_label(name: str) -> str:
    """An axis label for a metric or key with its unit, e.g. ``'MAE lateral error [m]'``."""
    return f"{AXIS_NAMES.get(name, name)} [{metric_unit(name)}]"


def has_unit(label: str) -> bool:
    """True when an axis label carries a unit in brackets, e.g. ``'x [m]'`` or ``'count [-]'``."""
    return bool(_UNIT_RE.search(label or ""))


def ordered(labels: Sequence[str], order: Sequence[str] | None = None) -> list[str]:
    """Distinct labels in a stable order: those in ``order`` first (in its order), then the rest as first seen."""
    seen: list[str] = []
    for x in list(order or []) + list(labels):
        if x in labels and x not in seen:
            seen.append(x)
    return seen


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
    colours = distinct_colours(list(traces))
    for label, tr in traces.items():
        ax.plot(tr["x"], tr["y"], lw=1.2, label=label, color=colours[label])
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
    colours = distinct_colours(list(traces))
    for label, tr in traces.items():
        for ax, (k, name) in zip(axes, keys):
            ax.plot(tr["t"], tr[k], lw=1.0, label=label, color=colours[label])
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
               by: str = "speed", order: Sequence[str] | None = None, title: str = "") -> Path:
    """Bar chart of the mean of ``metric`` per ``group`` (bars, in ``order`` or first-seen order) and ``by``
    (clusters), with error bars of the 95 % t-interval over the rows of a cell (seeds; none for one row)."""
    from lanenav_gym.stats import mean_interval

    plt = _plt()
    groups = ordered([r[group] for r in rows], order)
    colours = distinct_colours([str(g) for g in groups])
    bys = sorted({r[by] for r in rows}, key=lambda b: (not isinstance(b, (int, float)), b if isinstance(b, (int, float)) else str(b)))
    fig, ax = plt.subplots(figsize=(max(5, 1.2 * len(groups) * len(bys)), 4))
    width = 0.8 / max(len(groups), 1)
    for j, g in enumerate(groups):
        vals, err = [], []
        for b in bys:
            iv = mean_interval([r.get(metric) for r in rows if r[group] == g and r[by] == b])
            vals.append(np.nan if iv.mean is None else iv.mean)
            err.append(0.0 if iv.half_width is None else iv.half_width)
        colour = colours[str(g)] if group == "controller" else None
        ax.bar(np.arange(len(bys)) + j * width, vals, width, label=str(g), color=colour,
               yerr=err if any(err) else None, capsize=3, error_kw={"lw": 0.8})
    ax.set_xticks(np.arange(len(bys)) + 0.4 - width / 2, [f"{b:g}" if isinstance(b, float) else str(b) for b in bys])
    ax.set_xlabel(axis_label(by))
    ax.set_ylabel(axis_label(metric))
    if title:
        ax.set_title(title)
    _legend_outside(ax, "right")
    fig.tight_layout()
    path = _save(fig, path, 110)
    plt.close(fig)
    return path


def lateral_figure(curves: Mapping[str, Sequence[Mapping[str, Sequence[float]]]], path: str | Path,
                   title: str = "", points: int = 600) -> Path:
    """Lateral error e_y [m] against distance along the reference [m], several controllers on one axis.

    ``curves``: label -> one trace per seed, each with ``progress`` [m] and ``e_y`` [m] (left +). The
    line is the mean over seeds on a common distance grid (up to the shortest trace of the label); the
    band is the range (min to max) over seeds, drawn when there are two or more seeds.
    """
    plt = _plt()
    fig, ax = plt.subplots(figsize=(8, 3.6))
    colours = distinct_colours(list(curves))
    for label, traces in curves.items():
        traces = [t for t in traces if len(t["progress"]) > 1]
        if not traces:
            continue
        end = min(float(np.max(t["progress"])) for t in traces)
        start = max(float(np.min(t["progress"])) for t in traces)
        if end <= start:
            continue
        grid = np.linspace(start, end, points)
        ys = np.stack([np.interp(grid, np.asarray(t["progress"], float), np.asarray(t["e_y"], float)) for t in traces])
        colour = colours[label]
        n = len(traces)
        ax.plot(grid, ys.mean(0), lw=0.9, color=colour, label=label if n == 1 else f"{label} (mean of {n} seeds)")
        if n > 1:
            ax.fill_between(grid, ys.min(0), ys.max(0), color=colour, alpha=0.2, lw=0)
    ax.axhline(0.0, color="k", lw=0.5)
    ax.set_xlabel("distance along the reference [m]")
    ax.set_ylabel("lateral error e_y [m] (left +)")
    if title:
        ax.set_title(title + " (band: range over seeds)" if any(len(v) > 1 for v in curves.values()) else title)
    _legend_outside(ax, "right")
    fig.tight_layout()
    path = _save(fig, path, 110)
    plt.close(fig)
    return path
