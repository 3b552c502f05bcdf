"""``lanenav reproduce --obstacles``: built-in obstacle scenarios x controllers, with and without a safety filter.

Per cell (scenario, controller, filter) ``--episodes`` seeded layouts run as one batch (row i seeded
``seed + i``); the obstacle-free lap of the same controller and seeds gives the time lost. Metrics:
``lanenav_gym.metrics.obstacles``. Outputs in ``--out``: ``table.md``, ``results.json`` and
``topdown.png`` (the first ``mixed`` episode of the first controller with the last filter: the trace over
the course with the objects at their start positions, and the frame where the robot passed closest to one).

Vision mode: ``--mode vision`` runs the same table with the camera lane pipeline; the obstacle part of the
observation then comes from the world's ``ObstacleSensor`` (``lanenav_gym.world.sensor``): ground truth, or
with ``--obstacle-sensor detect`` the multi-task net's detections in the camera frames (which show the
objects); the table says which sensor was used.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import numpy as np

CONTROLLERS = ("thesis", "huang2009", "pure-pursuit", "mpc")
FILTERS = ("none", "cbf")


def add_args(p: argparse.ArgumentParser) -> None:
    """The reproduce options of the obstacle table."""
    from lanenav_gym.cli import Bounded
    from lanenav_gym.world.scenario import BUILTINS

    p.add_argument("--obstacles", action="store_true",
                   help="the obstacle table (issue 12): built-in scenarios x controllers, with and without the "
                        "safety filter, instead of the thesis's tables")
    p.add_argument("--scenarios", nargs="+", default=list(BUILTINS), choices=list(BUILTINS),
                   help="obstacle scenarios of --obstacles (default: all built-ins)")
    p.add_argument("--filters", nargs="+", default=list(FILTERS), choices=("none", "avoid", "cbf"),
                   help="safety filters of --obstacles: none, avoid (lane change and stops), cbf (default none cbf)")
    p.add_argument("--episodes", type=Bounded(int, 1, 10000, "episodes"), default=20,
                   help="seeded layouts per cell of --obstacles (rows seed .. seed + episodes - 1; default 20)")
    p.add_argument("--obstacle-sensor", choices=("truth", "detect"), default="truth",
                   help="obstacle part of the observation in --mode vision: truth (the true objects, default) or "
                        "detect (the multi-task net's detections in the camera frames)")
    p.add_argument("--obstacle-speed", type=Bounded(float, 0.1, 10.0, "m/s", lo_open=True), default=2.0,
                   help="target speed of --obstacles [m/s] (default 2.0)")


def _cell(controller: str, cfg, filt: str, episodes: int, seed: int) -> tuple[list[dict], Any]:
    from lanenav_gym.commands.common import make_policy
    from lanenav_gym.sim.rollout import run_episodes

    pol = make_policy(controller, cfg)
    if filt != "none":
        from agents.safety import wrap

        pol = wrap(pol, filt)
    roll = run_episodes(pol, cfg, num=episodes, seed=seed)
    return roll.metrics, pol


def summarise(metrics: list[dict], free: list[dict]) -> dict[str, Any]:
    """One cell's numbers from its episodes' metrics (``free``: the same seeds without objects)."""
    from lanenav_gym.metrics.obstacles import time_lost

    lost = [time_lost(m, f) for m, f in zip(metrics, free)]
    lost = [x for x in lost if x is not None]
    clear = [m["min_clearance_m"] for m in metrics if m["min_clearance_m"] is not None]
    return {"episodes": len(metrics), "collisions": int(sum(m["collisions"] for m in metrics)),
            "laps_completed": int(sum(bool(m["lap_completed"]) for m in metrics)),
            "min_clearance_m": float(min(clear)) if clear else None,
            "mean_min_clearance_m": float(np.mean(clear)) if clear else None,
            "signal_violations": int(sum(m["signal_violations"] for m in metrics)),
            "mean_stops": float(np.mean([m["stops"] for m in metrics])),
            "mean_time_lost_s": float(np.mean(lost)) if lost else None}


def markdown(rows: list[dict], title: str) -> str:
    def f(v, nd=2):
        return "-" if v is None else (f"{v:.{nd}f}" if isinstance(v, float) else str(v))

    lines = [f"# {title}", "", "| scenario | controller | filter | episodes | collisions | laps completed | "
             "min clearance m | mean min clearance m | red-signal violations | mean stops | mean time lost s |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['scenario']} | {r['controller']} | {r['filter']} | {r['episodes']} | {r['collisions']} | "
                     f"{r['laps_completed']} | {f(r['min_clearance_m'])} | {f(r['mean_min_clearance_m'])} | "
                     f"{r['signal_violations']} | {f(r['mean_stops'])} | {f(r['mean_time_lost_s'], 1)} |")
    lines += ["", "Definitions: lanenav_gym.metrics.obstacles (collisions end an episode; min clearance = "
              "footprint-to-footprint distance [m]; time lost = lap time minus the obstacle-free lap time of "
              "the same controller and seed, completed laps only). Filters: none = the controller alone; "
              "avoid = lane-change avoidance and stops; cbf = avoid plus the CBF-QP (agents.safety)."]
    return "\n".join(lines) + "\n"


def topdown_figure(controller: str, cfg, filt: str, seed: int, path: Path) -> None:
    """The trace of one episode over the course with the objects (start positions), and the frame of the
    closest approach to an object beside it (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from lanenav_gym.commands.common import make_policy
    from lanenav_gym.envs.render import TopDownRenderer, render_frame
    from lanenav_gym.sim.core import BatchSim
    from lanenav_gym.sim.rollout import drive_episodes

    pol = make_policy(controller, cfg)
    if filt != "none":
        from agents.safety import wrap

        pol = wrap(pol, filt)
    sim = BatchSim(cfg, 1)
    sim.seed(seed)
    ren = TopDownRenderer(sim.track, size_px=(900, 900))
    trace: list[np.ndarray] = []
    best = {"clear": np.inf, "frame": None, "start": None}

    def hook(k, info, reward, active) -> None:
        trace.append(sim.pose[0, :2].copy())
        if best["start"] is None:
            best["start"] = sim.world.objects[0].copy()
        c = float(info.world["clearance_m"][0])
        if c < best["clear"]:
            best["clear"] = c
            best["frame"] = render_frame(ren, sim, 0, np.asarray(trace))

    drive_episodes(sim, pol, on_step=hook)
    overview = ren.frame(sim.pose[0], np.asarray(trace), None, best["start"], False)
    fig, axes = plt.subplots(1, 2, figsize=(14, 7.2))
    axes[0].imshow(overview)
    axes[0].set_title(f"{cfg.obstacles if isinstance(cfg.obstacles, str) else 'scenario'} seed {seed}: "
                      f"{controller} + {filt}, trace and objects at the start")
    if best["frame"] is not None:
        axes[1].imshow(best["frame"])
        axes[1].set_title(f"closest approach: clearance {best['clear']:.2f} m (objects at that instant)")
    for ax in axes:
        ax.set_axis_off()
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)


