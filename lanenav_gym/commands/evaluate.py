"""``lanenav evaluate``: run a controller for a lap, print the metrics, write JSON, trace CSV, figures."""

from __future__ import annotations

import argparse
from pathlib import Path

from lanenav_gym.cli import UsageError
from lanenav_gym.commands.common import (
    OUT_DIR_RULE,
    add_overwrite_arg,
    add_sim_args,
    check_output_dir,
    check_output_file,
    input_paths,
    make_policy,
    metrics_table,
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
    p.add_argument("--json", default=None, help="write {'metrics': ..., 'config': ...} to this file (default: none)")
    p.add_argument("--out", default=None,
                   help=f"folder for trace.csv, metrics.json and figures; {OUT_DIR_RULE} (default: none)")
    p.add_argument("--video", default=None,
                   help="write an MP4 of the lap (top-down view; camera in vision mode) (default: none)")
    add_overwrite_arg(p)
    p.set_defaults(func=run)


def evaluate(controller: str, cfg, seed: int = 0, schedule: str | None = None, record: bool = True,
             video: str | None = None):
    """Run one episode; returns the Rollout (metrics of row 0 in ``.metrics[0]``)."""
    from lanenav_gym.sim.core import BatchSim
    from lanenav_gym.sim.rollout import run_episodes

    policy = make_policy(controller, cfg, schedule)
    sim = BatchSim(cfg, 1)
    writer = None
    on_step = None
    if video:
        writer = VideoRecorder(video, sim, fps=25)
        on_step = writer.on_step
    roll = run_episodes(policy, cfg, num=1, seed=seed, record=record, sim=sim, on_step=on_step)
    if writer is not None:
        writer.close()
    return roll


class VideoRecorder:
    """Collects top-down (and camera) frames every few control steps and writes an MP4 (OpenCV)."""

    def __init__(self, path: str, sim, fps: int = 25) -> None:
        import cv2

        from lanenav_gym.envs.render import TopDownRenderer

        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.sim = sim
        self.renderer = TopDownRenderer(sim.track)
        self.every = max(1, int(round(1.0 / (fps * sim.dt))))
        self.fps = fps
        self.trace = [sim.pose[0, :2].copy()]
        self.writer = None
        self.cv2 = cv2

    def on_step(self, k: int, sim) -> None:
        import numpy as np

        from lanenav_gym.envs.render import render_frame

        self.trace.append(sim.pose[0, :2].copy())
        if k % self.every:
            return
        frame = render_frame(self.renderer, sim, 0, np.asarray(self.trace))
        if self.writer is None:
            h, w = frame.shape[:2]
            self.writer = self.cv2.VideoWriter(str(self.path), self.cv2.VideoWriter_fourcc(*"mp4v"), self.fps, (w, h))
        self.writer.write(frame[:, :, ::-1])

    def close(self) -> None:
        if self.writer is not None:
            self.writer.release()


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
    cfg = sim_config(args)
    roll = evaluate(args.controller, cfg, seed=args.seed, schedule=args.schedule, video=args.video)
    m = roll.metrics[0]
    metrics_table([(args.controller, m)], title=f"{cfg.mode} mode, {getattr(cfg.track, 'name', cfg.track)}, "
                                                 f"v_t = {cfg.target_speed} m/s")
    conf = cfg.to_dict() | {"controller": args.controller, "seed": args.seed, "schedule": args.schedule}
    if args.json:
        write_json(args.json, {"metrics": m, "config": conf})
    if args.out:
        out = Path(args.out)
        tr = roll.traces[0]
        write_trace_csv(out / "trace.csv", tr)
        write_json(out / "metrics.json", {"metrics": m, "config": conf})
        label = f"{args.controller} v_t={cfg.target_speed}"
        trajectory_figure(cfg.track, {label: tr}, out / "trajectory.png", title=label)
        timeseries_figure({label: tr}, out / "timeseries.png", title=label, target_speed=cfg.target_speed)
        print(f"wrote {out}/trace.csv, metrics.json, trajectory.png, timeseries.png")
    if args.video:
        print(f"wrote {args.video}")
    return 0
