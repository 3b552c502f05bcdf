"""Report of a tuning run: Markdown tables (default gains vs tuned gains and their lap metrics per speed,
validation between the tuned speeds and above them, circuits not tuned on) and figures (convergence,
gains vs speed, laps).

All validation laps are nominal (no perturbation, start at the track start from rest, preset mode), so
each row is deterministic; "<controller> defaults" is the controller's default gains (with the run's
``fixed`` ones), "tuned" is the run's ``schedule.json`` (gains interpolated in v_t, clamped outside the
tuned range). Only the ``thesis`` controller's defaults are the thesis's gains.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from tuning.objective import Perturbation, Scenarios, Weights
from tuning.runner import CONFIG_NAME, RESULTS_NAME, SCHEDULE_NAME, TuneConfig

#: metrics shown in the tables: key, header, format
COLUMNS = (("lap_completed", "lap", "{:.0%}"), ("completion_time_s", "time s", "{:.1f}"),
           ("mae_lateral_m", "MAE lat m", "{:.4f}"), ("max_abs_lateral_m", "max lat m", "{:.3f}"),
           ("mae_heading_rad", "MAE head rad", "{:.4f}"), ("speed_deviation_pct", "v dev %", "{:.2f}"),
           ("mean_abs_yaw_rate_radps", "mean |omega|", "{:.3f}"),
           ("accumulated_heading_rad", "accum. heading rad", "{:.2f}"))


@dataclass
class Comparison:
    """Default gains vs tuned on one (track, speed): metrics dicts and the traces of the laps."""

    track: str
    speed: float
    kind: str               # "tuned", "between", "above", "unseen"
    defaults: dict[str, Any]  # the controller's default gains (plus the run's fixed ones)
    tuned: dict[str, Any]
    distance_m: float
    traces: dict[str, dict[str, np.ndarray]]

    @property
    def lateral_gain_pct(self) -> float | None:
        """Reduction of MAE lateral by the tuned schedule [%] (positive = better)."""
        a, b = self.defaults.get("mae_lateral_m"), self.tuned.get("mae_lateral_m")
        if a is None or b is None or a <= 0:
            return None
        return 100.0 * (a - b) / a


def nominal(track: str, max_distance_m: float | None, length: float, dt: float | None,
            profile: str = "field") -> Scenarios:
    """A full nominal lap (or the first ``max_distance_m`` of it on long circuits) on ``profile``'s
    nominal robot (no randomisation)."""
    frac = 1.0 if max_distance_m is None or max_distance_m >= length else max_distance_m / length
    return Scenarios(tracks=(track,), perturbations=(Perturbation("nominal"),), seeds=1, lap_fraction=frac,
                     dt=dt, profile=profile)


def compare(controller: str, schedule: Path, track: str, speed: float, kind: str, dt: float | None = None,
            max_distance_m: float | None = None, fixed: dict[str, Any] | None = None,
            profile: str = "field") -> Comparison:
    """Drive the default gains and the tuned schedule (its gains at ``speed``) on ``track`` in one batch
    (traces keyed ``"<controller> defaults"`` and ``"tuned"``)."""
    from agents.schedule import Schedule

    from lanenav_gym import tracks
    from tuning.evaluate import episode_distance, evaluate_members

    tr = tracks.load(track)
    sc = nominal(track, max_distance_m, float(tr.length), dt, profile)
    tuned = {k: float(v[0]) for k, v in Schedule.load(schedule).evaluate([speed]).items()}
    res, traces = evaluate_members(controller, speed, sc, (0,), [{}, tuned], Weights(), fixed=fixed, record=1)
    return Comparison(track, float(speed), kind, res.records[0][0]["metrics"], res.records[1][0]["metrics"],
                      episode_distance(sc, float(tr.length)),
                      {defaults_label(controller): traces[0][0], "tuned": traces[1][0]})


def defaults_label(controller: str) -> str:
    """The label of a controller's default gains in tables and figures, e.g. ``"stanley defaults"``."""
    return f"{controller} defaults"


def validation_speeds(tuned: Sequence[float], extra: Sequence[float] = ()) -> list[tuple[float, str]]:
    """Tuned speeds, midpoints between them ("between") and ``extra`` speeds ("above" / "below")."""
    out = [(float(v), "tuned") for v in tuned]
    out += [(round(0.5 * (a + b), 6), "between") for a, b in zip(tuned, tuned[1:])]
    for v in extra:
        if all(abs(v - s) > 1e-9 for s, _ in out):
            out.append((float(v), "above" if v > max(tuned) else ("below" if v < min(tuned) else "between")))
    return sorted(out)


def _fmt(key: str, fmt: str, v: Any) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "-"
    return fmt.format(float(v))


