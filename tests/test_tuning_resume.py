"""Resume after kill -9 reaches the same result as an uninterrupted run with the same seed."""

from __future__ import annotations

import json
import os
import signal
from pathlib import Path

import pytest

from killpoint import kill_at_eval
from lanenav_gym.errors import ConfigError
from tuning.bench import smoke_config
from tuning.journal import read_journal
from tuning.runner import tune

OVER = dict(budget=72, popsize=4)
#: the child runs the real tuner and is killed after a fixed number of "eval" journal lines
#: (tests/killpoint.py), so the kill -9 always lands at the same point (mid-run, mid-generation)
RUN = """
from tuning.bench import smoke_config
from tuning.runner import tune

tune(smoke_config(budget=72, popsize=4), out, progress=False)
"""


def _result(d: Path):
    sched = json.loads((d / "schedule.json").read_text())
    res = json.loads((d / "results.json").read_text())
    return sched, [(s["speed"], s["gains"], s["cost"], s["x"]) for s in res["stages"]]


def test_kill_minus_9_then_resume_equals_straight_run(tmp_path):
    straight = tmp_path / "straight"
    tune(smoke_config(**OVER), straight, progress=False)
    n_total = sum(1 for r in read_journal(straight / "evals.jsonl") if r["type"] == "eval")

    killed = tmp_path / "killed"
    kill_at = n_total // 2 + 1          # not a generation boundary (popsize 4): a generation is cut
    returncode = kill_at_eval(RUN, killed, kill_at, env={**os.environ, "PYTHONHASHSEED": "0"})
    journal = killed / "evals.jsonl"
    assert sum(1 for r in read_journal(journal) if r["type"] == "eval") == kill_at
    assert returncode == -signal.SIGKILL
    assert not (killed / "schedule.json").exists()
    # simulate the worst case too: a half-written last line
    with journal.open("ab") as fh:
        fh.write(b'{"type":"eval","stage":0,"gen')
    tune(smoke_config(**OVER), killed, resume=True, progress=False)
    assert _result(killed) == _result(straight)
    recs = read_journal(killed / "evals.jsonl")
    assert any(r["type"] == "resume" for r in recs)


def test_resume_refuses_changed_config_and_new_run_refuses_existing_dir(tmp_path):
    d = tmp_path / "run"
    tune(smoke_config(budget=40, popsize=4, speeds=(1.5,)), d, progress=False)
    with pytest.raises(ConfigError, match="different configuration"):
        tune(smoke_config(budget=40, popsize=4, speeds=(1.5,), seed=2), d, resume=True, progress=False)
    with pytest.raises(ConfigError, match="already holds a run"):
        tune(smoke_config(budget=40, popsize=4, speeds=(1.5,)), d, progress=False)
    # resuming a finished run is a no-op that rewrites the same schedule
    before = _result(d)
    tune(smoke_config(budget=40, popsize=4, speeds=(1.5,)), d, resume=True, progress=False)
    assert _result(d) == before
