"""Arguments and helpers shared by the CLI subcommands."""

from __future__ import annotations

import argparse
import csv
from pathlib import Path
from typing import Any

import numpy as np

from lanenav_gym.cli import UsageError, positive_float


def add_sim_args(p: argparse.ArgumentParser, speed: bool = True) -> None:
    """--track --mode --perception --laps --seed --set (and --speed)."""
    p.add_argument("--track", default="ai-formula", help="built-in track name or CSV path (default ai-formula)")
    add_profile_arg(p)
    p.add_argument("--mode", choices=("preset", "vision"), default="preset")
    p.add_argument("--perception", choices=("net", "classical", "oracle"), default="net",
                   help="lane segmentation in vision mode (default net)")
    if speed:
        p.add_argument("--speed", type=positive_float, default=1.5, help="target speed v_t [m/s]")
    p.add_argument("--laps", type=int, default=1)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="extra SimConfig option, e.g. --set start_offset_m=0.5 --set robot.latency_steps=2")


def add_profile_arg(p: argparse.ArgumentParser) -> None:
    """--profile NAME|PATH (the robot profile; lanenav_gym.profiles)."""
    from lanenav_gym.profiles import DEFAULT, names

    p.add_argument("--profile", default=DEFAULT, metavar="NAME|PATH",
                   help=f"robot profile: {', '.join(names())} or a profile TOML file (default {DEFAULT})")


def profile_record(cfg) -> dict[str, Any]:
    """The ``"profile"`` entry of a results file: name (or path) and every parameter value."""
    return {"name": cfg.profile_name, "values": cfg.profile_values()}


def parse_sets(items: list[str], flag: str = "--set") -> dict[str, Any]:
    """KEY=VALUE strings -> dict (values parsed as JSON when possible; dotted keys nest)."""
    import json

    out: dict[str, Any] = {}
    for item in items:
        if "=" not in item:
            raise UsageError(f"{flag} expects KEY=VALUE, got {item!r}")
        key, val = item.split("=", 1)
        try:
            value = json.loads(val)
        except json.JSONDecodeError:
            value = val
        node = out
        parts = key.strip().split(".")
        for part in parts[:-1]:
            node = node.setdefault(part, {})
        node[parts[-1]] = value
    return out


def sim_config(args: argparse.Namespace, speed: float | None = None, **over: Any):
    """SimConfig from parsed arguments."""
    from lanenav_gym.sim import SimConfig

    if args.laps < 1:
        raise UsageError(f"--laps must be >= 1, got {args.laps}")
    data: dict[str, Any] = {"track": load_track(args.track), "mode": args.mode, "perception": args.perception,
                            "target_speed": speed if speed is not None else args.speed, "laps": args.laps,
                            "profile": getattr(args, "profile", None) or _default_profile()}
    data.update(parse_sets(getattr(args, "set", [])))
    data.update(over)
    return SimConfig.from_dict(data)


def _default_profile() -> str:
    from lanenav_gym.profiles import DEFAULT

    return DEFAULT


def load_track(name: str):
    """A Track by name or path (TrackError names the problem)."""
    from lanenav_gym import tracks

    return tracks.load(name)


def make_policy(name: str, cfg, schedule: str | None = None):
    """An agents policy for a controller name (``ppo:path`` for RL models)."""
    try:
        import agents
    except ImportError as exc:  # pragma: no cover - agents ships with the project
        raise UsageError(f"the agents package is not installed: {exc}") from None
    kwargs: dict[str, Any] = {"dt": cfg.dt}
    if schedule:
        if not Path(schedule).is_file():
            raise UsageError(f"schedule file {schedule!r} does not exist")
        kwargs["schedule"] = schedule
    return agents.make(name, **kwargs)


def write_trace_csv(path: Path, trace: dict[str, np.ndarray]) -> Path:
    """Per-step trace as CSV (one column per field)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    keys = list(trace)
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(keys)
        cols = [np.asarray(trace[k]) for k in keys]
        for row in zip(*cols):
            w.writerow([f"{float(x):.6g}" for x in row])
    return path


def metrics_table(rows: list[tuple[str, dict[str, Any]]], title: str = "") -> None:
    """Print metrics side by side (rich table)."""
    from rich.console import Console
    from rich.table import Table

    from lanenav_gym.metrics import METRIC_KEYS

    table = Table(title=title or None)
    table.add_column("metric")
    for label, _ in rows:
        table.add_column(label, justify="right")
    for key in METRIC_KEYS:
        vals = []
        for _, m in rows:
            v = m.get(key)
            if isinstance(v, dict):
                vals.append(" ".join(f"{k}:{x:.2f}" for k, x in v.items()))
            elif isinstance(v, bool):
                vals.append("yes" if v else "no")
            elif v is None:
                vals.append("-")
            elif isinstance(v, int):
                vals.append(str(v))
            else:
                vals.append(f"{v:.4g}")
        table.add_row(key, *vals)
    Console().print(table)