def _gain_table(cfg: TuneConfig, stages: list[dict[str, Any]]) -> list[str]:
    names = list(stages[0]["gains"])
    d = defaults_label(cfg.controller)
    head = "| v_t m/s | " + " | ".join(f"{n} {d} | {n} tuned" for n in names) + f" | cost {d} | cost tuned |"
    lines = [head, "|" + "---|" * (1 + 2 * len(names) + 2)]
    for s in stages:
        cells = []
        for n in names:
            cells += [f"{s['baseline']['gains'][n]:.4g}", f"{s['gains'][n]:.4g}"]
        lines.append(f"| {s['speed']:g} | " + " | ".join(cells)
                     + f" | {s['baseline']['cost']:.4g} | {s['cost']:.4g} |")
    return lines


def _breakdown_section(cfg: TuneConfig, stages: list[dict[str, Any]]) -> list[str]:
    """Per-scenario cost breakdown of the chosen gains and the defaults (stage ``breakdown`` records)."""
    if not any("breakdown" in s for s in stages):
        return []          # a run of an older version
    obj = cfg      # the objective's fields (not cfg.objective(): no need to import a user cost function here)
    lines = ["## Cost per scenario (final re-evaluation)", "",
             f"Objective: scales `{obj.scales}`, lateral statistic `{obj.lateral_stat}`"
             + (f", user cost `{obj.cost}`" if obj.cost else "")
             + (f", hard constraints {', '.join(f'`{r}`' for r in obj.require)}" if obj.require else "") + ".", ""]
    keys = list(dict.fromkeys(k for s in stages for b in s.get("breakdown", []) for k in b["terms"]))
    lines += ["| v_t m/s | gains | scenarios | track | perturbation | episodes | cost | "
              + " | ".join(keys) + " | violations |", "|" + "---|" * (8 + len(keys))]
    for s in stages:
        for label, rows in (("chosen", s.get("breakdown", [])), ("defaults", s["baseline"].get("breakdown", []))):
            for b in rows:
                lines.append(f"| {s['speed']:g} | {label} | {b['scenarios']} | {b['track']} | {b['perturbation']} | "
                             f"{b['episodes']} | {b['cost']:.4g} | "
                             + " | ".join(f"{b['terms'].get(k, 0.0):.4g}" for k in keys) + f" | {b['violations']} |")
        if not s.get("feasible", True):
            lines.append(f"| {s['speed']:g} | **no feasible gains**: every candidate and the defaults violate a "
                         f"hard constraint; the defaults are kept |" + " |" * (6 + len(keys)))
    return lines + [""]


def _metric_table(rows: list[Comparison], controller: str) -> list[str]:
    head = "| track | v_t m/s | kind | gains | " + " | ".join(h for _, h, _ in COLUMNS) + " |"
    lines = [head, "|" + "---|" * (4 + len(COLUMNS))]
    for c in rows:
        for label, m in ((defaults_label(controller), c.defaults), ("tuned", c.tuned)):
            cells = [_fmt(k, f, m.get(k)) for k, _, f in COLUMNS]
            lines.append(f"| {c.track} | {c.speed:g} | {c.kind} | {label} | " + " | ".join(cells) + " |")
    return lines


def _summary_table(rows: list[Comparison], controller: str) -> list[str]:
    d = defaults_label(controller)
    lines = [f"| track | v_t m/s | kind | distance m | MAE lat {d} | MAE lat tuned | reduction | laps done ({d}/tuned) |",
             "|---|---|---|---|---|---|---|---|"]
    for c in rows:
        g = c.lateral_gain_pct
        done = f"{'yes' if c.defaults.get('lap_completed') else 'no'}/{'yes' if c.tuned.get('lap_completed') else 'no'}"
        lines.append(f"| {c.track} | {c.speed:g} | {c.kind} | {c.distance_m:.0f} | "
                     f"{_fmt('', '{:.4f}', c.defaults.get('mae_lateral_m'))} | "
                     f"{_fmt('', '{:.4f}', c.tuned.get('mae_lateral_m'))} | "
                     f"{'-' if g is None else f'{g:+.1f} %'} | {done} |")
    return lines