def run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from lanenav_gym.cli import write_json
    from lanenav_gym.commands.common import (check_output_dir, input_paths, load_track, make_policy,
                                             profile_record)
    from lanenav_gym.envs.lanenav import make_config
    from lanenav_gym.sim import SimConfig
    from lanenav_gym.world.sensor import sensor_name

    out = check_output_dir(args.out, "--out", input_paths(args), overwrite=args.overwrite)
    track = load_track(args.track)
    from lanenav_gym.commands.reproduce import CONTROLLERS as THESIS_CONTROLLERS

    controllers = list(CONTROLLERS) if list(args.controllers) == list(THESIS_CONTROLLERS) else list(args.controllers)
    base = SimConfig(track=track, mode=args.mode, perception=args.perception, target_speed=args.obstacle_speed,
                     profile=args.profile, v_min=0.0)
    if args.obstacle_sensor == "detect" and args.mode != "vision":
        from lanenav_gym.cli import UsageError

        raise UsageError("reproduce: --obstacle-sensor detect needs --mode vision (camera frames to detect in)")
    for c in controllers:   # bad names fail before the output folder exists
        make_policy(c, base)
    out.mkdir(parents=True, exist_ok=True)
    free = {c: _cell(c, base, "none", args.episodes, args.seed)[0] for c in controllers}
    rows = []
    cells = [(s, c, f) for s in args.scenarios for c in controllers for f in args.filters]
    for scen, c, filt in tqdm(cells, desc="reproduce --obstacles", unit="cell", disable=None):
        cfg = make_config(base, obstacles=scen, obstacle_sensor=args.obstacle_sensor)
        metrics, pol = _cell(c, cfg, filt, args.episodes, args.seed)
        row = {"scenario": scen, "controller": c, "filter": filt, **summarise(metrics, free[c])}
        cbf = getattr(pol, "cbf", None)
        if cbf is not None:
            row["qp"] = cbf.stats()
        rows.append(row)
    sensor = sensor_name(make_config(base, obstacles=args.scenarios[0], obstacle_sensor=args.obstacle_sensor))
    title = (f"Obstacle scenarios, {args.mode} mode ({'obstacle sensor: ' + sensor}), {track.name}, "
             f"v_t = {args.obstacle_speed} m/s, profile {args.profile}, seeds {args.seed}..{args.seed + args.episodes - 1}")
    table = markdown(rows, title)
    (out / "table.md").write_text(table)
    write_json(out / "results.json", {"mode": args.mode, "track": track.name, "obstacle_sensor": sensor,
                                      "speed": args.obstacle_speed, "seed": args.seed, "episodes": args.episodes,
                                      "profile": profile_record(base), "results": rows})
    fig_scen = "mixed" if "mixed" in args.scenarios else args.scenarios[0]
    topdown_figure(controllers[0], make_config(base, obstacles=fig_scen, obstacle_sensor=args.obstacle_sensor),
                   args.filters[-1], args.seed,
                   out / "topdown.png")
    print(table)
    print(f"wrote {out}/table.md, results.json, topdown.png")
    return 0
