"""The ``lanenav`` command line: evaluate, reproduce, bench, and the subcommands of the other packages.

Errors in the arguments (unknown track or controller, negative speed, unreadable file) print one line
``lanenav: error: ...`` and exit with code 2, without a traceback.
"""

from __future__ import annotations

import argparse
import importlib
import json
import sys
from pathlib import Path
from typing import Any, Sequence

# modules that add subcommands: each has register(subparsers) and must import nothing heavy at import time
PLUGINS = ("lanenav_gym.commands.evaluate", "lanenav_gym.commands.reproduce", "lanenav_gym.commands.bench",
           "lanenav_gym.perception.cli", "tuning.cli", "tuning.calibrate_cli", "agents.rl_cli")


class UsageError(Exception):
    """A bad command-line value (exit code 2)."""


def positive_float(text: str) -> float:
    """argparse type: a finite float > 0."""
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not v > 0 or v == float("inf"):
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text!r}")
    return v


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="lanenav", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for mod in PLUGINS:
        try:
            m = importlib.import_module(mod)
        except ModuleNotFoundError as exc:
            if exc.name and (exc.name == mod or mod.startswith(exc.name + ".")):
                continue  # plugin not present in this checkout
            raise
        m.register(sub)
    return parser


def write_json(path: str | Path, data: Any) -> Path:
    """Write JSON (creating parent folders); NaN becomes null."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(_clean(data), indent=2, sort_keys=False) + "\n")
    return path


def _clean(x: Any) -> Any:
    import math

    import numpy as np

    if isinstance(x, dict):
        return {str(k): _clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_clean(v) for v in x]
    if isinstance(x, (np.floating, float)):
        return None if not math.isfinite(float(x)) else float(x)
    if isinstance(x, np.integer):
        return int(x)
    if isinstance(x, np.bool_):
        return bool(x)
    if isinstance(x, np.ndarray):
        return _clean(x.tolist())
    return x


def _perception(args: argparse.Namespace) -> int:
    from lanenav_gym.perception.cli import run

    return run(args)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``lanenav`` console script."""
    from lanenav_gym.errors import LanenavError

    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    if argv[:1] == ["perception"] and len(argv) > 1 and argv[1] in ("train", "eval"):
        # the perception commands own their full option parsers: pass the rest through
        args = argparse.Namespace(func=_perception, which=argv[1], args=argv[2:])
    else:
        args = parser.parse_args(argv)
    try:
        rc = args.func(args)
    except (UsageError, LanenavError, FileNotFoundError, IsADirectoryError, PermissionError) as exc:
        print(f"lanenav: error: {exc}", file=sys.stderr)
        return 2
    except ValueError as exc:
        print(f"lanenav: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("lanenav: interrupted", file=sys.stderr)
        return 130
    return int(rc or 0)


if __name__ == "__main__":
    sys.exit(main())
