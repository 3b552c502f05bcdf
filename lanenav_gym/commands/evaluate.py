"""``lanenav evaluate``: run a controller for a lap, print the metrics, write JSON, trace CSV, figures."""

from __future__ import annotations

import argparse
from pathlib import Path

from lanenav_gym.cli import Bounded, UsageError
from lanenav_gym.commands.common import (
    OUT_DIR_RULE,
    add_overwrite_arg,
    add_sim_args,
    check_output_dir,
    check_output_file,
    input_paths,
    make_policy,
    metrics_table,
    profile_record,
    sim_config,
    write_trace_csv,
)


#: the files ``--out`` receives
OUT_FILES = ("trace.csv", "metrics.json", "trajectory.png", "timeseries.png")


def register(sub) -> None:
    p = sub.add_parser("evaluate", help="run a controller or RL policy and report the lap metrics")
    add_sim_args(p)
    p.add_argument("--controller", default="thesis",
                   help="controller name (lanenav_gym agents: thesis, huang2009, pure-pursuit, ...) or "
                        "ppo:PATH / sac:PATH / td3:PATH for a trained model zip")
    p.add_argument("--schedule", default=None, help="gain schedule JSON from 'lanenav tune' (default: none)")
    add_obstacle_args(p)
    p.add_argument("--json", default=None, help="write {'metrics': ..., 'config': ...} to this file (default: none)")
    p.add_argument("--out", default=None,
                   help=f"folder for trace.csv, metrics.json and figures; {OUT_DIR_RULE} (default: none)")
    from lanenav_gym.commands.common import add_style_arg

    add_style_arg(p)
    p.add_argument("--video", default=None, help="write an H.264 MP4 of the lap at the control rate (top-down "
                   "view; camera with the lane overlay in vision mode); needs the 'video' extra (default: none)")
    p.add_argument("--video-seconds", type=Bounded(float, 0.0, 1e5, "s", lo_open=True), default=None,
                   help="only the first this many seconds of the lap go into the MP4 [s] (default: all)")
    add_overwrite_arg(p)
    p.set_defaults(func=run)


def add_obstacle_args(p) -> None:
    """--obstacles NAME|FILE.toml and --safety-filter cbf|avoid (issue 12)."""
    from lanenav_gym.world.scenario import BUILTINS

    p.add_argument("--obstacles", default=None, metavar="NAME|FILE.toml",
                   help=f"world objects: a built-in scenario ({', '.join(BUILTINS)}) or a scenario TOML file; "
                        "sets v_min = 0 (the robot may stop) unless --set v_min=... (default: none)")
    p.add_argument("--safety-filter", default=None, choices=("cbf", "avoid"),
                   help="wrap the policy: cbf = lane-change avoidance, stops and the CBF-QP safety filter; "
                        "avoid = avoidance and stops only (agents.safety; default: none)")


def obstacle_options(args) -> dict:
    """The SimConfig options of ``args.obstacles`` (and v_min = 0 unless the user set it); given to
    ``sim_config`` with the ``--set`` values, so that options that need obstacles (``obstacle_sensor``) see them."""
    if not getattr(args, "obstacles", None):
        return {}
    over = {"obstacles": args.obstacles}
    if not any(s.split("=", 1)[0].strip() == "v_min" for s in getattr(args, "set", [])):
        over["v_min"] = 0.0
    return over


def evaluate(controller: str, cfg, seed: int = 0, schedule: str | None = None, record: bool = True,
             video: str | None = None, video_seconds: float | None = None, progress: bool = False,
             safety_filter: str | None = None):
    """Run one episode; returns the Rollout (metrics of row 0 in ``.metrics[0]``).

    ``video``: MP4 path (H.264, one frame per control step, the first ``video_seconds`` s of the lap);
    ``progress``: a progress bar over the course on stderr (shown on a terminal only);
    ``safety_filter``: "cbf" / "avoid" wraps the policy (``agents.safety``).
    """
    from lanenav_gym.sim.core import BatchSim
    from lanenav_gym.sim.rollout import run_episodes

    policy = make_policy(controller, cfg, schedule)
    if video is None:
        cfg = image_obs_config(policy, cfg)
    if safety_filter is not None:
        from agents.safety import wrap

        policy = wrap(policy, safety_filter)
    sim = BatchSim(cfg, 1)
    hooks = []
    writer = VideoRecorder(video, sim, max_seconds=video_seconds) if video else None
    if writer is not None:
        hooks.append(writer.on_step)
    bar = None
    if progress:
        from tqdm import tqdm

        total = float(cfg.laps) * sim.length
        bar = tqdm(total=round(total), unit="m", desc=f"{controller} {cfg.mode} lap", disable=None,
                   leave=False, mininterval=0.5,
                   bar_format="{desc}: {percentage:3.0f}% of the course [{elapsed}<{remaining}]")
        every = max(1, int(round(0.5 / sim.dt)))

        def tick(k: int, sim) -> None:
            if k % every == 0:
                bar.n = int(min(max(float(sim.progress[0]), 0.0), total))
                bar.refresh()

        hooks.append(tick)

    def on_step(k: int, sim) -> None:
        for h in hooks:
            h(k, sim)

    try:
        roll = run_episodes(policy, cfg, num=1, seed=seed, record=record, sim=sim,
                            on_step=on_step if hooks else None)
    finally:
        if bar is not None:
            bar.close()
        if writer is not None:
            writer.close()
    return roll


