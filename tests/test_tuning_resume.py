"""Resume after kill -9 reaches the same result as an uninterrupted run with the same seed."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from lanenav_gym.errors import ConfigError
from tuning.bench import smoke_config
from tuning.journal import read_journal
from tuning.runner import tune

OVER = dict(budget=72, popsize=4)
SCRIPT = ("import sys; from tuning.bench import smoke_config; from tuning.runner import tune; "
          "tune(smoke_config(budget=72, popsize=4), sys.argv[1], progress=False)")


def _result(d: Path):
    sched = json.loads((d / "schedule.json").read_text())
    res = json.loads((d / "results.json").read_text())
    return sched, [(s["speed"], s["gains"], s["cost"], s["x"]) for s in res["stages"]]


def test_kill_minus_9_then_resume_equals_straight_run(tmp_path):
    straight = tmp_path / "straight"
    tune(smoke_config(**OVER), straight, progress=False)
    n_total = sum(1 for r in read_journal(straight / "evals.jsonl") if r["type"] == "eval")

    killed = tmp_path / "killed"
    proc = subprocess.Popen([sys.executable, "-c", SCRIPT, str(killed)], env={**os.environ, "PYTHONHASHSEED": "0"})
    journal = killed / "evals.jsonl"
    deadline = time.time() + 120
    try:
        while time.time() < deadline:
            if journal.exists() and journal.read_bytes().count(b'"type":"eval"') >= n_total // 2:
                break
            if proc.poll() is not None:
                pytest.fail("the run finished before it could be killed")
            time.sleep(0.01)
        assert proc.poll() is None, "the run finished before it could be killed"
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(10)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == -signal.SIGKILL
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