def write_report(run_dir: str | Path, *, out_dir: str | Path | None = None, unseen: Sequence[str] = (),
                 unseen_speeds: Sequence[float] = (2.0,), extra_speeds: Sequence[float] = (3.0,),
                 unseen_max_m: float | None = 1500.0, lap_speed: float | None = 2.0,
                 tuned_max_m: float | None = None, progress: bool = True) -> Path:
    """Validate a finished run and write ``report.md`` plus figures into ``out_dir`` (default: the run).

    Args:
        run_dir: a run directory with ``schedule.json`` and ``results.json``.
        unseen: circuits not tuned on (e.g. TUM tracks), driven at ``unseen_speeds``.
        extra_speeds: speeds beyond the tuned ones to check (clamped schedule), e.g. 3.0 m/s.
        unseen_max_m: drive at most this distance on long circuits [m] (None = full laps).
        tuned_max_m: the same cap on the tuned tracks (None = full laps, the default).
        lap_speed: speed of the trajectory figure.
    """
    run = Path(run_dir)
    out = Path(out_dir) if out_dir is not None else run
    out.mkdir(parents=True, exist_ok=True)
    cfg = TuneConfig.from_dict(json.loads((run / CONFIG_NAME).read_text()))
    results = json.loads((run / RESULTS_NAME).read_text())
    stages = results["stages"]
    if not stages:
        raise ValueError(f"{run} has no finished stage to report")
    schedule = run / SCHEDULE_NAME
    tuned_tracks = list(cfg.scenarios.tracks)
    dt = cfg.scenarios.dt
    fixed = dict(cfg.fixed)
    rows: list[Comparison] = []
    jobs: list[tuple[str, float, str, float | None]] = []
    for v, kind in validation_speeds([s["speed"] for s in stages], extra_speeds):
        for t in tuned_tracks:
            jobs.append((t, v, kind, tuned_max_m))
    for t in unseen:
        for v in unseen_speeds:
            jobs.append((t, float(v), "unseen", unseen_max_m))
    from tqdm import tqdm

    for t, v, kind, cap in tqdm(jobs, desc="validate", disable=not progress, unit="lap pair"):
        rows.append(compare(cfg.controller, schedule, t, v, kind, dt=dt, max_distance_m=cap, fixed=fixed,
                            profile=cfg.scenarios.profile))
    figs = _figures(out, cfg, results, rows, lap_speed)
    md = [f"# Gain tuning report: `{cfg.controller}`, {cfg.method}, budget {cfg.budget}, seed {cfg.seed}", ""]
    perts = ", ".join(f"{p.name} (offset {p.start_offset_m} m, heading {p.start_heading_rad} rad, "
                      f"wheel noise {p.wheel_noise_std_mps} m/s)" for p in cfg.scenarios.perturbations)
    cap = f" (circuits not tuned on: at most the first {unseen_max_m:g} m)" if unseen_max_m else ""
    md += [f"Run directory `{run}`; {results['evaluations']} evaluations (search + re-evaluation). Search "
           f"scenarios: tracks {', '.join(cfg.scenarios.tracks)}, {cfg.scenarios.seeds} seeds per generation, "
           f"episodes of {cfg.scenarios.lap_fraction:g} lap, random start {cfg.scenarios.random_start}, "
           f"flying start {cfg.scenarios.flying_start}, perturbations {perts}; profile "
           f"`{cfg.scenarios.profile}`" + (f", uncertain parameters randomised per episode, risk {cfg.scenarios.risk}"
                                           if cfg.scenarios.randomize else "") + ". Validation below: nominal "
           f"laps from the start, from rest, preset mode, one lap{cap}"
           + (f" (tuned tracks: first {tuned_max_m:g} m)" if tuned_max_m else "") + ".", ""]
    d = defaults_label(cfg.controller)
    md += [f"## Gains per speed ({d} = the controller's default gains, with the run's fixed ones)", ""]
    md += _gain_table(cfg, stages) + [""]
    md += ["Costs: the objective (`tuning.objective`) on the final re-evaluation (fresh seeds, the search "
           "scenarios plus the final ones).", ""]
    md += _breakdown_section(cfg, stages)
    md += [f"## MAE lateral, {d} vs tuned schedule", ""] + _summary_table(rows, cfg.controller) + [""]
    md += ["## All metrics", ""] + _metric_table(rows, cfg.controller) + [""]
    md += ["## Figures", ""] + [f"![{name}]({p.name})" for name, p in figs.items()] + [""]
    path = out / "report.md"
    path.write_text("\n".join(md) + "\n")
    (out / "validation.json").write_text(json.dumps(
        [{"track": c.track, "speed": c.speed, "kind": c.kind, "distance_m": c.distance_m,
          "controller": cfg.controller, "profile": cfg.scenarios.profile, "defaults": c.defaults,
          "tuned": c.tuned, "lateral_reduction_pct": c.lateral_gain_pct} for c in rows], indent=1) + "\n")
    return path


