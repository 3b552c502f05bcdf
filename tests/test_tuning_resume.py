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
#: the child runs the real tuner; after its KILL_AT-th "eval" journal line it writes a marker file and
#: blocks, so the parent's kill -9 always lands at the same point (mid-run, mid-generation)
SCRIPT = """
import sys, threading
from pathlib import Path
from tuning import journal
from tuning.bench import smoke_config
from tuning.runner import tune

out, kill_at = sys.argv[1], int(sys.argv[2])
write, count = journal.Journal.write, [0]

def write_then_block(self, record):
    write(self, record)
    if record.get("type") == "eval":
        count[0] += 1
        if count[0] == kill_at:
            (Path(out) / "BLOCKED").write_text(str(count[0]))
            threading.Event().wait()   # until kill -9

journal.Journal.write = write_then_block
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
    proc = subprocess.Popen([sys.executable, "-c", SCRIPT, str(killed), str(kill_at)],
                            env={**os.environ, "PYTHONHASHSEED": "0"})
    marker = killed / "BLOCKED"
    try:
        # only a safety net against a hung child; the kill point is fixed by the marker
        deadline = time.monotonic() + 600
        while not marker.exists():
            if proc.poll() is not None:
                pytest.fail(f"the run ended (code {proc.returncode}) before its {kill_at}th evaluation")
            if time.monotonic() > deadline:
                pytest.fail("the run did not reach its kill point in 600 s")
            time.sleep(0.05)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(60)
    journal = killed / "evals.jsonl"
    assert sum(1 for r in read_journal(journal) if r["type"] == "eval") == kill_at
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