def image_obs_config(policy, cfg):
    """For an image policy (``obs_kind == "image"`` with a road-crop ``camera_shape``/``crop_top``) in a
    vision-mode vector config: the same config with ``obs="image"`` at the policy's size, so its images are
    rendered directly as in training and no lane net runs (the lane metrics then use the true targets).
    Any other policy or config is returned unchanged."""
    import dataclasses

    if (getattr(policy, "obs_kind", "vector") != "image" or getattr(policy, "crop_top", None) is None
            or cfg.mode != "vision" or cfg.obs != "vector"):
        return cfg
    h, w, _ = policy.camera_shape
    return dataclasses.replace(cfg, obs="image", image_width=int(w), image_height=int(h),
                               image_crop_top=float(policy.crop_top))


class VideoRecorder:
    """Writes one frame per control step (fps = 1 / dt, the control rate) of robot 0 into an H.264 MP4:
    the top-down view, and in vision mode the camera image with the lane overlay beside it.

    Args:
        path: MP4 file.
        sim: the BatchSim being run.
        max_seconds: stop recording after this much simulated time [s] (None: the whole episode).
    """

    def __init__(self, path: str, sim, max_seconds: float | None = None) -> None:
        from lanenav_gym.envs.render import TopDownRenderer
        from lanenav_gym.video import Mp4Writer

        self.sim = sim
        self.renderer = TopDownRenderer(sim.track)
        self.writer = Mp4Writer(path, fps=1.0 / sim.dt)
        self.path = self.writer.path
        self.max_steps = None if max_seconds is None else int(round(max_seconds / sim.dt))
        self.trace = [sim.pose[0, :2].copy()]

    def on_step(self, k: int, sim) -> None:
        import numpy as np

        from lanenav_gym.envs.render import render_frame

        if self.max_steps is not None and self.writer.frames >= self.max_steps:
            return
        self.trace.append(sim.pose[0, :2].copy())
        self.writer.write(render_frame(self.renderer, sim, 0, np.asarray(self.trace)))

    def close(self) -> None:
        self.writer.close()


def run(args: argparse.Namespace) -> int:
    from lanenav_gym.cli import write_json
    from lanenav_gym.plots import timeseries_figure, trajectory_figure

    inputs = input_paths(args)
    check_output_file(args.json, "--json", inputs)
    check_output_file(args.video, "--video", inputs, suffixes=(".mp4",))
    check_output_dir(args.out, "--out", inputs, overwrite=args.overwrite)
    outs = [("--json", args.json), ("--video", args.video)]
    if args.out:
        outs += [(f"--out ({name})", str(Path(args.out) / name)) for name in OUT_FILES]
    seen: dict[Path, str] = {}
    for flag, path in outs:
        if path:
            key = Path(path).expanduser().resolve()
            if key in seen:
                raise UsageError(f"{flag} and {seen[key]} would write the same file {path}")
            seen[key] = flag
    cfg = sim_config(args, **obstacle_options(args))
    roll = evaluate(args.controller, cfg, seed=args.seed, schedule=args.schedule, video=args.video,
                    video_seconds=args.video_seconds, progress=True, safety_filter=args.safety_filter)
    m = roll.metrics[0]
    if cfg.obstacles is not None:   # time lost against the same lap (controller, filter) without the objects
        from lanenav_gym.metrics.obstacles import free_config, time_lost

        free = evaluate(args.controller, free_config(cfg, args.safety_filter), seed=args.seed,
                        schedule=args.schedule, record=False, safety_filter=args.safety_filter)
        m["time_lost_s"] = time_lost(m, free.metrics[0])
    metrics_table([(args.controller, m)], title=f"{cfg.mode} mode, {getattr(cfg.track, 'name', cfg.track)}, "
                                                 f"v_t = {cfg.target_speed} m/s, profile {cfg.profile_name}")
    if cfg.obstacles is not None:
        mc = m["min_clearance_m"]
        tl = m.get("time_lost_s")
        print(f"obstacles {args.obstacles} (filter {args.safety_filter or 'none'}): collisions {m['collisions']}, "
              f"min clearance {'-' if mc is None else f'{mc:.2f}'} m, red-signal violations "
              f"{m['signal_violations']}, stops {m['stops']}, time lost {'-' if tl is None else f'{tl:.1f}'} s")
    conf = cfg.to_dict() | {"controller": args.controller, "seed": args.seed, "schedule": args.schedule,
                            "safety_filter": args.safety_filter}
    if args.json:
        write_json(args.json, {"metrics": m, "config": conf, "profile": profile_record(cfg)})
    if args.out:
        out = Path(args.out)
        tr = roll.traces[0]
        write_trace_csv(out / "trace.csv", tr)
        write_json(out / "metrics.json", {"metrics": m, "config": conf, "profile": profile_record(cfg)})
        label = f"{args.controller} v_t={cfg.target_speed}"
        trajectory_figure(cfg.track, {label: tr}, out / "trajectory.png", title=label)
        timeseries_figure({label: tr}, out / "timeseries.png", title=label, target_speed=cfg.target_speed)
        print(f"wrote {out}/trace.csv, metrics.json, trajectory.png, timeseries.png")
    if args.video:
        print(f"wrote {args.video}")
    return 0