def _figures(out: Path, cfg: TuneConfig, results: dict[str, Any], rows: list[Comparison],
             lap_speed: float | None) -> dict[str, Path]:
    from lanenav_gym.plots import _plt, save

    plt = _plt()
    figs: dict[str, Path] = {}
    # convergence: one colour per stage (speed) for its best-so-far line and its thin generation mean
    fig, ax = plt.subplots(figsize=(6, 3.6))
    cycle = plt.rcParams["axes.prop_cycle"].by_key().get("color", ["C0"])
    for i, (stage, hist) in enumerate(zip(results["stages"], results["history"])):
        if not hist:
            continue
        colour = cycle[i % len(cycle)]
        ev = [h["evaluations"] for h in hist]
        ax.plot(ev, [h["best_so_far"] for h in hist], color=colour, label=f"v_t = {stage['speed']:g} m/s best so far")
        ax.plot(ev, [h["mean"] for h in hist], lw=0.6, alpha=0.5, color=colour)
    ax.set_xlabel("evaluations in the stage [-]")
    ax.set_ylabel("objective [-] (lower is better)")
    ax.set_yscale("log")
    ax.legend(fontsize=7)
    ax.set_title("convergence (thin: generation mean)")
    fig.tight_layout()
    figs["convergence"] = out / "convergence.png"
    save(fig, figs["convergence"], 90, bbox_inches=None)
    plt.close(fig)
    # gains vs speed
    stages = results["stages"]
    names = list(stages[0]["gains"])
    fig, axes = plt.subplots(1, len(names), figsize=(3.2 * len(names), 3.0), squeeze=False)
    sp = [s["speed"] for s in stages]
    space = cfg.space()
    for ax, n in zip(axes[0], names):
        ax.plot(sp, [s["gains"][n] for s in stages], "o-", label="tuned")
        ax.axhline(stages[0]["baseline"]["gains"][n], color="k", ls="--", lw=0.8,
                   label=defaults_label(cfg.controller))
        p = next(p for p in space.params if p.name == n)
        if p.scale == "log":
            ax.set_yscale("log")
        ax.set_title(n)
        ax.set_xlabel("v_t [m/s]")
        ax.set_ylabel(f"{n} [controller units]")
    axes[0][0].legend(fontsize=7)
    fig.tight_layout()
    figs["gains vs speed"] = out / "gains_vs_speed.png"
    save(fig, figs["gains vs speed"], 90, bbox_inches=None)
    plt.close(fig)
    # laps: trajectory on the tuned track and lateral offset along the lap (tuned track, unseen circuit)
    if lap_speed is not None:
        pick = [c for c in rows if abs(c.speed - lap_speed) < 1e-9 and c.kind != "unseen"][:1]
        pick += [c for c in rows if c.kind == "unseen" and abs(c.speed - lap_speed) < 1e-9][:1]
        if pick:
            from lanenav_gym.plots import controller_colour, draw_track
            from lanenav_gym.tracks import load as get_track

            fig = plt.figure(figsize=(11, 7))
            gs = fig.add_gridspec(2, 2, height_ratios=(1.4, 1.0))
            ax = fig.add_subplot(gs[0, 0])
            c0 = pick[0]
            draw_track(ax, get_track(c0.track), lane_lines=True)
            for label, tr in c0.traces.items():
                ax.plot(tr["x"], tr["y"], lw=1.0, label=label, color=controller_colour(label))
            ax.set_title(f"{c0.track}, v_t = {c0.speed:g} m/s")
            ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False)
            for col, c in enumerate(pick):
                axe = fig.add_subplot(gs[1, :]) if len(pick) == 1 else fig.add_subplot(gs[1, col])
                for label, tr in c.traces.items():
                    m = c.tuned if label == "tuned" else c.defaults
                    axe.plot(tr["progress"], tr["e_y"], lw=0.8, color=controller_colour(label),
                             label=f"{label} (MAE {m['mae_lateral_m']:.3f} m)")
                axe.axhline(0.0, color="k", lw=0.5)
                axe.set_xlabel("distance along the reference [m]")
                axe.set_ylabel("e_y [m] (left +)")
                axe.set_title(f"lateral offset, {c.track} ({c.kind}), v_t = {c.speed:g} m/s", fontsize=9)
                axe.legend(fontsize=7)
            if len(pick) > 1:
                ax2 = fig.add_subplot(gs[0, 1])
                c1 = pick[1]
                draw_track(ax2, get_track(c1.track), lane_lines=False)
                for label, tr in c1.traces.items():
                    ax2.plot(tr["x"], tr["y"], lw=1.0, label=label, color=controller_colour(label))
                xs = np.concatenate([t["x"] for t in c1.traces.values()])
                ys = np.concatenate([t["y"] for t in c1.traces.values()])
                ax2.set_xlim(xs.min() - 30, xs.max() + 30)
                ax2.set_ylim(ys.min() - 30, ys.max() + 30)
                ax2.set_title(f"{c1.track} (not tuned on), first {c1.distance_m:.0f} m")
            fig.tight_layout()
            figs["laps"] = out / "laps.png"
            save(fig, figs["laps"], 75, bbox_inches=None)
            plt.close(fig)
    return figs
