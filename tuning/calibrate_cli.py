"""``lanenav calibrate``: fit a profile's uncertain parameters to the thesis's tables."""

from __future__ import annotations

import argparse
from pathlib import Path


def register(sub) -> None:
    """Add ``calibrate`` to the ``lanenav`` subcommands."""
    from lanenav_gym.cli import Bounded
    from tuning.calibrate import CAL_METRICS, MAX_PARAMS

    p = sub.add_parser(
        "calibrate", help="fit a simulation profile to the thesis's tables (CMA-ES over the batched core)",
        description="Fit at most 8 uncertain parameters of a profile so that thesis and huang2009 reproduce "
                    "the thesis's rows at the fit speeds, then predict the other speeds without refitting.")
    p.add_argument("--out", required=True, help="run directory (created; must not hold another run)")
    p.add_argument("--profile", default="field", help="base profile: built-in name or TOML path (default field)")
    p.add_argument("--params", nargs="+", default=None, metavar="NAME",
                   help=f"dotted parameters to fit, at most {MAX_PARAMS} (default: the profile's uncertain ones)")
    p.add_argument("--modes", nargs="+", choices=("preset", "vision"), default=None,
                   help="modes whose thesis rows are fitted (default preset)")
    p.add_argument("--controllers", nargs="+", default=None, metavar="NAME",
                   help="controllers whose thesis rows are fitted: the proposed (thesis, thesis-as-printed) and "
                        "the comparative (huang2009, huang2009-as-printed) (default thesis huang2009)")
    p.add_argument("--table-controllers", nargs="+", default=None, metavar="NAME",
                   help="further controllers the comparison table reports, not fitted (default none)")
    p.add_argument("--fit-speeds", nargs="+", type=Bounded(float, 0.0, 10.0, "m/s", lo_open=True),
                   default=None, help="speeds [m/s] fitted (default 1.5: tables 5.2/5.4)")
    p.add_argument("--predict-speeds", nargs="+", type=Bounded(float, 0.0, 10.0, "m/s", lo_open=True),
                   default=None, help="speeds [m/s] predicted without refitting (default 2.0: tables 5.3/5.5)")
    p.add_argument("--budget", type=Bounded(int, 1, 100_000, "evaluations"), default=None, help="candidate evaluations (default 160)")
    p.add_argument("--popsize", type=Bounded(int, 2, 1000), default=None, help="CMA-ES population (default 4 + 3 ln d)")
    p.add_argument("--seeds", type=Bounded(int, 1, 64), default=None, help="seeds per candidate (default 1)")
    p.add_argument("--table-seeds", type=Bounded(int, 1, 64), default=None,
                   help="seeds of the final comparison table, full laps averaged (default 3)")
    p.add_argument("--seed", type=Bounded(int, 0, 2**31 - 1), default=None, help="run seed (default 1)")
    p.add_argument("--lap-fraction", type=Bounded(float, 0.05, 1.0), default=None,
                   help="fraction of a lap per evaluation, in [0.05, 1] (default 1)")
    p.add_argument("--weight", action="append", default=[], metavar="METRIC=W",
                   help=f"loss weight of a metric ({', '.join(CAL_METRICS)})")
    p.add_argument("--name", default=None, help="name of the fitted profile (default: the base profile's)")
    p.add_argument("--resume", action="store_true", help="continue the run in --out after a crash or kill")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    from lanenav_gym.cli import UsageError
    from tuning.calibrate import DEFAULT_WEIGHTS, CalibrateConfig, calibrate

    out = Path(args.out)
    if args.resume:
        given = [n for n in ("params", "modes", "controllers", "table_controllers", "fit_speeds", "predict_speeds", "budget", "popsize", "seeds",
                             "table_seeds", "seed", "lap_fraction", "name") if getattr(args, n) is not None]
        if given or args.weight:
            raise UsageError(f"--resume continues the stored run; do not give --{given[0].replace('_', '-') if given else 'weight'}")
        if not (out / "calibrate.json").is_file():
            raise UsageError(f"--resume: {out} is not a calibration run directory (no calibrate.json)")
    else:
        if out.exists() and (not out.is_dir() or any(out.iterdir())):
            raise UsageError(f"--out {out} exists and is not an empty directory (use --resume to continue a run)")
    kw: dict = {"profile": args.profile, "name": args.name}
    for name in ("params", "modes", "controllers", "table_controllers", "fit_speeds", "predict_speeds"):
        if getattr(args, name) is not None:
            kw[name] = tuple(getattr(args, name))
    for name in ("budget", "popsize", "seeds", "table_seeds", "seed", "lap_fraction"):
        if getattr(args, name) is not None:
            kw[name] = getattr(args, name)
    if args.weight:
        w = dict(DEFAULT_WEIGHTS)
        for item in args.weight:
            if "=" not in item:
                raise UsageError(f"--weight expects METRIC=W, got {item!r}")
            k, v = item.split("=", 1)
            try:
                w[k.strip()] = float(v)
            except ValueError:
                raise UsageError(f"--weight {item!r}: the weight must be a number") from None
        kw["weights"] = w
    cfg = CalibrateConfig(**kw)  # ConfigError -> one error line (cli.main)
    # check the profile and parameters before creating anything
    from lanenav_gym.profiles import load as load_profile
    from tuning.calibrate import ParamSpace

    ParamSpace.from_profile(load_profile(cfg.profile), cfg.params)

    bar = None
    if not args.no_progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=cfg.budget, desc="calibrate", unit="eval")

    def progress(done: int, total: int, best: float) -> None:
        if bar is not None:
            bar.n = min(done, total)
            bar.set_postfix(best=f"{best:.4f}")
            bar.refresh()

    try:
        res = calibrate(cfg, out, resume=args.resume, progress=progress)
    finally:
        if bar is not None:
            bar.close()
    print((out / "table.md").read_text())
    print(f"fitted profile: {out / 'profile.toml'}; table: {out / 'table.md'}; figures: {out / 'fit.png'}, "
          f"{out / 'convergence.png'}; journal: {out / 'evals.jsonl'} ({res.evaluations} evaluations, "
          f"{res.wall_s:.0f} s)")
    return 0
