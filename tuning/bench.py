"""Benchmark: wall time of a tuning run (default: 2000-evaluation CMA-ES over 3 speeds on ai-formula,
preset mode, 2 worker processes). ``python -m tuning.bench`` or ``lanenav tune-bench``; prints numbers."""

from __future__ import annotations

import os
import tempfile
import time
from pathlib import Path
from typing import Any


def bench(budget: int = 2000, speeds: tuple[float, ...] = (1.5, 2.0, 2.5), workers: int = 2,
          lap_fraction: float = 0.25, seeds: int = 2, popsize: int = 16, out: str | None = None,
          method: str = "cma") -> dict[str, Any]:
    """Run a tuning run without a report and return timing numbers (wall [s], evaluations/s, robot steps/s)."""
    import dataclasses

    from tuning.parallel import Evaluator
    from tuning.runner import TuneConfig, default_search_scenarios, tune

    sc = dataclasses.replace(default_search_scenarios(), lap_fraction=lap_fraction, seeds=seeds)
    cfg = TuneConfig(speeds=speeds, budget=budget, popsize=popsize, scenarios=sc, method=method)
    tmp = None
    if out is None:
        tmp = tempfile.TemporaryDirectory(prefix="lanenav-tune-bench-")
        out = tmp.name
    t0 = time.perf_counter()
    with Evaluator(workers=workers) as ev:
        t_pool = time.perf_counter() - t0
        res = tune(cfg, Path(out) / "run", evaluator=ev, progress=False)
    wall = time.perf_counter() - t0
    gens = sum(len(h) for h in res.history)
    search_s = sum(g["seconds"] for h in res.history for g in h)
    out_d = {
        "budget": budget, "speeds": list(speeds), "workers": workers, "lap_fraction": lap_fraction,
        "seeds_per_generation": seeds, "popsize": popsize, "generations": gens,
        "evaluations": res.evaluations, "wall_s": round(wall, 2), "pool_start_s": round(t_pool, 2),
        "search_s": round(search_s, 2), "evaluations_per_s": round(res.evaluations / wall, 1),
        "s_per_generation": round(search_s / max(gens, 1), 3),
        "lap_equivalents": round(sum(s["search_evaluations"] for s in res.stages) * lap_fraction
                                 + len(res.stages) * cfg.top_k * sum(
                                     sc.per_candidate * (sc.lap_fraction if sc.lap_fraction < 1 else sc.laps)
                                     for sc in cfg.choice_scenarios), 1),
        "load_avg_1min": round(os.getloadavg()[0], 2),
        "mae_lateral_tuned_m": [round(s["metrics"]["mae_lateral_m"], 4) for s in res.stages],
        "mae_lateral_thesis_m": [round(s["baseline"]["metrics"]["mae_lateral_m"], 4) for s in res.stages],
    }
    if tmp is not None:
        tmp.cleanup()
    return out_d


def main() -> None:
    import argparse

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--budget", type=int, default=2000)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--lap-fraction", type=float, default=0.25)
    p.add_argument("--seeds", type=int, default=2)
    p.add_argument("--popsize", type=int, default=16)
    a = p.parse_args()
    for k, v in bench(a.budget, workers=a.workers, lap_fraction=a.lap_fraction, seeds=a.seeds,
                      popsize=a.popsize).items():
        print(f"{k}: {v}")


if __name__ == "__main__":
    main()


def smoke_config(**over: Any):
    """A tiny, fast TuneConfig (short episodes, small population) for tests and smoke runs."""
    import dataclasses

    from tuning.runner import TuneConfig, default_search_scenarios

    sc = dataclasses.replace(default_search_scenarios(), lap_fraction=0.03, seeds=2)
    final = dataclasses.replace(sc, lap_fraction=0.06, random_start=False, flying_start=False, seeds=1)
    base: dict[str, Any] = dict(speeds=(1.5, 2.0), budget=120, popsize=6, scenarios=sc, final=final, top_k=2)
    base.update(over)
    return TuneConfig(**base)
