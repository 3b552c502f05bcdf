"""``lanenav tune`` (per-speed gain schedules), ``lanenav tune-report`` and ``lanenav tune-bench``.

Option precedence: built-in defaults < ``--config FILE.toml`` < command-line flags. ``--resume DIR``
continues the run in DIR with its stored configuration (only ``--workers`` / ``--scheduler`` /
``--no-progress`` / report options may be given with it). Heavy imports happen inside the handlers.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from lanenav_gym.cli import SEED, SPEED, Bounded


def _speed(text: str) -> float:
    from lanenav_gym.cli import positive_float

    return positive_float(text)


def _assign(text: str) -> tuple[str, Any]:
    """NAME=VALUE (a number, or true/false, or a string)."""
    if "=" not in text or not text.split("=", 1)[0].strip():
        raise argparse.ArgumentTypeError(f"expected NAME=VALUE, got {text!r}")
    name, val = (t.strip() for t in text.split("=", 1))
    if val.lower() in ("true", "false"):
        return name, val.lower() == "true"
    try:
        return name, float(val)
    except ValueError:
        return name, val


def _bound(text: str) -> tuple[str, list[Any]]:
    """NAME=LOW,HIGH[,SCALE]"""
    if "=" not in text:
        raise argparse.ArgumentTypeError(f"expected NAME=LOW,HIGH[,log|linear], got {text!r}")
    name, rest = text.split("=", 1)
    parts = [p.strip() for p in rest.split(",")]
    if len(parts) not in (2, 3):
        raise argparse.ArgumentTypeError(f"expected NAME=LOW,HIGH[,log|linear], got {text!r}")
    try:
        vals: list[Any] = [float(parts[0]), float(parts[1])]
    except ValueError:
        raise argparse.ArgumentTypeError(f"bounds must be numbers in {text!r}") from None
    if len(parts) == 3:
        vals.append(parts[2])
    return name.strip(), vals


#: flags that define the run (refused together with --resume)
RUN_FLAGS = ("controller", "speeds", "method", "budget", "seed", "popsize", "sigma0", "tracks", "seeds",
             "lap_fraction", "mode", "offset", "noise", "bound", "config", "top_k", "profile", "randomize", "risk",
             "only", "set_gain", "cost", "require", "weight", "scales", "lateral_stat")


def register(sub) -> None:
    """Add ``tune``, ``tune-report`` and ``tune-bench`` to the ``lanenav`` subcommands."""
    p = sub.add_parser("tune", help="tune controller gains per speed into a gain schedule (CMA-ES, DE, ...)",
                       description=__doc__.splitlines()[0])
    p.add_argument("--controller", default=None, help="controller to tune (default thesis)")
    p.add_argument("--speeds", type=SPEED, nargs="*", default=None, help="target speeds [m/s] (default 1.5 2.0 2.5)")
    p.add_argument("--method", default=None, help="cma (default) | de | nelder-mead | powell")
    p.add_argument("--budget", type=Bounded(int, 1, 10**6, "evaluations"), default=None, help="evaluations over all speeds (default 2000)")
    p.add_argument("--seed", type=SEED, default=None, help="run seed (default 1)")
    p.add_argument("--popsize", type=Bounded(int, 2, 10000), default=None, help="population per generation (default 16)")
    p.add_argument("--sigma0", type=Bounded(float, 0.0, 1.0, lo_open=True), default=None, help="initial step in unit-box units (default 0.25)")
    p.add_argument("--tracks", nargs="+", default=None, help="tracks to tune on (default ai-formula)")
    p.add_argument("--seeds", type=Bounded(int, 1, 1000), default=None, help="seeds per candidate and generation (default 2)")
    p.add_argument("--lap-fraction", type=Bounded(float, 0.0, 1.0, lo_open=True), default=None,
                   help="search episode length as a fraction of a lap (default 0.25; 1 = full laps)")
    p.add_argument("--offset", type=Bounded(float, 0.0, 10.0, "m"), default=None, help="start lateral offset range +- [m] (default 0.25)")
    p.add_argument("--mode", choices=("preset", "vision"), default=None,
                   help="simulation mode (default preset; vision is far slower: use --workers/--scheduler)")
    p.add_argument("--noise", type=Bounded(float, 0.0, 2.0, "m/s"), default=None, help="actuator noise std of the wheel speeds [m/s] (default 0)")
    p.add_argument("--profile", default=None, metavar="NAME|PATH",
                   help="robot profile candidates are evaluated on: field, ideal or a profile TOML (default field)")
    p.add_argument("--randomize", action="store_true", default=None,
                   help="draw the profile's uncertain parameters per episode inside their ranges (robust gains; "
                        "every candidate of a generation meets the same draws) (default off)")
    p.add_argument("--risk", default=None, metavar="mean|cvar:A",
                   help="combine a candidate's episode costs by their mean or by CVaR, the mean of the worst "
                        "fraction A (default mean)")
    p.add_argument("--bound", type=_bound, action="append", default=None, metavar="NAME=LOW,HIGH[,SCALE]",
                   help="override the search bounds of a parameter")
    p.add_argument("--only", nargs="+", default=None, metavar="NAME",
                   help="tune only these parameters (the others keep their defaults or --set-gain values)")
    p.add_argument("--set-gain", type=_assign, action="append", default=None, metavar="NAME=VALUE",
                   help="hold a gain (or controller option) fixed at VALUE; recorded in schedule.json")
    p.add_argument("--weight", type=_assign, action="append", default=None, metavar="TERM=W",
                   help="objective weight of a term: lateral heading speed accum time departure unfinished "
                        "effort (mean |delta omega|) omega (mean |omega|)")
    p.add_argument("--scales", choices=("fixed", "baseline"), default=None,
                   help="term scales: fixed (0.1 m, 0.05 rad, 0.2 rad/s, 0.01 rad/s per step; default) or baseline "
                        "(the default gains' own mean errors and effort at each speed, measured on the first "
                        "generation's scenarios: each weight is then the term's share for the defaults)")
    p.add_argument("--lateral-stat", choices=("mae", "rms", "max"), default=None,
                   help="lateral statistic of the lateral term: mean, RMS or max |e_y| (default mae)")
    p.add_argument("--cost", default=None, metavar="MODULE:FUNCTION",
                   help="user cost function f(metrics, scenario) -> float replacing the built-in cost "
                        "(importable here and in the workers)")
    p.add_argument("--require", action="append", default=None, metavar="METRIC>=VALUE",
                   help="hard constraint on every episode, e.g. lap_completed>=1 or max_abs_lateral_m<=0.5 "
                        "(repeatable); a violating candidate is never chosen")
    p.add_argument("--top-k", type=Bounded(int, 1, 1000), default=None, help="candidates re-evaluated per speed (default 4)")
    p.add_argument("--config", default=None, help="TOML file with [tune] [objective] [scenarios] [bounds] [fixed]")
    p.add_argument("--out", default=None, help="run directory (required unless --resume)")
    p.add_argument("--resume", default=None, metavar="DIR", help="continue the run in DIR")
    p.add_argument("--workers", type=Bounded(int, 1, 256, "processes"), default=1, help="local worker processes (default 1)")
    p.add_argument("--scheduler", default=None, help="dask.distributed scheduler address, e.g. tcp://host:8786")
    p.add_argument("--scheduler-timeout", type=Bounded(float, 0.0, 3600.0, "s", lo_open=True), default=10.0, help="seconds to reach the scheduler")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--no-report", action="store_true", help="skip the validation report")
    p.add_argument("--unseen", nargs="*", default=None,
                   help="circuits not tuned on for the report (default: three TUM tracks if available)")
    p.set_defaults(func=run_tune)

    r = sub.add_parser("tune-report", help="validate a tuning run and write report.md and figures")
    r.add_argument("run_dir")
    r.add_argument("--out", default=None, help="where to write the report (default: the run directory)")
    r.add_argument("--unseen", nargs="*", default=None, help="circuits not tuned on (default: three TUM tracks)")
    r.add_argument("--unseen-speeds", type=SPEED, nargs="+", default=[2.0], help="target speeds on the unseen circuits [m/s]")
    r.add_argument("--unseen-max-m", type=Bounded(float, 0.0, 1e6, "m", lo_open=True), default=1500.0, help="distance cap on long circuits [m]")
    r.add_argument("--extra-speeds", type=SPEED, nargs="*", default=[3.0], help="extra target speeds beyond the tuned ones [m/s]")
    r.add_argument("--tuned-max-m", type=Bounded(float, 0.0, 1e6, "m", lo_open=True), default=None, help="distance cap on the tuned tracks [m]")
    r.add_argument("--no-progress", action="store_true",
        help="no progress bar")
    from lanenav_gym.commands.common import add_style_arg

    add_style_arg(r)
    r.set_defaults(func=run_report)

    b = sub.add_parser("tune-bench", help="time a tuning run (default: 2000-evaluation CMA-ES over 3 speeds)")
    b.add_argument("--budget", type=Bounded(int, 1, 10**6, "evaluations"), default=2000,
                   help="evaluations over all speeds")
    b.add_argument("--speeds", type=SPEED, nargs="+", default=[1.5, 2.0, 2.5], help="target speeds [m/s]")
    b.add_argument("--workers", type=Bounded(int, 1, 256, "processes"), default=2, help="local worker processes")
    b.add_argument("--lap-fraction", type=Bounded(float, 0.0, 1.0, lo_open=True), default=0.25,
                   help="search episode length as a fraction of a lap")
    b.add_argument("--seeds", type=Bounded(int, 1, 1000), default=2, help="seeds per candidate and generation")
    b.add_argument("--popsize", type=Bounded(int, 2, 10000), default=16, help="population per generation")
    b.add_argument("--out", default=None, help="keep the run here (default: a temporary directory)")
    b.set_defaults(func=run_bench)


def build_config(args: argparse.Namespace):
    """TuneConfig from defaults, the TOML file and the flags."""
    from lanenav_gym.errors import ConfigError
    from tuning.objective import load_toml
    from tuning.runner import TuneConfig, default_search_scenarios

    data: dict[str, Any] = {}
    scen = default_search_scenarios().to_dict()
    if args.config:
        toml = load_toml(args.config)
        data.update(toml.get("tune", {}))
        if "scenarios" in toml:
            scen.update(toml["scenarios"])
        if "objective" in toml:
            from tuning.objective import OBJECTIVE_OPTIONS

            obj = dict(toml["objective"])
            for k in OBJECTIVE_OPTIONS:
                if k in obj:
                    data[k] = obj.pop(k)
            data["weights"] = obj
        if "bounds" in toml:
            data["bounds"] = dict(toml["bounds"])
        if "fixed" in toml:
            data["fixed"] = dict(toml["fixed"])
        for k in ("scenarios", "weights", "bounds", "fixed"):
            if k in toml.get("tune", {}):
                raise ConfigError(f"{args.config}: put {k} in its own table, not in [tune]")
    for flag, key in (("controller", "controller"), ("method", "method"), ("budget", "budget"),
                      ("seed", "seed"), ("popsize", "popsize"), ("sigma0", "sigma0"), ("top_k", "top_k")):
        v = getattr(args, flag)
        if v is not None:
            data[key] = v
    if args.speeds is not None:
        data["speeds"] = args.speeds
    if args.tracks is not None:
        scen["tracks"] = args.tracks
    if args.seeds is not None:
        scen["seeds"] = args.seeds
    if args.lap_fraction is not None:
        scen["lap_fraction"] = args.lap_fraction
    if args.mode is not None:
        scen["mode"] = args.mode
    for key in ("profile", "randomize", "risk"):
        if getattr(args, key, None) is not None:
            scen[key] = getattr(args, key)
    if args.offset is not None or args.noise is not None:
        perts = [dict(p) for p in scen.get("perturbations", [])] or [{"name": "offset"}]
        for p in perts:
            if args.offset is not None:
                p["start_offset_m"] = args.offset
            if args.noise is not None:
                p["wheel_noise_std_mps"] = args.noise
        scen["perturbations"] = perts
    if getattr(args, "only", None) is not None:
        data["only"] = list(args.only)
    if getattr(args, "set_gain", None):
        data["fixed"] = {**data.get("fixed", {}), **dict(args.set_gain)}
        if "only" not in data:  # without --only, a gain set by --set-gain leaves the tuned set
            from tuning.space import GainSpace

            names = GainSpace.from_controller(data.get("controller", "thesis"), bounds=data.get("bounds", {})).names
            data["only"] = [n for n in names if n not in data["fixed"]]
    if getattr(args, "weight", None):
        data["weights"] = {**data.get("weights", {}), **dict(args.weight)}
    for key in ("scales", "lateral_stat", "cost"):
        if getattr(args, key, None) is not None:
            data[key] = getattr(args, key)
    if getattr(args, "require", None):
        data["require"] = list(data.get("require", [])) + list(args.require)
    if args.bound:
        b = dict(data.get("bounds", {}))
        b.update(dict(args.bound))
        data["bounds"] = b
    data["scenarios"] = scen
    if "speeds" in data and not data["speeds"]:
        raise ConfigError("the speed list is empty: give at least one target speed, e.g. --speeds 1.5 2.0")
    _check_types(data, args.config)
    try:
        return TuneConfig.from_dict(data)
    except TypeError as exc:  # a value of the wrong JSON/TOML type that the config classes did not name
        where = f"{args.config}: " if args.config else ""
        raise ConfigError(f"{where}a tuning option has the wrong type ({exc})") from None


def _check_types(data: dict[str, Any], config: str | None) -> None:
    """Types of the list-valued options (a TOML string or number where a list is expected)."""
    from lanenav_gym.errors import ConfigError
    from lanenav_gym.spec import Spec, check_numbers

    where = f"{config}: " if config else ""
    try:
        if "speeds" in data:
            data["speeds"] = list(check_numbers("speeds", data["speeds"],
                                                Spec(lo=0.0, hi=10.0, lo_open=True, unit="m/s")))
        scen = data.get("scenarios", {})
        tr = scen.get("tracks")
        if isinstance(tr, str):
            tr = scen["tracks"] = [tr]          # one track name
        if tr is not None and (not isinstance(tr, (list, tuple)) or not all(isinstance(t, str) for t in tr)):
            raise ConfigError(f"scenarios.tracks must be a list of track names, got {tr!r}")
        for key in ("weights", "bounds", "fixed"):
            if key in data and not isinstance(data[key], dict):
                raise ConfigError(f"[{key}] must be a table, got {data[key]!r}")
    except ConfigError as exc:
        raise ConfigError(f"{where}{exc}") from None


def default_unseen() -> list[str]:
    """Three TUM circuits for the report, if the track registry has them."""
    try:
        from lanenav_gym import tracks
    except ImportError:
        return []
    names = tracks.names()
    prefer = [n for n in names if any(k in n.lower() for k in ("spielberg", "monza", "zandvoort",
                                                                "oschersleben", "norisring", "budapest"))]
    return prefer[:3]


def _check_tracks(cfg) -> None:
    """Load every scenario track now: a bad name fails before the run directory exists."""
    from lanenav_gym import tracks

    for t in cfg.scenarios.tracks:
        tracks.load(t)


def run_tune(args: argparse.Namespace) -> int:
    from lanenav_gym.cli import UsageError
    from tuning.parallel import Evaluator
    from tuning.runner import CONFIG_NAME, TuneConfig, tune

    if args.resume:
        given = [f for f in RUN_FLAGS if getattr(args, f, None) is not None]
        if given:
            raise UsageError(f"--resume continues with the stored configuration; drop "
                             f"{', '.join('--' + g.replace('_', '-') for g in given)}")
        out = Path(args.resume)
        if args.out and Path(args.out) != out:
            raise UsageError(f"--resume {out} and --out {args.out} differ; give only --resume")
        conf = out / CONFIG_NAME
        if not conf.is_file():
            raise UsageError(f"nothing to resume: {conf} does not exist")
        try:
            stored = json.loads(conf.read_text(encoding="utf-8"))
        except (ValueError, UnicodeDecodeError) as exc:
            raise UsageError(f"--resume {out}: {conf} is not valid JSON ({exc})") from None
        if not isinstance(stored, dict):
            raise UsageError(f"--resume {out}: {conf} must hold a JSON object, got {type(stored).__name__}")
        cfg = TuneConfig.from_dict(stored)
    else:
        from lanenav_gym.commands.common import check_output_dir, input_paths

        if not args.out:
            raise UsageError("--out DIR is required (or --resume DIR)")
        check_output_dir(args.out, "--out", input_paths(args), resume_flag="--resume")
        out = Path(args.out)
        cfg = build_config(args)
        _check_tracks(cfg)
    from lanenav_gym.commands.common import check_workers

    check_workers(args.workers)
    with Evaluator(workers=args.workers, scheduler=args.scheduler, connect_timeout_s=args.scheduler_timeout) as ev:
        if not args.no_progress:
            print(f"tuning {cfg.controller} ({', '.join(cfg.space().names)}) at v_t = "
                  f"{', '.join(f'{v:g}' for v in cfg.speeds)} m/s with {cfg.method}, budget {cfg.budget}, "
                  f"{ev.description} -> {out}")
        res = tune(cfg, out, evaluator=ev, resume=bool(args.resume), progress=not args.no_progress)
    _print_stages(res.stages, cfg.controller)
    for s in res.stages:
        if not s.get("feasible", True):
            print(f"warning: at v_t = {s['speed']:g} m/s no candidate met the hard constraints "
                  f"({', '.join(cfg.require)}); the defaults are kept but violate them too")
    print(f"{res.evaluations} evaluations in {res.wall_s:.1f} s; wrote {res.schedule_path}")
    if not args.no_report:
        from tuning.report import write_report

        unseen = default_unseen() if args.unseen is None else args.unseen
        path = write_report(out, unseen=unseen, progress=not args.no_progress)
        print(f"wrote {path}")
    return 0


def _print_stages(stages: list[dict[str, Any]], controller: str) -> None:
    from lanenav_gym.console import console
    from rich.table import Table

    if not stages:
        return
    t = Table(title="tuned gains (final re-evaluation on fresh seeds)")
    names = list(stages[0]["gains"])
    d = f"{controller} defaults"
    for c in ["v_t", *names, "cost", f"{d} cost", "MAE lat", f"{d} MAE lat"]:
        t.add_column(c, justify="right")
    for s in stages:
        t.add_row(f"{s['speed']:g}", *[f"{s['gains'][n]:.4g}" for n in names], f"{s['cost']:.4g}",
                  f"{s['baseline']['cost']:.4g}", f"{s['metrics']['mae_lateral_m']:.4f}",
                  f"{s['baseline']['metrics']['mae_lateral_m']:.4f}")
    console().print(t)


def run_report(args: argparse.Namespace) -> int:
    from lanenav_gym.cli import UsageError
    from lanenav_gym.commands.common import check_output_dir
    from tuning.report import write_report

    if not Path(args.run_dir).is_dir():
        raise UsageError(f"tune-report: {args.run_dir} is not a run directory")
    check_output_dir(args.out, "--out", overwrite=True)   # the report is (re)written beside the run
    unseen = default_unseen() if args.unseen is None else args.unseen
    path = write_report(args.run_dir, out_dir=args.out, unseen=unseen, unseen_speeds=args.unseen_speeds,
                        extra_speeds=args.extra_speeds, unseen_max_m=args.unseen_max_m,
                        tuned_max_m=args.tuned_max_m,
                        progress=not args.no_progress)
    print(f"wrote {path}")
    return 0


def run_bench(args: argparse.Namespace) -> int:
    from lanenav_gym.commands.common import check_output_dir, check_workers
    from tuning.bench import bench

    check_workers(args.workers)
    check_output_dir(args.out, "--out", resume_flag="--resume")
    r = bench(budget=args.budget, speeds=tuple(args.speeds), workers=args.workers, lap_fraction=args.lap_fraction,
              seeds=args.seeds, popsize=args.popsize, out=args.out)
    for k, v in r.items():
        print(f"{k}: {v}")
    return 0
